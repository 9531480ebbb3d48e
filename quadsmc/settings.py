"""Every environment switch quadsmc reads, in one place, and those numba
reads at import, checked before numba is imported (``import quadsmc`` calls
:func:`check`; :mod:`quadsmc.engine`, the one package that imports numba
outside the core, calls :func:`prefer_wide_vectors` and :func:`import_numba`
first).

=========================  =======  ==============================================
variable                   default  meaning
=========================  =======  ==============================================
``QUADSMC_NO_JIT``         ``0``    ``1`` runs every kernel as plain Python (read
                                    by ``core/jit.py`` itself: the core imports
                                    nothing of the package)
``QUADSMC_WIDE_VECTORS``   ``1``    ``0`` keeps numba's 256-bit vectors on AVX-512
                                    hosts (:func:`prefer_wide_vectors`)
``QUADSMC_OPTION_LOOPS``   ``used`` ``all`` compiles every option loop into one
                                    specialisation (:func:`option_loops`)
``QUADSMC_LAW_CACHE``      see      where a user law's drivers are generated and
                           below    cached (:func:`law_cache_dir`)
``QUADSMC_COMPILE_HELPER`` ``1``    ``0`` compiles on a cold cache in one process,
                                    without the reverse helper (:func:`compile_helper`)
=========================  =======  ==============================================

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
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    last = lines[-1] if lines else ""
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


def no_jit() -> bool:
    """``QUADSMC_NO_JIT=1``: the kernels run as plain Python."""
    return os.environ.get("QUADSMC_NO_JIT", "") not in ("", "0")


def compile_helper() -> bool:
    """``QUADSMC_COMPILE_HELPER``: whether a cold compile starts the reverse
    helper process (quadsmc/engine/reverse.py); on unless 0, off, no or false."""
    return os.environ.get("QUADSMC_COMPILE_HELPER", "1").strip().lower() not in (
        "0", "off", "no", "false")


def law_cache_dir():
    """``QUADSMC_LAW_CACHE``: where a user law's driver modules and numba's
    cache of them live; default ``$XDG_CACHE_HOME/quadsmc/laws`` (else
    ``~/.cache/quadsmc/laws``)."""
    from pathlib import Path
    env = os.environ.get("QUADSMC_LAW_CACHE", "").strip()
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or str(Path.home() / ".cache")
    return Path(base) / "quadsmc" / "laws"


def option_loops() -> str:
    """``QUADSMC_OPTION_LOOPS``: ``used`` (default) compiles, per table or study,
    only the option loops its rows need (core/blocked.py); ``all`` compiles
    every option loop into one specialisation that every table then runs on:
    one longer first compile (about three times the paper scenario's) instead
    of one per new set of options. For a machine that runs many different
    ad-hoc studies, and for the test suite. Rows give the same numbers either
    way. Any other value is one line."""
    how = os.environ.get("QUADSMC_OPTION_LOOPS", "used").strip().lower() or "used"
    if how not in ("used", "all"):
        raise UserError(f"QUADSMC_OPTION_LOOPS: must be 'used' or 'all'; got {how!r}")
    return how


# ---------------------------------------------------------------------------
# 512-bit vectors for the lane-blocked kernel where the CPU has them
# ---------------------------------------------------------------------------
# LLVM's tuning for recent Intel cores carries ``prefer-256-bit``, so numba's
# vectorised loops use 4 doubles per instruction even on AVX-512 hardware; the
# lane-blocked kernel runs about 20 % faster with 8 (benchmarks/blocked_notes.md).
# numba only offers a process-wide switch, ``NUMBA_CPU_FEATURES``. Vector width
# does not change results: every lane does the same IEEE operations and fastmath
# is off. numba's cache keys on the CPU features, so a change recompiles once.

def wide_vector_features() -> str | None:
    """The host's LLVM feature string with ``-prefer-256-bit``, or None."""
    try:
        import llvmlite.binding as llvm
        features = llvm.get_host_cpu_features().flatten()
    except Exception:  # no llvmlite, or a host it cannot describe: leave numba's default
        return None
    if "+avx512f" not in features.split(","):
        return None
    return features + ",-prefer-256-bit"


def prefer_wide_vectors() -> bool:
    """Set ``NUMBA_CPU_FEATURES`` to the host's features plus ``-prefer-256-bit``
    when the host has AVX-512F, the user has not set ``NUMBA_CPU_FEATURES``,
    numba is not imported yet (afterwards it would not apply) and
    ``QUADSMC_WIDE_VECTORS`` is not ``0``. True if it was set."""
    if (os.environ.get("QUADSMC_WIDE_VECTORS", "1") == "0" or "NUMBA_CPU_FEATURES" in os.environ
            or "numba" in sys.modules):
        return False
    features = wide_vector_features()
    if features is None:
        return False
    os.environ["NUMBA_CPU_FEATURES"] = features
    return True
