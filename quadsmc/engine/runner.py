"""Run parameter tables through the kernel: the Python face of ``quadsmc.core``.

Python validates and allocates; the time loop and the loop over samples live
in the compiled kernel.
"""
from __future__ import annotations

import contextlib
import enum
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from quadsmc.core import layout as L
from quadsmc.core.blocked import run_batch_blocked, run_traced, table_paths
from quadsmc.limits import check_run
from quadsmc.scenario.params import ParameterError, Scenario, check_driver, validate_table
from quadsmc.scenario.specs import N_PARAMS, column

__all__ = ["Status", "RunResult", "run_table", "simulate", "Trajectory", "threads",
           "option_paths"]

def compile_all_loops() -> bool:
    """True with ``QUADSMC_OPTION_LOOPS=all`` (:func:`quadsmc.settings.option_loops`)."""
    from quadsmc.settings import option_loops
    return option_loops() == "all"


def option_paths(table: np.ndarray) -> tuple[bool, ...]:
    """The option-path mask a table runs on: :func:`~quadsmc.core.blocked.table_paths`
    of its rows, or every loop with ``QUADSMC_OPTION_LOOPS=all``."""
    if compile_all_loops():
        return (True,) * L.N_PATHS
    return table_paths(table)


class Status(enum.Enum):
    """How a sample ended; ``.message`` says it in words."""

    FINISHED = 0
    DIVERGED = 1
    LAW_NONFINITE = 2

    @property
    def message(self) -> str:
        return {
            Status.FINISHED: "ran to the horizon",
            Status.DIVERGED: "diverged (non-finite state, |phi| or |theta| reached "
                             "sim.max_angle, or |z - ref.alt| passed sim.max_alt_error)",
            Status.LAW_NONFINITE: "diverged: the control law returned a non-finite u",
        }[self]


@contextlib.contextmanager
def threads(n: int | None):
    """Run the enclosed kernels on ``n`` numba threads (None: leave as is)."""
    if n is None:
        yield
        return
    from quadsmc.engine import max_threads
    if not 1 <= n <= max_threads():
        raise ParameterError("threads", f"must be in 1..{max_threads()}; got {n}")
    old = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(old)


@dataclass(frozen=True)
class RunResult:
    """Kernel output for a table of N samples.

    metrics : (N, M) float64, columns ``layout.METRIC_NAMES``
    traces  : {row index: (R_i, N_TRACE) float64}, columns ``layout.TRACE_NAMES``
    law_nonfinite : (N,) float64 or None; under a user law (quadsmc.laws),
        the time of the update whose u was not finite (NaN: none)
    """

    metrics: np.ndarray
    traces: Mapping[int, np.ndarray]
    law_nonfinite: np.ndarray | None = None

    def status(self, i: int) -> Status:
        if self.law_nonfinite is not None and np.isfinite(self.law_nonfinite[i]):
            return Status.LAW_NONFINITE
        return Status.DIVERGED if self.metrics[i, L.M_DIVERGED] else Status.FINISHED

    def metrics_frame(self):
        import pandas as pd
        return pd.DataFrame(self.metrics, columns=list(L.METRIC_NAMES))


def n_steps_of(table: np.ndarray) -> np.ndarray:
    """Steps per row, round(horizon / dt)."""
    return np.rint(table[:, column("sim.horizon")] / table[:, column("sim.dt")]).astype(np.int64)


