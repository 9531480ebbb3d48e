"""Running tables under a law: on the built-in drivers with
``control.kind`` set to a built-in law, on its own drivers otherwise."""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..core import layout as L
from .load import resolve
from .values import law_table


def run_table(table: np.ndarray, law, law_values: np.ndarray | None = None, *,
              trace_rows: Iterable[int] = (), every: int = 1, n_threads: int | None = None,
              paths=None, validate: bool = True):
    """:func:`quadsmc.engine.runner.run_table` under ``law``: a built-in law sets
    ``control.kind``; a user law runs on its own drivers, compiled (or
    loaded from the cache) first, with ``law_values`` (default: its
    defaults) as its parameters."""
    from ..engine.runner import run_table as run
    law = resolve(law)
    table = np.array(table, dtype=np.float64)
    if law.builtin:
        table[:, L.GLOBAL_PARAMS.index("control.kind")] = float(law.kind)
        return run(table, trace_rows=trace_rows, every=every, n_threads=n_threads, paths=paths,
                   validate=validate)
    from .build import drivers
    drv = drivers(law)
    vals = law_table(law, table.shape[0]) if law_values is None else \
        np.asarray(law_values, dtype=np.float64)
    if vals.shape != (table.shape[0], drv.N_LAW_COLUMNS):
        raise ValueError(f"law_values must have shape ({table.shape[0]}, {drv.N_LAW_COLUMNS}); "
                         f"got {vals.shape}")
    return run(table, trace_rows=trace_rows, every=every, n_threads=n_threads, paths=paths,
               drivers=drv, law_values=vals, validate=validate)


def simulate(scenario=None, *, law, every: int = 1):
    """:func:`quadsmc.simulate` under ``law`` (see there)."""
    from ..engine.runner import simulate as run_one
    return run_one(scenario, law=law, every=every)


def warm(law, notice=None, paths=None):
    """Compile (or load from the law cache) ``law``'s drivers for the
    option-path mask ``paths`` (default: the paper scenario's; a function
    giving it is called once), as :func:`quadsmc.engine.warmup.warm` does
    for the built-in drivers; ``quadsweep warmup --law`` calls it. A
    :class:`~quadsmc.engine.warmup.Warmup` says whether it compiled."""
    import time

    from quadsmc.core.blocked import path_names
    from quadsmc.engine.warmup import Warmup, _cached, _paper_mask, _tiny_table
    from quadsmc.laws.build import _DRIVERS, cache_dir, drivers, key_of

    mask = _paper_mask() if paths is None else tuple(paths() if callable(paths) else paths)
    t0 = time.perf_counter()
    coming = key_of(law) not in _DRIVERS
    drv = drivers(law)              # the law compiled and its module written: seconds
    kernels = {"_phase": drv._phase, "_run_traced": drv._run_traced}
    coming = coming and not all(_cached(d, mask) for d in kernels.values())
    held = notice(f"compiling the drivers of law {law.name}, first run of this law file only "
                  "(about as long as the kernels' first compile)") \
        if notice is not None and coming else None

    def counts():
        return tuple(sum(sum(getattr(d.stats, k).values()) for d in kernels.values())
                     for k in ("cache_hits", "cache_misses"))
    before = counts()
    import contextlib
    with held if isinstance(held, contextlib.AbstractContextManager) else contextlib.nullcontext():
        run_table(_tiny_table(), law, trace_rows=[0], paths=mask)
    return Warmup(counts()[1] > before[1], time.perf_counter() - t0, tuple(sorted(kernels)),
                  str(cache_dir()), path_names(mask), mask)
