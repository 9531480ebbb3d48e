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