def run_table(table: np.ndarray, *, trace_rows: Iterable[int] = (), every: int = 1,
              n_threads: int | None = None, validate: bool = True, paths=None,
              drivers=None, law_values: np.ndarray | None = None) -> RunResult:
    """Simulate every row of a resolved parameter table.

    Every row runs on the lane-blocked driver (``core/blocked.py``); traced
    rows run on its one-lane form, which calls the same step function and
    records the trajectory. A row's metrics depend on that row alone, bit for
    bit, whatever the batch, the thread count, and whether it is traced.

    Parameters
    ----------
    table : (N, P) float64
        From :func:`quadsmc.scenario.params.make_table` (resolved and validated).
    trace_rows : rows whose trajectory to record.
    every : record one point every ``every`` steps (the first and, when the
        step count is a multiple of ``every``, the last point included).
    n_threads : numba threads for this call (default: all).
    paths : the option loops to compile in (``core.blocked.table_paths``;
        default: :func:`option_paths`, those this table needs). A sweep passes
        the whole study's to each chunk, so that one compiled specialisation
        runs all of them.

    A first call compiles the drivers for its ``paths`` (numba caches them
    on disk; ``quadsweep warmup`` compiles them ahead of time).

    ``drivers`` and ``law_values`` (N, k): a user law's drivers and its
    parameter columns (``quadsmc.laws.run_table`` passes both).
    """
    trace_rows = check_run(table, trace_rows, every)   # step and trace budgets first
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != N_PARAMS:
        raise ValueError(f"table must have shape (N, {N_PARAMS}); got {table.shape}")
    if validate:
        validate_table(table)
    if not (isinstance(every, (int, np.integer)) and every >= 1):
        raise ParameterError("every", f"must be a positive whole number; got {every!r}")
    n = table.shape[0]
    rows = sorted(set(int(r) for r in trace_rows))
    if rows and not (rows[0] >= 0 and rows[-1] < n):
        raise ParameterError("trace_rows", f"must be row indices in 0..{n - 1}")
    if rows:
        check_driver(table[rows], "trace")
    if len(rows) < n:
        check_driver(table, "blocked")
    # the drivers see a user law's parameters after the table's (quadsmc.laws)
    full = table if law_values is None else np.ascontiguousarray(np.hstack([table, law_values]))
    n_m = L.N_METRICS + (0 if drivers is None else drivers.N_LAW_METRICS)
    metrics = np.full((n, n_m), np.nan)
    out = {}
    with threads(n_threads):
        if paths is None:   # one specialisation for the traced rows and the rest
            paths = option_paths(table)
        if rows:
            sub = np.asarray(rows, dtype=np.int64)
            steps = n_steps_of(table[sub])
            n_rec = int((steps // every + 1).max())
            traces = np.full((len(rows), n_rec, L.N_TRACE), np.nan)
            n_records = np.zeros(len(rows), dtype=np.int64)
            m_sub = np.full((len(rows), n_m), np.nan)
            run_traced(np.ascontiguousarray(full[sub]), int(every), traces, n_records, m_sub,
                       paths, drivers)
            metrics[sub] = m_sub
            out = {r: traces[k, : n_records[k]] for k, r in enumerate(rows)}
        rest = np.setdiff1d(np.arange(n), rows) if rows else None
        if rest is None:
            run_batch_blocked(full, metrics, paths, drivers)
        elif rest.size:
            m_rest = np.full((rest.size, n_m), np.nan)
            run_batch_blocked(np.ascontiguousarray(full[rest]), m_rest, paths, drivers)
            metrics[rest] = m_rest
    if drivers is None:
        return RunResult(metrics, out)
    return RunResult(np.ascontiguousarray(metrics[:, :L.N_METRICS]), out,
                     metrics[:, L.N_METRICS].copy())


@dataclass(frozen=True)
class Trajectory:
    """One simulated run: the long-format table and the metric row.

    ``frame`` is a pandas DataFrame with the columns ``layout.TRACE_NAMES``
    (``t``, the twelve states, U1..U4, d_<ch>, dhat_<ch>, s_<ch>), one row per
    recorded point; ``frame.attrs["units"]`` maps each column to its unit.

    >>> traj = simulate({"sim.horizon": 1.0}, every=100)
    >>> traj
    Trajectory(ran to the horizon; 11 points, t in [0, 1] s; overrides: sim.horizon=1)
    >>> traj.frame.attrs["units"]["phi_dot"], traj.frame.attrs["units"]["U1"]
    ('rad/s', 'N')
    """

    scenario: Scenario
    frame: Any             # pandas.DataFrame, columns layout.TRACE_NAMES
    metrics: Mapping[str, float]
    status: Status

    def __repr__(self) -> str:
        from quadsmc.scenario.specs import SPECS, format_value
        t = self.frame["t"]
        over = ", ".join(f"{k}={format_value(SPECS[k], float(v))}"
                         for k, v in self.scenario.overrides.items())
        span = f"t in [{t.iloc[0]:g}, {t.iloc[-1]:g}] s" if len(t) else "no points"
        return (f"Trajectory({self.status.message}; {len(self.frame)} points, {span}; "
                f"overrides: {over or 'none (the paper scenario)'})")

    def plot(self, out_dir, *, overwrite: bool = False) -> list:
        """Write the standard figures into ``out_dir`` (made if missing) and
        return their paths: the paper's figures 4-15 (one PNG each),
        ``overview.png``, ``sliding.png``, and the tracking figures
        ``path3d.png`` and ``tracking_error.png``. An existing figure there is
        replaced only with ``overwrite`` and only if quadsmc wrote it (its
        write record still matches); otherwise nothing is written and a
        UserError names it."""
        from pathlib import Path

        from quadsmc.errors import UserError
        from quadsmc.files.owned import file_problem
        from quadsmc.files.targets import OutputLock, temp_dir
        out_dir = Path(out_dir).resolve()      # ".", or a link to a directory: the real one
        if os.path.lexists(out_dir) and not os.path.isdir(out_dir):
            raise UserError(f"plot: {out_dir} exists and is not a directory")
        if out_dir == out_dir.parent:
            raise UserError(f"plot: {out_dir} is the root directory; name a directory for the "
                            "figures")
        with OutputLock(out_dir, option="plot") as lock:
            tmp = temp_dir(out_dir, lock)
            try:
                names = sorted(p.name for p in self.draw_figures(tmp))
                for n in names:
                    target = out_dir / n
                    if os.path.lexists(target):
                        why = file_problem(target)
                        if why or not overwrite:
                            raise UserError(f"{target}: exists" + (
                                f" and {why}; quadsmc replaces only what it can prove it wrote "
                                "(move it away)" if why else "; pass overwrite=True to replace "
                                "the figures"))
                out_dir.mkdir(parents=True, exist_ok=True)
                for n in names:
                    os.replace(tmp / n, out_dir / n)
                return [out_dir / n for n in names]
            finally:
                import shutil
                shutil.rmtree(tmp, ignore_errors=True)
                lock.register(tmp, False)

    def draw_figures(self, out_dir) -> list:
        """Draw the figures :meth:`plot` writes straight into the directory
        ``out_dir`` (a new one of the caller's) and return their paths."""
        from pathlib import Path

        from quadsmc.core import layout as L
        from quadsmc.figures.paths import tracking_figures
        from quadsmc.figures.plots import trajectory_figures
        out_dir = Path(out_dir)
        refs = {ch: self.scenario[f"ref.{ch}"] for ch in L.CHANNELS}
        return trajectory_figures(self.frame, refs, out_dir) + tracking_figures(self.frame, out_dir)

    def to_xarray(self):
        """The trajectory as an ``xarray.Dataset`` over the dimension ``t``: one
        variable per signal with its ``units`` attribute; the status, the
        overrides and the metrics in the dataset's attributes. Needs xarray
        (``pip install xarray``)."""
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("Trajectory.to_xarray needs xarray, which is not installed: "
                              "pip install xarray") from None
        import json
        units = self.frame.attrs.get("units", {})
        t = self.frame["t"].to_numpy()
        data = {c: ("t", self.frame[c].to_numpy(), {"units": units.get(c, "-")})
                for c in self.frame.columns if c != "t"}
        attrs = {"status": self.status.name, "overrides": json.dumps(dict(self.scenario.overrides))}
        attrs.update({f"metric_{k}": float(v) for k, v in self.metrics.items()})
        return xr.Dataset(data, coords={"t": ("t", t, {"units": "s"})}, attrs=attrs)


def simulate(scenario: Scenario | Mapping[str, float | str] | None = None, *,
             every: int = 1, law=None) -> Trajectory:
    """Run one scenario (default: the paper's) and return its :class:`Trajectory`.

    ``law``: a control law of :mod:`quadsmc.laws` (a name, ``PATH.py:NAME``,
    ``MODULE:NAME`` or a declared law) instead of ``control.kind``'s; the
    scenario may then set its parameters (``gain.*.<name>``).

    >>> traj = simulate({"sim.horizon": 1.0}, every=100)
    >>> list(traj.frame.columns[:3])
    ['t', 'phi', 'phi_dot']
    >>> traj.status
    <Status.FINISHED: 0>
    """
    import pandas as pd

    from quadsmc.limits import TRACE_COPIES
    from quadsmc.results.columns import unit_of

    drivers = vals = lw = None
    if law is not None:     # a law's parameters may be in the scenario: split them off
        from quadsmc.laws.build import drivers as law_drivers
        from quadsmc.laws.load import resolve
        from quadsmc.laws.values import law_table, split
        lw = resolve(law)
        over = dict(scenario.overrides) if isinstance(scenario, Scenario) else dict(scenario or {})
        main, own = split(lw, over)
        if lw.builtin:
            main["control.kind"] = lw.name
        scenario = Scenario(main)
        if not lw.builtin:
            vals = law_table(lw, 1, own)
            drivers = law_drivers(lw)
    if not isinstance(scenario, Scenario):
        scenario = Scenario(dict(scenario or {}))
    # the trace and the copy a Parquet write makes of it: the peak, counted first
    check_run(scenario.row[None, :], [0], every, copies=TRACE_COPIES)
    res = run_table(scenario.row[None, :], trace_rows=[0], every=every, drivers=drivers,
                    law_values=vals)
    # a view of the recorded array, not a copy (pandas >= 3 copies by default)
    frame = pd.DataFrame(res.traces[0], columns=list(L.TRACE_NAMES), copy=False)
    frame.attrs["units"] = {c: unit_of(c) for c in frame.columns}
    if lw is not None:
        from quadsmc.laws.values import record
        frame.attrs["law"] = record(lw, vals)
    metrics = dict(zip(L.METRIC_NAMES, res.metrics[0].tolist()))
    return Trajectory(scenario, frame, metrics, res.status(0))
