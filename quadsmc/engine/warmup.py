"""Compile (or load from numba's cache) the kernels before a run, and say so.

The first run after an install, or after a change to ``quadsmc/core``,
compiles the kernels: about 25 s for the paper scenario on the 2-CPU
machine we measure on, more for a study with options, during which nothing
else happens. :func:`warm` makes that visible (a line or a spinner on stderr)
and keeps it out of the timed run: the CLI calls it before a sweep or a
simulation, so the printed samples/s is the kernel's speed, not the compiler's.
``quadsweep warmup`` calls it alone, to compile ahead of time (Docker
images, CI, Dask workers, or before a first run on a busy machine).

The drivers are compiled per *option-path mask* (``core/blocked.py``,
:func:`~quadsmc.core.blocked.table_paths`): a study compiles only the option
loops its samples use, so the paper scenario compiles none of them. ``warm``
takes the mask to compile (default: the paper scenario's), or a function that
finds it, run once the notice is up (finding it compiles the set-up kernels).

On a cold cache with two cores or more, a second process compiles the step
loop's option loops from the other end meanwhile (:mod:`quadsmc.engine.reverse`,
``QUADSMC_COMPILE_HELPER=0`` turns it off): 22.5-24.0 s instead of 28.6 s
for the paper scenario's first study here.

Whether a compile is needed is read from numba's cache index of each kernel
the Python drivers call: an entry for this CPU, this bytecode and (for the
step drivers) this mask means a load. The guess is only used to decide what
to print; the outcome (:attr:`Warmup.compiled`) comes from numba's own
hit/miss counters.
"""
from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["COMPILE_SECONDS", "Warmup", "entry_kernels", "needs_compile", "notice_text",
           "setup_ready", "warm"]

#: What the notice promises before any compile was measured here: a cold
#: first run of a study took 23-36 s on the 2-CPU machine we measure on
#: (benchmarks/README.md), twice that on a loaded machine. After a compile
#: its time is kept beside the cache (:data:`SECONDS_FILE`) and the next
#: notice quotes that.
COMPILE_SECONDS = 30
SECONDS_FILE = "quadsmc-compile-seconds"


def notice_text() -> str:
    """``compiling the simulation kernels, first run only, about N s ...``."""
    from quadsmc.engine.cache import kernel_cache_dir
    seconds = COMPILE_SECONDS
    with contextlib.suppress(OSError, ValueError):
        seconds = max(10, int(round(float((kernel_cache_dir() / SECONDS_FILE).read_text()), -1)))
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
    #: the option loops compiled in (names of ``core.layout.BLOCK_PATHS``)
    paths: tuple[str, ...] = ()
    #: the same as the option-path mask (one bool per loop)
    mask: tuple[bool, ...] = ()

    def as_dict(self) -> dict:
        return {"compiled": self.compiled, "seconds": round(self.seconds, 3),
                "kernels": list(self.kernels), "paths": list(self.paths),
                "cache_dir": self.cache_dir}


def entry_kernels() -> dict[str, object]:
    """The numba dispatchers that the Python drivers of ``core/blocked.py`` call
    (read from their bytecode, so a renamed or added kernel is found), by name.
    Empty with ``QUADSMC_NO_JIT=1``. Their callees compile with them."""
    from numba.core.registry import CPUDispatcher

    from quadsmc.core import blocked
    found: dict[str, object] = {}
    for driver in (blocked.run_batch_blocked, blocked._run_group, blocked._run_phase,
                   blocked.run_traced, blocked._paths_array):
        for name in driver.__code__.co_names:
            obj = getattr(blocked, name, None)
            if isinstance(obj, CPUDispatcher):
                found[name] = obj
    return found


#: the entry kernels compiled once per option-path mask (their last
#: arguments are the mask's compile-time switches, core.blocked.switches)
PER_MASK = ("_phase", "_run_traced")


def _switch_types(mask) -> tuple:
    from numba import types
    return tuple(types.int64 if m else types.none for m in mask)


def _cached(dispatcher, mask=None) -> bool:
    """True if numba's cache holds an entry of ``dispatcher`` for this CPU
    and this bytecode (or it is compiled in this process already); with a
    ``mask``, an entry whose trailing switch arguments are that mask's."""
    want_tail = None if mask is None else _switch_types(mask)

    def fits(sig) -> bool:
        return want_tail is None or tuple(sig[-len(want_tail):]) == want_tail

    if any(fits(sig) for sig in dispatcher.signatures):
        return True
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        want = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
        return any(tuple(key[1:]) == want and fits(key[0]) for key in index)
    except Exception:  # numba internals moved: assume the worst (a notice, a warm-up: time only)
        return False


