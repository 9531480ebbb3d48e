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
    """One simulated run: the trajectory as a wide table, and the metric row.

    ``frame`` is a pandas DataFrame with the columns ``layout.TRACE_NAMES``
    (``t``, the twelve states, U1..U4, d_<ch>, dhat_<ch>, s_<ch>, the
    references r_<ch>, r_x, r_y: docs/api.md says what each row holds), one
    row per recorded point; ``frame.attrs["units"]`` maps each column to its unit.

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
        why = self.divergence
        status = (f"diverged at t = {self.t_diverged:.4g} s: {why['text']}" if why
                  else self.status.message)
        return (f"Trajectory({status}; {len(self.frame)} points, {span}; "
                f"overrides: {over or 'none (the paper scenario)'})")

    @property
    def t_diverged(self) -> float | None:
        """When the run diverged [s], or None if it ran to the horizon."""
        if self.status is not Status.DIVERGED:
            return None
        t = float(self.metrics.get("t_diverged", float("nan")))
        return t if t == t else None

    @property
    def divergence(self) -> dict | None:
        """Which divergence test fired (SPEC §7), or None if the run
        finished: ``{criterion, channel, t, limit, last_t, last_value,
        text}``. The kernel records the test and its channel as it fires (the
        ``diverged_by`` and ``diverged_channel`` metrics, the codes of
        ``core.layout.DIVERGENCE``); the last recorded point is the last
        finite state before the step that diverged (that step's state is not
        kept)."""
        if self.t_diverged is None:
            return None
        return divergence_cause(self.frame, self.scenario, self.t_diverged,
                                self.metrics.get("diverged_by"),
                                self.metrics.get("diverged_channel"))

    def _repr_html_(self) -> str:
        """The status, the span and the overrides, and per channel the final
        |e|, the settling time, the largest |u| and the late RMS of d − d̂."""
        import html
        import math

        from quadsmc.results.columns import unit_of
        cols = (("final_abs_e", "final |e|"), ("settle_time", "settling"),
                ("max_abs_u", "max |u|"), ("rms_dtilde_late", "RMS d − d̂ (2nd half)"))

        def cell(name):
            v = float(self.metrics.get(name, float("nan")))
            return "—" if not math.isfinite(v) else f"{v:.4g} {html.escape(unit_of(name))}"
        head = "".join(f"<th>{html.escape(h)}</th>" for _, h in cols)
        rows = "".join(f"<tr><td>{ch}</td>" + "".join(f"<td>{cell(f'{k}_{ch}')}</td>"
                                                        for k, _ in cols) + "</tr>"
                       for ch in L.CHANNELS)
        return (f"<div class='quadsmc-trajectory'><p><code>{html.escape(repr(self))}</code></p>"
                f"<table><tr><th>channel</th>{head}</tr>{rows}</table>"
                "<p>settling: the time after which |e| stays below metric.&lt;ch&gt;.band; "
                "<code>.frame</code> holds the signals, <code>.plot()</code> draws them</p></div>")

    def _figure_makers(self) -> dict:
        """{figure name: draw(ax=None) -> Figure}, in the order the files are listed."""
        from quadsmc.figures import paths as path_figures
        from quadsmc.figures import plots
        refs = {ch: self.scenario[f"ref.{ch}"] for ch in L.CHANNELS}
        f, td = self.frame, self.t_diverged

        def panel(draw, *args):
            return lambda ax=None: draw(f, *args, ax=ax, t_diverged=td)

        def whole(draw, *args):
            def make(ax=None):
                if ax is not None:
                    raise TypeError(f"{draw.__name__} draws several panels; it takes no ax=")
                return draw(f, *args, t_diverged=td)
            return make
        makers = {}
        for ch in L.CHANNELS:
            out_no, in_no, dist_no = plots.PAPER_FIGURES[ch]
            makers[f"fig{out_no:02d}_{ch}_output"] = panel(plots.output_figure, ch, refs[ch])
            makers[f"fig{in_no:02d}_{ch}_input"] = panel(plots.input_figure, ch, refs[ch])
            makers[f"fig{dist_no:02d}_{ch}_disturbance"] = whole(plots.disturbance_figure, ch,
                                                                  refs[ch])
        makers["sliding"] = whole(plots.sliding_figure, refs)
        makers["overview"] = whole(plots.overview_figure, refs)
        makers["path3d"] = lambda ax=None: path_figures.path3d_figure(f, ax=ax)
        makers["tracking_error"] = whole(path_figures.tracking_error_figure)
        return makers

    def plot(self, which: str | None = None, *, ax=None):
        """The standard figures, drawn and returned, never written.

        With no ``which``: every figure as :class:`~quadsmc.figures.plots.Figures`
        (``{name: matplotlib.figure.Figure}``, shown inline in a notebook):
        the paper's figures 4-15 (``fig04_roll_output``, ...), ``sliding``,
        ``overview``, ``path3d`` and ``tracking_error``. With ``which`` (one of
        those names): that figure alone; ``ax=`` draws a one-panel figure
        (the outputs, the inputs, ``path3d``) into the caller's axes. A run
        that diverged has the time marked on every panel. Matplotlib's
        backend and settings are left as they are; :meth:`save_figures`
        writes the files.
        """
        from quadsmc.figures.plots import Figures
        makers = self._figure_makers()
        if which is None:
            if ax is not None:
                raise TypeError("plot: ax= draws one figure; name it, e.g. plot('overview')")
            return Figures({name: make() for name, make in makers.items()})
        if which not in makers:
            from quadsmc.errors import UserError
            hint = (" (to write the figures into a directory: save_figures(out_dir))"
                    if any(c in str(which) for c in "/\\.") else "")
            raise UserError(f"plot: {which!r} is not a figure of a trajectory; the figures are "
                            f"{', '.join(makers)}{hint}")
        return makers[which](ax=ax)

    def save_figures(self, out_dir, *, overwrite: bool = False, fmt=("png",)) -> list:
        """Write the figures of :meth:`plot` into ``out_dir`` (made if missing),
        one file per figure and format (``png``, ``svg``), and return their paths.
        An existing figure there is replaced only with ``overwrite`` and only
        if quadsmc wrote it (its write record still matches); otherwise
        nothing is written and a UserError names it."""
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
                names = sorted(p.name for p in self.draw_figures(tmp, fmt))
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

    def draw_figures(self, out_dir, fmt=("png",)) -> list:
        """Draw the figures :meth:`save_figures` writes straight into the
        directory ``out_dir`` (a new one of the caller's) and return their paths."""
        from pathlib import Path

        from quadsmc.figures.paths import tracking_figures
        from quadsmc.figures.plots import trajectory_figures
        out_dir = Path(out_dir)
        refs = {ch: self.scenario[f"ref.{ch}"] for ch in L.CHANNELS}
        td = self.t_diverged
        return (trajectory_figures(self.frame, refs, out_dir, fmt, t_diverged=td)
                + tracking_figures(self.frame, out_dir, fmt, t_diverged=td))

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


#: the divergence tests on the recorded signals: (criterion, trace column, channel, limit name)
_DIVERGENCE_TESTS = (("|phi| >= sim.max_angle", "phi", "roll", "sim.max_angle"),
                     ("|theta| >= sim.max_angle", "theta", "pitch", "sim.max_angle"),
                     ("|z - r_alt| > sim.max_alt_error", "z", "alt", "sim.max_alt_error"))


def divergence_cause(frame, scenario: Scenario, t_diverged: float, code=None,
                     channel_index=None) -> dict:
    """:attr:`Trajectory.divergence`: the test of ``core.model.diverged``
    that fired, by the kernel's ``code`` (``core.layout.DIVERGENCE``) when
    given, else the one the last two recorded points reach first when
    extrapolated to ``t_diverged``; ``channel_index`` names a non-finite
    state's channel."""
    import math
    t = frame["t"].to_numpy(float)
    known = None if code is None or not 1 <= code < len(L.DIVERGENCE) else L.DIVERGENCE[int(code)]
    best = None
    for criterion, col, channel, limit_name in _DIVERGENCE_TESTS:
        limit = float(scenario[limit_name])
        if known is not None and criterion != known:
            continue
        if not math.isfinite(limit) or not len(t):
            continue
        v = frame[col].to_numpy(float) - (frame["r_alt"].to_numpy(float) if col == "z" else 0.0)
        last = abs(v[-1])
        if len(t) > 1 and t[-1] > t[-2]:
            ahead = abs(v[-1] + (v[-1] - v[-2]) * (t_diverged - t[-1]) / (t[-1] - t[-2]))
        else:
            ahead = last
        reach = max(last, ahead) / limit
        if (known is not None or reach >= 1.0) and (best is None or reach > best[0]):
            best = (reach, criterion, col, channel, limit, last)
    last_t = float(t[-1]) if len(t) else math.nan
    if best is None:
        ch = (L.CHANNELS[int(channel_index)] if channel_index is not None
              and math.isfinite(channel_index) else None)
        on = f" on the {ch} channel" if ch else ""
        return {"criterion": "non-finite state", "channel": ch, "t": t_diverged, "limit": None,
                "last_t": last_t, "last_value": None,
                "text": f"the state became non-finite (inf or NaN){on} with no angle or altitude "
                        f"limit passed (last recorded point t = {last_t:.4g} s)"}
    _, criterion, col, channel, limit, last = best
    name = "|z - r_alt|" if col == "z" else f"|{col}|"
    unit = "m" if col == "z" else "rad"
    return {"criterion": criterion, "channel": channel, "t": t_diverged, "limit": limit,
            "last_t": last_t, "last_value": last,
            "text": f"{criterion} = {limit:.4g} {unit} on the {channel} channel ({name} = "
                    f"{last:.4g} {unit} at the last recorded point, t = {last_t:.4g} s)"}


def simulate(scenario: Scenario | Mapping[str, float | str] | None = None, *,
             every: int = 1, law=None) -> Trajectory:
    """Run one scenario (default: the paper's) and return its :class:`Trajectory`.

    ``law``: a control law of :mod:`quadsmc.laws` (a name, ``PATH.py:NAME``,
    ``MODULE:NAME`` or a declared law) instead of ``control.kind``'s; the
    scenario may then set its parameters (``gain.*.<name>``). A scenario
    whose ``control.kind`` names such a law runs it the same way.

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
    from quadsmc.scenario.specs import names_law
    if not isinstance(scenario, Scenario) and names_law((scenario or {}).get("control.kind")):
        from quadsmc.laws.load import one_law
        scenario = dict(scenario or {})     # control.kind naming a law is law=
        law = one_law(law, str(scenario.pop("control.kind")).strip())
    if law is not None:     # a law's parameters may be in the scenario: split them off
        from quadsmc.laws.build import drivers as law_drivers
        from quadsmc.laws.load import resolve
        from quadsmc.laws.values import law_table, split
        lw = resolve(law)
        over = dict(scenario.overrides) if isinstance(scenario, Scenario) else dict(scenario or {})
        if not lw.builtin and "control.kind" in over:
            raise ParameterError("control.kind", f"is set and law {lw.name} runs instead; "
                                                 "give one of them")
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
