"""Budgets: every quantity derived from the input is checked finite and within
a stated limit *before* anything runs or is written (docs/data-safety.md).

A step count, a trace length, a grid product, a sample count, a chunk, a bin
count: each is computed here in exact (Python int) or checked floating-point
arithmetic, so an input such as ``sim.horizon=1e308`` or ``sim.dt=1e-300`` is
refused with one line naming the parameter instead of overflowing into a
kernel that would then read memory it never wrote.

The limits are module constants; they are generous for real studies and far
below what would exhaust a workstation.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from quadsmc.core import layout as L
from quadsmc.errors import ParameterError, UserError

#: integration steps of one sample (sim.horizon / sim.dt): 1e8 is 100 000 s at
#: the paper's 1 ms, about 4 s of compute per sample
MAX_STEPS = 10 ** 8
#: memory of one recorded trajectory at its peak: points x columns x 8 bytes
#: times the copies alive at once (TRACE_COPIES for a written trajectory)
MAX_TRACE_BYTES = 2 ** 30
#: the peak of a trajectory on its way to disk, in copies of the recorded
#: array: the array (the DataFrame is a view of it), Arrow's columns, and
#: the Parquet writer's pages (measured: 2.2 x the array)
TRACE_COPIES = 2.25
#: samples of one sweep (n x grid points); part names have room for 1e9
MAX_SAMPLES = 10 ** 7
#: sample-steps of one sweep (about 5 days on one core at 40 ns each)
MAX_SAMPLE_STEPS = 10 ** 13
#: memory of the sampling plan (samples x varied patterns x 8 bytes)
MAX_PLAN_BYTES = 2 ** 30
#: samples per chunk (one chunk's table and frame stay below ~200 MB)
MAX_CHUNK = 100_000
#: bins of summarize --by and plot (per axis)
MAX_BINS = 1000
#: local Dask worker processes
MAX_WORKERS = 256
#: size of a definition file read: sweep, tuning or --params file (TOML)
MAX_SWEEP_FILE_BYTES = 2 ** 20
#: levels of arrays and tables inside one another in a definition file or a
#: file's JSON metadata (quadsmc's own need at most 6)
MAX_NESTING = 32
#: magnitude of any finite parameter value (SI units): far beyond any
#: quadrotor, small enough that the kernel's sums of squares cannot overflow
MAX_MAGNITUDE = 1e30
#: seconds to connect to a Dask scheduler before giving up
SCHEDULER_TIMEOUT = 10.0


def _size(nbytes: float) -> str:
    for unit, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= k:
            return f"{nbytes / k:.3g} {unit}"
    return f"{nbytes:.0f} B"


def whole_number(option: str, value, low: int = 1, high: int | None = None) -> int:
    """``value`` as an int in [low, high], or a one-line UserError naming ``option``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise UserError(f"{option}: must be a whole number; got {value!r}")
    value = int(value)
    if value < low or (high is not None and value > high):
        rng = f">= {low}" if high is None else f"in {low}..{high}"
        raise UserError(f"{option}: must be {rng}; got {value}")
    return value


def steps(table: np.ndarray) -> np.ndarray:
    """Steps per row, checked: sim.horizon / sim.dt finite, >= 1 and <= MAX_STEPS.

    Returns the float ratio (the caller checks it is whole)."""
    dt = table[:, L.P_DT]
    horizon = table[:, L.P_HORIZON]
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        ratio = horizon / dt
    bad = ~(np.isfinite(ratio) & (ratio >= 0.5) & (ratio <= MAX_STEPS))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" in sample {i}" if len(table) > 1 else ""
        raise ParameterError("sim.horizon", f"sim.horizon / sim.dt = {horizon[i]:g} / {dt[i]:g} = "
                             f"{ratio[i]:.3g} steps; must be 1 to {MAX_STEPS:.0e} steps "
                             f"(the step budget){where}")
    return ratio


