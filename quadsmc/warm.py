"""Compile (or load from numba's cache) the kernels before a run, and say so.

The first run after an install, or after a change to ``quadsmc/core``,
compiles the kernels: about a minute on a laptop core, during which nothing
else happens. :func:`warm` makes that visible (a line or a spinner on stderr)
and keeps it out of the timed run: the CLI calls it before a sweep or a
simulation, so the printed samples/s is the kernel's speed, not the compiler's.
``quadsweep warmup`` calls it alone, for Docker images, CI and Dask workers.

Whether a compile is needed is read from numba's cache index of each kernel
the Python drivers call (``core/blocked.py``): an entry for this CPU and this
bytecode means a load. The guess is only used to decide what to print; the
outcome (:attr:`Warmup.compiled`) comes from numba's own hit/miss counters.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["COMPILE_SECONDS", "Warmup", "entry_kernels", "needs_compile", "notice_text", "warm"]

#: What the notice promises before any compile was measured here: a cold
#: compile of every kernel took 37-60 s on an idle core of the machines we
#: measured (several minutes on a loaded one). After a compile its time is kept
#: beside the cache (:data:`SECONDS_FILE`) and the next notice quotes that.
COMPILE_SECONDS = 60
SECONDS_FILE = "quadsmc-compile-seconds"


def notice_text() -> str:
    """``compiling the simulation kernels, first run only, about N s ...``."""
    from ._cache import kernel_cache_dir
    seconds = COMPILE_SECONDS
    try:
        seconds = max(10, int(round(float((kernel_cache_dir() / SECONDS_FILE).read_text()), -1)))
    except (OSError, ValueError):
        pass
    return (f"compiling the simulation kernels, first run only, about {seconds} s "
            "(quadsweep warmup does it ahead)")


@dataclass(frozen=True)
class Warmup:
    """What :func:`warm` did: ``compiled`` (False: loaded from the cache, or
    already in this process), the seconds it took, the kernels it touched and
    the cache directory."""

    compiled: bool
    seconds: float
    kernels: tuple[str, ...]
    cache_dir: str

    def as_dict(self) -> dict:
        return {"compiled": self.compiled, "seconds": round(self.seconds, 3),
                "kernels": list(self.kernels), "cache_dir": self.cache_dir}


def entry_kernels() -> dict[str, object]:
    """The numba dispatchers that the Python drivers of ``core/blocked.py`` call
    (read from their bytecode, so a renamed or added kernel is found), by name.
    Empty with ``QUADSMC_NO_JIT=1``. Their callees compile with them."""
    from numba.core.registry import CPUDispatcher

    from .core import blocked
    found = {}
    for driver in (blocked.run_batch_blocked, blocked._run_group, blocked.run_traced):
        for name in driver.__code__.co_names:
            obj = getattr(blocked, name, None)
            if isinstance(obj, CPUDispatcher):
                found[name] = obj
    return found


def _cached(dispatcher) -> bool:
    """True if numba's cache holds an entry of ``dispatcher`` for this CPU
    and this bytecode (or it is compiled in this process already)."""
    if dispatcher.signatures:
        return True
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        want = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
        return any(tuple(key[1:]) == want for key in index)
    except Exception:  # numba internals moved: assume the worst, only the notice depends on it
        return False


def needs_compile() -> bool:
    """Whether running a sweep or a simulation now would compile a kernel."""
    return not all(_cached(d) for d in entry_kernels().values())


def _tiny_table() -> np.ndarray:
    """Two short paper-scenario rows: one for the batch driver, one traced."""
    from .params import Scenario
    row = Scenario({"sim.horizon": 0.01}).row
    return np.ascontiguousarray(np.tile(row, (2, 1)))


def _hits_and_misses(kernels) -> tuple[int, int]:
    hits = sum(sum(d.stats.cache_hits.values()) for d in kernels.values())
    misses = sum(sum(d.stats.cache_misses.values()) for d in kernels.values())
    return hits, misses


def warm(notice: Callable[[str], object] | None = None, *, always_notice: bool = False) -> Warmup:
    """Compile or load every kernel a sweep and a simulation run.

    ``notice(text)`` is called with :func:`notice_text` before a compile (when
    :func:`needs_compile` says one is coming, or always with
    ``always_notice``); it may return a context manager (a spinner), which is
    held for the duration.
    """
    import contextlib

    from ._cache import kernel_cache_dir
    from .simulate import run_table
    kernels = entry_kernels()
    coming = needs_compile()
    before = _hits_and_misses(kernels)
    held = notice(notice_text()) if notice is not None and (coming or always_notice) else None
    t0 = time.perf_counter()
    with held if hasattr(held, "__enter__") else contextlib.nullcontext():
        run_table(_tiny_table(), trace_rows=[0], n_threads=None)
    seconds = time.perf_counter() - t0
    after = _hits_and_misses(kernels)
    compiled = after[1] > before[1]
    if compiled:
        try:   # what the next notice quotes (after a change of the core, say)
            (kernel_cache_dir() / SECONDS_FILE).write_text(f"{seconds:.1f}\n")
        except OSError:
            pass
    return Warmup(compiled, seconds, tuple(sorted(kernels)), str(kernel_cache_dir()))
