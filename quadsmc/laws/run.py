"""Running tables under a law: its parameters as named parameters, and the
drivers it runs on.

A law's parameters are named ``gain.<ch>.<name>`` (``gain.*.<name>`` for
all four channels), like every other parameter; :func:`split` takes them out
of a mapping of overrides, :func:`law_table` turns them into the law's
columns, which follow the ``N_PARAMS`` of the parameter table when the
drivers run. A built-in law runs on the built-in drivers with
``control.kind`` set to it.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from ..core import layout as L
from ..errors import ParameterError, shown
from .declare import Law
from .load import resolve


def _expand(law: Law, key: str) -> list[str] | None:
    """The law columns ``key`` names (``*`` for the channel), or None."""
    names = law.columns()
    if key in names:
        return [key]
    if "*" in key:
        got = [key.replace("*", ch) for ch in L.CHANNELS]
        if all(n in names for n in got):
            return got
    return None


def split(law, overrides: Mapping | None) -> tuple[dict, dict]:
    """``overrides`` as (the parameter table's, the law's): a key naming a
    parameter of the law goes to the second (a built-in law's parameters
    are the table's own)."""
    law = resolve(law)
    main, own = {}, {}
    for key, value in (overrides or {}).items():
        if not law.builtin and _expand(law, str(key)) is not None:
            own[key] = value
        else:
            main[key] = value
    return main, own


def _value(name: str, text) -> float:
    if isinstance(text, (bool, list, tuple, dict, set)):
        raise ParameterError(name, f"expected a number, got {shown(text)}")
    try:
        return float(text)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, f"cannot read {shown(text)} as a number") from None


def law_table(law, n: int, overrides: Mapping | None = None) -> np.ndarray:
    """The law's (n, 4·k) columns: its defaults, ``overrides`` (its names or
    ``*`` patterns, a scalar or n values each) applied, every rule checked."""
    law = resolve(law)
    cols = law.columns()
    table = np.tile(np.asarray(law.defaults(), dtype=np.float64), (n, 1)) if cols \
        else np.zeros((n, 0))
    for key, value in (overrides or {}).items():
        names = _expand(law, str(key))
        if names is None:
            raise ParameterError(str(key), f"not a parameter of law {law.name} (its: "
                                           f"{', '.join('gain.*.' + p.name for p in law.params) or 'none'})")
        for name in names:
            if isinstance(value, (str, int, float, np.number)):
                table[:, cols.index(name)] = _value(name, value)
                continue
            arr = np.asarray(value, dtype=np.float64)
            if arr.ndim == 0 or arr.shape == (n,):
                table[:, cols.index(name)] = arr
            else:
                raise ParameterError(name, f"needs a scalar or {n} values; got shape {arr.shape}")
    for k, name in enumerate(cols):
        spec = law.spec(name)
        bad = [i for i, v in enumerate(table[:, k]) if spec.breaks(float(v))]
        if bad:
            from .declare import RULES
            where = f" in sample {bad[0]}" if n > 1 else ""
            raise ParameterError(name, f"must be {RULES[spec.rule]}; got {table[bad[0], k]!r}{where}")
    return table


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


def split_assignments(law, texts) -> tuple[list[str], dict]:
    """``--set`` strings as (those for the parameter table, the law's
    {name: value}); ``*`` patterns of the law's names expand to its columns."""
    law = resolve(law)
    main, own = [], {}
    for text in texts or ():
        name, eq, value = str(text).partition("=")
        names = _expand(law, name.strip()) if eq and not law.builtin else None
        if names is None:
            main.append(text)
        else:
            for n in names:
                own[n] = _value(n, value.strip())
    return main, own


def simulate(scenario=None, *, law, every: int = 1):
    """:func:`quadsmc.simulate` under ``law``: ``scenario`` (a mapping) may
    name the law's parameters beside the table's. The trajectory's
    ``frame.attrs["law"]`` records the law (name, origin, source SHA-256) and
    its parameter values."""
    import pandas as pd

    from ..core import layout as L
    from ..engine.runner import Trajectory
    from ..limits import TRACE_COPIES, check_run
    from ..results.columns import unit_of
    from ..scenario.params import Scenario
    law = resolve(law)
    over = dict(scenario.overrides) if isinstance(scenario, Scenario) else dict(scenario or {})
    main, own = split(law, over)
    if law.builtin:
        main["control.kind"] = law.name
    scenario = Scenario(main)
    vals = None if law.builtin else law_table(law, 1, own)
    check_run(scenario.row[None, :], [0], every, copies=TRACE_COPIES)
    res = run_table(scenario.row[None, :], law, vals, trace_rows=[0], every=every)
    frame = pd.DataFrame(res.traces[0], columns=list(L.TRACE_NAMES), copy=False)
    frame.attrs["units"] = {c: unit_of(c) for c in frame.columns}
    frame.attrs["law"] = record(law, vals)
    metrics = dict(zip(L.METRIC_NAMES, res.metrics[0].tolist()))
    return Trajectory(scenario, frame, metrics, res.status(0))


def record(law, values: np.ndarray | None = None) -> dict:
    """What a result keeps of the law that made it: name, origin, source
    SHA-256, parameter names and state size, and (one row) its values."""
    law = resolve(law)
    out = law.record()
    if values is not None and len(values) == 1:
        out["values"] = dict(zip(law.columns(), (float(v) for v in values[0])))
    return out