def check_run(table: np.ndarray, trace_rows: Iterable[int] = (), every=1, copies: float = 1) -> tuple:
    """Before a kernel call: step counts within budget and recorded traces,
    ``copies`` of each alive at once, within ``MAX_TRACE_BYTES`` (called first
    thing in ``run_table``; ``simulate`` asks for TRACE_COPIES).
    Returns ``trace_rows`` as a tuple (an iterator is read once, here)."""
    trace_rows = tuple(trace_rows)
    try:
        table = np.asarray(table, dtype=np.float64)
        rows = sorted(set(int(r) for r in trace_rows))
    except (TypeError, ValueError):
        return trace_rows  # run_table reports them
    if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] != L.N_PARAMS:
        return trace_rows  # run_table reports the shape
    ratio = steps(table)
    if not rows or not (isinstance(every, (int, np.integer)) and every >= 1):
        return trace_rows
    if not (rows[0] >= 0 and rows[-1] < len(table)):
        return trace_rows  # run_table reports the rows
    n_steps = int(np.rint(ratio[rows]).max())
    points = n_steps // int(every) + 1
    need = float(points) * L.N_TRACE * 8 * len(rows) * copies
    if need > MAX_TRACE_BYTES:
        k = math.ceil(need / MAX_TRACE_BYTES * every)
        held = "" if copies == 1 else f", {copies:g} times that at its peak on the way to disk"
        raise ParameterError("sim.horizon", f"the trajectory would need {_size(need)} "
                             f"({points} points x {L.N_TRACE} columns{held}); the budget is "
                             f"{_size(MAX_TRACE_BYTES)}: record fewer points (--every {k}) "
                             "or shorten sim.horizon")
    return trace_rows


def check_sweep(n: int, grid_sizes: Iterable[int], n_patterns: int) -> int:
    """Exact sample count n x prod(grid sizes) within MAX_SAMPLES and the plan
    within MAX_PLAN_BYTES; returns it."""
    sizes = [int(s) for s in grid_sizes]
    total = int(n) * math.prod(sizes)
    if total > MAX_SAMPLES:
        what = f"n {n} x {' x '.join(map(str, sizes))} grid points" if sizes else f"n {n}"
        raise ParameterError("n", f"{what} = {total:.3g} samples; the budget is "
                                  f"{MAX_SAMPLES:.0e} samples per sweep (split it by seed or by grid)")
    need = total * max(1, n_patterns) * 8
    if need > MAX_PLAN_BYTES:
        raise ParameterError("n", f"the sampling plan would need {_size(need)}; the budget is "
                                  f"{_size(MAX_PLAN_BYTES)}")
    return total


def check_work(n_total: int, worst_steps: float) -> None:
    """Total sample-steps within MAX_SAMPLE_STEPS (largest step count x samples)."""
    worst = float(worst_steps)
    work = worst * n_total
    if work > MAX_SAMPLE_STEPS:
        raise ParameterError("n", f"{n_total} samples x up to {worst:.3g} steps = {work:.3g} "
                                  f"sample-steps; the budget is {MAX_SAMPLE_STEPS:.0e}")


def check_threads(n) -> int | None:
    """--threads: None (every core) or 1..numba's thread count."""
    if n is None:
        return None
    from quadsmc.engine import max_threads  # numba set up before its first import
    return whole_number("--threads", n, 1, max_threads())


def check_metrics(table: np.ndarray, metrics: np.ndarray) -> None:
    """After a kernel call: every row's t_end is finite and within its horizon
    (the kernel writes it last; anything else means the row was not run)."""
    t_end = metrics[:, L.METRIC_NAMES.index("t_end")]
    horizon = table[:, L.P_HORIZON]
    dt = table[:, L.P_DT]
    bad = ~(np.isfinite(t_end) & (t_end >= 0) & (t_end <= horizon + dt))
    if bad.any():  # pragma: no cover - a kernel bug, not bad input
        i = int(np.flatnonzero(bad)[0])
        raise RuntimeError(f"kernel returned t_end = {t_end[i]!r} for a {horizon[i]!r} s horizon "
                           f"(row {i}); refusing to report its metrics")
    alive = metrics[:, L.M_DIVERGED] == 0
    inf = np.isinf(metrics) & alive[:, None]
    if inf.any():
        i, j = (int(k[0]) for k in np.nonzero(inf))
        raise UserError(f"{L.METRIC_NAMES[j]} overflowed to inf in a run that did not diverge "
                        f"(row {i}): its inputs are beyond what float64 can measure; refusing "
                        "to report it")
