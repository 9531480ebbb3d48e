"""A law's drivers: checked, generated once per law source, cached by numba.

:func:`drivers` compiles the law alone first, with the argument types the
drivers pass (SPEC §13), so that a law numba cannot type is refused in one
line before any sample runs. It then writes the law's driver module into the
law cache directory (``QUADSMC_LAW_CACHE``, default
``~/.cache/quadsmc/laws``): the channel call ``_law_ch`` for this law's
numbers of parameters and state, and the sources of the functions of
``core/lawloop.py`` and ``core/blocked.py`` that reach the law (see
``core/lawloop.py``), which numba compiles with that module's globals and
caches beside it. The file's name carries a digest of the law's source file,
of the core's sources and of the generated text: an unchanged law loads its
compiled drivers from numba's cache, an edited one (or a changed core) gets
a new file and compiles once.
"""
from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
from pathlib import Path
from types import ModuleType

from ..core import blocked, lawloop
from ..core import layout as L
from .declare import Law, LawError

#: the names a law's module defines itself: the law's channel call and
#: parameter count, and the two hooks of the step loop (core/lawloop.py)
HOOKS = ("_law_ch", "_N_LAW_PARAMS", "_control", "_init_lane", "_finish_lane")
LAW_CACHE_ENV = "QUADSMC_LAW_CACHE"
#: compiled law functions of this process, by key (a law module's ``_law``)
_COMPILED: dict[str, object] = {}
#: loaded driver modules, by key
_DRIVERS: dict[str, object] = {}


def cache_dir() -> Path:
    """Where law driver modules and numba's cache of them live
    (:func:`quadsmc.settings.law_cache_dir`)."""
    from quadsmc.settings import law_cache_dir
    return law_cache_dir()