def _paper_mask() -> tuple[bool, ...]:
    """The paper scenario's mask: no option loop (tests/test_paths.py checks
    that against ``table_paths``), every one with ``QUADSMC_OPTION_LOOPS=all``."""
    from quadsmc.core.layout import N_PATHS
    from quadsmc.engine.runner import compile_all_loops
    return (compile_all_loops(),) * N_PATHS


def setup_ready(kernels=None) -> bool:
    """Whether the set-up kernels (those that finding a table's option-path
    mask runs) are compiled in this process or in numba's cache; ``kernels``:
    :func:`entry_kernels`, if the caller has them."""
    kernels = entry_kernels() if kernels is None else kernels
    return all(_cached(d) for name, d in kernels.items() if name not in PER_MASK)


def needs_compile(mask=None) -> bool:
    """Whether running a sweep or a simulation whose option-path mask is
    ``mask`` (default: the paper scenario's) would compile a kernel now."""
    mask = _paper_mask() if mask is None else tuple(mask)
    return not all(_cached(d, mask if name in PER_MASK else None)
                   for name, d in entry_kernels().items())


def _tiny_table() -> np.ndarray:
    """Two short paper-scenario rows: one for the batch driver, one traced."""
    from quadsmc.scenario.params import Scenario
    row = Scenario({"sim.horizon": 0.01}).row
    return np.ascontiguousarray(np.tile(row, (2, 1)))


@contextlib.contextmanager
def _reverse_helper(mask):
    """While the body compiles the drivers for ``mask`` (None: nothing to
    compile), a second process compiles the step loop's option loops from the
    other end (:mod:`quadsmc.engine.reverse`), on a machine with two cores or
    more and unless ``QUADSMC_COMPILE_HELPER=0``; stopped when the body ends.
    It writes only numba's cache entries, as this process does."""
    import os
    import subprocess
    import sys

    from quadsmc.engine import max_threads
    from quadsmc.settings import compile_helper
    if mask is None or not compile_helper() or max_threads() < 2:
        yield
        return
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "quadsmc.engine.reverse",
             "".join("1" if m else "0" for m in mask), str(os.getpid())],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:         # no process to spare: compile alone, as without it
        yield
        return
    try:
        yield
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait()


def _hits_and_misses(kernels) -> tuple[int, int]:
    hits = sum(sum(d.stats.cache_hits.values()) for d in kernels.values())
    misses = sum(sum(d.stats.cache_misses.values()) for d in kernels.values())
    return hits, misses


def warm(notice: Callable[[str], object] | None = None, *, always_notice: bool = False,
         paths=None) -> Warmup:
    """Compile or load every kernel a sweep and a simulation run.

    ``paths``: the option-path mask to compile (``core.blocked.table_paths``
    of the study's rows; default: the paper scenario's), or a function of no
    arguments that returns it (called once the notice is up, when finding the
    mask itself needs a compile).

    ``notice(text)`` is called with :func:`notice_text` before a compile (when
    :func:`needs_compile` says one is coming, or always with
    ``always_notice``); it may return a context manager (a spinner), which is
    held for the duration.
    """
    import contextlib

    from quadsmc.engine.cache import kernel_cache_dir
    from quadsmc.engine.runner import run_table
    kernels = entry_kernels()
    mask = None
    if not callable(paths):
        mask = _paper_mask() if paths is None else tuple(paths)
    elif setup_ready(kernels):      # finding the mask compiles nothing
        mask = tuple(paths())
    coming = mask is None or needs_compile(mask)
    before = _hits_and_misses(kernels)
    held = notice(notice_text()) if notice is not None and (coming or always_notice) else None
    t0 = time.perf_counter()
    with held if isinstance(held, contextlib.AbstractContextManager) else contextlib.nullcontext():
        if mask is None:
            mask = tuple(paths())
        # a mask known up front was checked above; one found just now, here
        helper = needs_compile(mask) if callable(paths) else coming
        with _reverse_helper(mask if helper else None):
            run_table(_tiny_table(), trace_rows=[0], n_threads=None, paths=mask)
    seconds = time.perf_counter() - t0
    after = _hits_and_misses(kernels)
    compiled = after[1] > before[1]
    if compiled:
        with contextlib.suppress(OSError):   # what the next notice quotes
            (kernel_cache_dir() / SECONDS_FILE).write_text(f"{seconds:.1f}\n")
    from quadsmc.core.blocked import path_names
    return Warmup(compiled, seconds, tuple(sorted(kernels)), str(kernel_cache_dir()),
                  path_names(mask), tuple(mask))
