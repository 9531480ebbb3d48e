"""The environment variables quadsmc reads, and those numba reads at import,
checked before numba is imported (``import quadsmc`` calls :func:`check`
first and :func:`import_numba` before anything else imports numba).

A bad value is one line naming the variable, its rule and the value: a
:class:`~quadsmc.errors.UserError` for a program that imports quadsmc, and
``error: ...`` on stderr with exit code 2 for ``quadsweep`` (which cannot
catch an error raised while its own package is imported). Without this,
``NUMBA_NUM_THREADS=0`` is a traceback at import, and a value numba cannot
parse (``NUMBA_OPT=x``) is a warning with a traceback in it, after which
numba quietly uses its default.
"""
from __future__ import annotations

import os
import re
import sys

from quadsmc.errors import UserError

#: the most kernel threads NUMBA_NUM_THREADS may ask for (also --threads' limit)
MAX_THREADS = 1024

_BOOL01 = ("", "0", "1")
_ONOFF = ("", "0", "1", "on", "off", "yes", "no", "true", "false")
_LAYERS = ("default", "safe", "threadsafe", "forksafe", "tbb", "omp", "workqueue")


def _whole_in(low: int, high: int):
    def ok(v: str) -> bool:
        v = v.strip()
        return v.isdigit() and low <= int(v) <= high
    return ok


#: variable -> (rule, test of its value)
RULES = {
    "QUADSMC_NO_JIT": ("0 or 1 (1 runs the kernels as plain Python)", lambda v: v in _BOOL01),
    "QUADSMC_WIDE_VECTORS": ("0 or 1 (0 keeps numba's 256-bit vectors)", lambda v: v in _BOOL01),
    "QUADSMC_COMPILE_HELPER": ("one of 0, 1, on, off, yes, no, true, false",
                               lambda v: v.strip().lower() in _ONOFF),
    "QUADSMC_OPTION_LOOPS": ("'used' or 'all'",
                             lambda v: v.strip().lower() in ("", "used", "all")),
    "NUMBA_NUM_THREADS": (f"a whole number in 1..{MAX_THREADS}", _whole_in(1, MAX_THREADS)),
    "NUMBA_THREADING_LAYER": ("one of " + ", ".join(_LAYERS),
                              lambda v: v.strip().lower() in _LAYERS),
    "NUMBA_THREADING_LAYER_PRIORITY": (
        "the three names tbb, omp, workqueue in some order, separated by spaces",
        lambda v: sorted(v.split()) == ["omp", "tbb", "workqueue"]),
}


def _shown(value: str) -> str:
    return repr(value if len(value) <= 80 else value[:77] + "...")


def problem(environ=None) -> str | None:
    """The first variable of :data:`RULES` whose value breaks its rule, as
    the one-line message, or None."""
    environ = os.environ if environ is None else environ
    for name, (rule, ok) in RULES.items():
        value = environ.get(name)
        if value is not None and not ok(value):
            return f"{name}: must be {rule}; got {_shown(value)}"
    return None


def _is_cli() -> bool:
    """Whether this process is ``quadsweep`` (the console script or
    ``python -m quadsmc.cli``)."""
    if os.path.basename(sys.argv[0] if sys.argv else "") in ("quadsweep", "quadsweep.exe"):
        return True
    argv = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and argv[i + 1: i + 2] == ["quadsmc.cli"] for i, a in enumerate(argv))


def refuse(message: str):
    """Raise the refusal: exit 2 with one line in ``quadsweep``, a UserError elsewhere."""
    if _is_cli():   # stderr may not take UTF-8 yet: the CLI has not set it up
        sys.stderr.write(f"error: {message}\n".encode("ascii", "backslashreplace").decode())
        sys.stderr.flush()
        raise SystemExit(2)
    raise UserError(message)


def check() -> None:
    """Refuse a bad value of a variable of :data:`RULES` (before numba is imported)."""
    msg = problem()
    if msg is not None:
        refuse(msg)


#: numba's warning when it cannot parse a variable (numba/core/config.py)
_NUMBA_PARSE = re.compile(r"Environment variable '(\w+)' is defined but its associated "
                          r"value '(.*)' could not be parsed", re.S)


def _numba_rule(text: str) -> str:
    """What numba wanted, from the last line of the traceback in its warning."""
    last = [ln.strip() for ln in text.strip().splitlines() if ln.strip()][-1:]
    last = last[0] if last else ""
    if "int()" in last:
        return "a whole number"
    if "float()" in last:
        return "a number"
    m = re.search(r"supported values are (.*)$", last)
    if m:
        return "one of " + m.group(1)
    return last.split(": ", 1)[-1][:120] or "a value numba can read"


def import_numba():
    """Import numba, refusing a variable numba could not parse (it would warn,
    with a traceback, and then ignore the value)."""
    if "numba" in sys.modules:
        return sys.modules["numba"]
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        import numba
    for w in caught:
        m = _NUMBA_PARSE.search(str(w.message))
        if m:
            refuse(f"{m.group(1)}: numba reads it as {_numba_rule(str(w.message))}; "
                   f"got {_shown(m.group(2))}")
    for w in caught:          # anything else numba said at import, as it would have
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return numba