def _core_digest() -> str:
    here = Path(blocked.__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(here.glob("*.py")):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _signature(law: Law):
    from numba import types
    f = types.float64
    tup = (lambda n: types.UniTuple(f, n) if n else types.Tuple(()))
    return (types.int64,) + (f,) * 11 + (types.boolean, tup(len(law.params)), tup(law.state))


def _numba_line(exc: BaseException) -> str:
    """The first line of numba's message that says something (numba's own
    first lines name its pipeline stages)."""
    for line in str(exc).splitlines():
        line = line.strip()
        if line and not line.startswith(("Failed in ", "During:", "File ")) \
                and not line.startswith("- Resolution failure"):
            return " ".join(line.split())[:200]
    return type(exc).__name__


def compile_law(law: Law):
    """The law compiled for the drivers' argument types (inlined into them),
    its return type checked: ``(u, s, z)`` with ``z`` a tuple of ``state``
    numbers. A :class:`LawError` line otherwise."""
    from numba import types
    from numba.core.errors import NumbaError

    from ..core.jit import DISABLED, ijit
    key = key_of(law)
    if key in _COMPILED:
        return _COMPILED[key]
    fn = ijit(law.py_func)
    if not DISABLED:
        sig = _signature(law)
        try:
            fn.compile(sig)
        except NumbaError as e:
            raise LawError(f"law {law.name}: numba cannot compile it: {_numba_line(e)}") from None
        except Exception as e:  # noqa: BLE001 - the law's own code raised while typing
            raise LawError(f"law {law.name}: numba cannot compile it: "
                           f"{type(e).__name__}: {_numba_line(e)}") from None
        rt = fn.overloads[sig].signature.return_type
        parts = list(getattr(rt, "types", ())) if isinstance(rt, types.BaseTuple) else []
        state = list(getattr(parts[2], "types", ())) \
            if len(parts) == 3 and isinstance(parts[2], types.BaseTuple) else None
        ok = (len(parts) == 3
              and all(isinstance(x, (types.Float, types.Integer, types.Boolean)) for x in parts[:2])
              and state is not None and len(state) == law.state
              and all(isinstance(x, (types.Float, types.Integer)) for x in state))
        if not ok:
            raise LawError(f"law {law.name}: returns {rt}; a law returns (u, s, z) with z a "
                           f"tuple of its {law.state} state number(s)")
    _COMPILED[key] = fn
    return fn


def key_of(law: Law) -> str:
    return f"{law.name}-{law.source_hash[:16]}"


def compiled_law(key: str):
    """A law module's ``_law`` (the module is imported after the law compiled)."""
    return _COMPILED[key]


def _law_ch_source(law: Law) -> str:
    n_p, n_s = len(law.params), law.state
    ps = ", ".join(f"w[(p + {k}) * L.LANES + l]" for k in range(n_p))
    zs = ", ".join(f"w[(z + {k}) * L.LANES + l]" for k in range(n_s))
    tup = (lambda body, n: f"({body},)" if n == 1 else f"({body})")
    keep = "".join(f"    w[(z + {k}) * L.LANES + l] = update(upd, zn[{k}], "
                   f"w[(z + {k}) * L.LANES + l])\n" for k in range(n_s))
    dh = "dh" if law.observer else "0.0"
    return f'''@ijit
def _law_ch(w, l, j, t, period, upd, sat, mode, a, b):
    """Channel j of law {law.name}: {n_p} parameter(s), {n_s} state number(s)."""
    x1 = _measured(w, l, 2 * j)
    x2 = _measured(w, l, 2 * j + 1)
    dh, ddh = _estimates(w, l, j, mode)
    p = L.R_LAWP + j * L.MAX_LAW_PARAMS
    z = L.R_LAWZ + j * L.MAX_LAW_STATE
    u, s, zn = _law(j, t, period, x1, x2, w[(L.R_REF + j) * L.LANES + l],
                    w[(L.R_REFD + j) * L.LANES + l], w[(L.R_REFDD + j) * L.LANES + l],
                    dh, ddh, a, b, sat, {tup(ps, n_p)}, {tup(zs, n_s)})
{keep}    w[(L.R_ULAW + j) * L.LANES + l] = u
    old = w[(L.R_DHATH + j) * L.LANES + l]
    w[(L.R_DHATH + j) * L.LANES + l] = update(upd, {dh}, old)
    old = w[(L.R_SH + j) * L.LANES + l]
    w[(L.R_SH + j) * L.LANES + l] = update(upd, s, old)
'''


def _kernels(mod) -> dict:
    """The jitted functions defined in ``mod``, by name, as Python functions."""
    out = {}
    for name, obj in vars(mod).items():
        py = getattr(obj, "py_func", obj)
        if inspect.isfunction(py) and py.__module__ == mod.__name__:
            src = inspect.getsource(py).lstrip()
            if src.startswith(("@jit", "@ijit")):
                out[name] = py
    return out


def copied() -> list[tuple[ModuleType, str]]:
    """(module, name) of every kernel a law's module compiles from source:
    lawloop's hooks and each kernel of lawloop or blocked that names one of
    them or another copied kernel (so that it calls the law's), to a
    fixed point; every other kernel is imported (and compiled, or loaded, once
    for every law)."""
    pools = {lawloop: _kernels(lawloop), blocked: _kernels(blocked)}
    chosen = {("_control", lawloop), ("_init_lane", lawloop), ("_finish_lane", lawloop)}
    names = set(HOOKS)
    grew = True
    while grew:
        grew = False
        for mod, pool in pools.items():
            for name, py in pool.items():
                if name in HOOKS or (name, mod) in chosen:
                    continue
                if names & set(py.__code__.co_names):
                    chosen.add((name, mod))
                    names.add(name)
                    grew = True
    order = {mod: list(pool) for mod, pool in pools.items()}
    return sorted(((m, n) for n, m in chosen),
                  key=lambda mn: (mn[0] is blocked, order[mn[0]].index(mn[1])))


def module_source(law: Law) -> str:
    """The text of the law's driver module."""
    todo = copied()
    defined = set(HOOKS) | {"_law", "N_LAW_COLUMNS", "N_LAW_METRICS"} | {n for _, n in todo}
    bodies: list[str] = []
    imports: dict[str, set[str]] = {}
    for mod, name in todo:
        py = _kernels(mod)[name]
        bodies.append(inspect.getsource(py))
        for g in py.__code__.co_names:
            if g not in defined and g in vars(mod) and not g.startswith("__"):
                imports.setdefault(mod.__name__, set()).add(g)
    head = [f"# The drivers of law {law.name!r} (its file's sha256 {law.source_hash}),",
            "# written by quadsmc.laws.build from core/lawloop.py and core/blocked.py; numba",
            "# caches its compiled functions beside it. Do not edit: a new file replaces it.",
            "import math  # noqa: F401", "",
            "import numba  # noqa: F401", "import numpy as np  # noqa: F401", "",
            "from quadsmc.core import layout as L",
            "from quadsmc.core.blocked import _estimates, _measured",
            "from quadsmc.core.fmath import update",
            "from quadsmc.core.jit import ijit, jit"]
    for m in sorted(imports):
        names = sorted(imports[m] - {"L", "math", "np", "numba", "ijit", "jit", "update"})
        if names:
            head.append(f"from {m} import {', '.join(names)}  # noqa: F401")
    head += ["from quadsmc.laws.build import compiled_law", "",
             f"_law = compiled_law({key_of(law)!r})",
             f"_N_LAW_PARAMS = {len(law.params)}",
             f"N_LAW_COLUMNS = {L.N_CH * len(law.params)}",
             "N_LAW_METRICS = 1   # core/lawloop.py: t of the first non-finite u", "", ""]
    return "\n".join(head) + _law_ch_source(law) + "\n\n" + "\n\n".join(bodies)


def module_path(law: Law) -> tuple[Path, str]:
    """Where the law's driver module lives, and its text: the name carries a
    digest of the core's sources, the law's file and the text, so the same
    law file (wherever it is) finds the same module and an edited one a new
    one."""
    text = module_source(law)
    digest = hashlib.sha256((_core_digest() + law.source_hash + text).encode()).hexdigest()[:20]
    return cache_dir() / f"law_{law.name}_{digest}.py", text


def drivers(law: Law):
    """The law's driver module (``_init_blocks``, ``_phase``, ``_run_traced``,
    ``N_LAW_COLUMNS``), written and imported once per process; compiling its
    functions happens at their first call (or loads from numba's cache)."""
    if law.builtin:
        raise ValueError(f"{law.name} is a built-in law: it runs on core.blocked's drivers")
    key = key_of(law)
    if key in _DRIVERS:
        return _DRIVERS[key]
    compile_law(law)
    path, text = module_path(law)
    root, stem = path.parent, path.stem
    try:
        root.mkdir(parents=True, exist_ok=True)
        if not path.exists():
            tmp = root / f".{stem}.{os.getpid()}.tmp"
            tmp.write_text(text)
            os.replace(tmp, path)
    except OSError as e:
        raise LawError(f"law {law.name}: cannot write its drivers into {root} ({e.strerror}); "
                       f"set {LAW_CACHE_ENV} to a writable directory") from None
    name = f"quadsmc_{stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover - a .py file always has one
        raise LawError(f"law {law.name}: cannot import its drivers from {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _DRIVERS[key] = mod
    return mod

