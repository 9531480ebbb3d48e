"""``quadsmc.plot``: the robustness figures of a sweep, as Figures, from a
result DataFrame or file (what ``quadsweep plot`` writes; docs/results.md)."""
from __future__ import annotations

from quadsmc.errors import UserError

__all__ = ["plot", "default_metrics", "check_plot_columns"]


def default_metrics(p: str, metric: str | None) -> list[str]:
    """The metric(s) drawn against parameter ``p``: ``metric``, else the late
    RMS error of p's channel (of every channel for a parameter of none)."""
    from quadsmc.core import layout as L
    if metric:
        return [metric]
    ch = next((c for c in L.CHANNELS if f".{c}." in p or p.endswith("." + c)), None)
    return [f"rms_e_late_{ch}"] if ch else [f"rms_e_late_{c}" for c in L.CHANNELS]


def check_plot_columns(df, meta, label, x, metric) -> None:
    """The columns the figures of a result need, all there (before any is drawn)."""
    from quadsmc.results.summary import require_columns, varied_columns
    require_columns(df.columns, label, ["success"], "every figure needs it")
    xs = [x] if x else varied_columns(df, meta)
    if not metric:
        require_columns(df.columns, label, [m for p in xs for m in default_metrics(p, None)],
                        "the metrics drawn against each parameter by default; name one with "
                        "--metric")


def _check_axes(df, varied, x, y, metric, bins):
    from quadsmc.limits import MAX_BINS, whole_number
    from quadsmc.results.summary import is_numeric
    for option, value in (("--x", x), ("--y", y), ("--metric", metric)):
        if value is not None and not value.strip():   # an empty name is not "the default"
            raise UserError(f"{option}: must name a column of this result; got {value!r}")
    if x is not None and x == y:
        raise UserError(f"--y {y}: must differ from --x (the map's two axes); got --x {x} "
                        "twice")
    xs = [x] if x else varied
    if not xs:
        raise UserError("plot: the file names no varied parameter; pass --x PARAM")
    whole_number("--bins", bins, 1, MAX_BINS)
    for option, p in [("--x", q) for q in ([x] if x else [])] + ([("--y", y)] if y else []):
        if p not in df.columns:
            raise UserError(f"{option} {p}: not a column of this result")
        if df[p].nunique(dropna=True) < 2:
            shown = df[p].dropna().iloc[0] if df[p].notna().any() else "nothing"
            raise UserError(f"{option} {p}: this result does not vary it (every sample has "
                            f"{shown}); varied: {', '.join(varied) or 'none'}")
    if y and not x:
        raise UserError("--y: goes with --x (the map's other axis)")
    if metric and metric not in df.columns:
        raise UserError(f"--metric {metric}: not a column of this result")
    if metric and not is_numeric(df[metric]):
        raise UserError(f"--metric {metric}: holds labels, not numbers")
    return xs


def sweep_figures(df, meta, *, x=None, y=None, metric=None, bins: int = 10):
    """The figures of a result frame and its metadata, as
    :class:`~quadsmc.figures.plots.Figures` named as ``quadsweep plot`` names
    its files after the result's stem: ``drivers`` (the ranking),
    ``<metric>-vs-<param>`` for each group of tied varied parameters (or
    ``x``'s group; :func:`~quadsmc.results.ranking.tied_groups`: one figure,
    the group's metrics one panel each, named by
    :func:`~quadsmc.results.ranking.group_name`), the
    success map ``success-<a>-<b>`` over ``x``/``y`` or the two top-ranked
    parameters, and ``histograms``."""
    from quadsmc.core import layout as L
    from quadsmc.figures import plots
    from quadsmc.results.ranking import (
        boundary_pair,
        group_name,
        metrics_name,
        rank_drivers,
        tied_groups,
    )
    from quadsmc.results.summary import varied_columns
    varied = varied_columns(df, meta)
    xs = _check_axes(df, varied, x, y, metric, bins)
    figs = plots.Figures()
    ranking = rank_drivers(df, varied, bins=max(bins, 2)) if varied else None
    if ranking is not None and len(ranking):
        figs["drivers"] = plots.ranking_chart(ranking)
    # one figure per group of tied parameters (one drawn value on every
    # channel, or identical columns): the group's metrics in one panel each
    groups = tied_groups(df, list(dict.fromkeys(xs + varied)), meta)
    for group in groups:
        if not set(group) & set(xs):
            continue
        ms = list(dict.fromkeys(m for p in group for m in default_metrics(p, metric)))
        figs[f"{metrics_name(ms)}-vs-{group_name(group)}"] = plots.metric_figure(
            df, group[0], ms, bins, tied=group[1:], meta=meta)
    pair: tuple[str, str] | None
    if x and y:
        pair, note = (x, y), "chosen by hand (--x/--y)"
    elif not x and ranking is not None:
        pair, note = boundary_pair(ranking), "the two parameters that explain success best"
    else:
        pair = None
    if pair:
        figs[f"success-{pair[0]}-{pair[1]}"] = plots.success_map_figure(df, pair[0], pair[1], bins,
                                                                        note=note, meta=meta)
    hist = [m for k in ("rms_e_late", "max_abs_e", "settle_time", "tv_u")
            for m in (f"{k}_{c}" for c in L.CHANNELS) if m in df.columns]
    hist += [m for m in ("max_thrust_weight",) if m in df.columns]
    figs["histograms"] = plots.histogram_figure(df, hist)
    return figs


def plot(result, *, x: str | None = None, y: str | None = None, metric: str | None = None,
         bins: int = 10, where: list[str] | None = None):
    """The robustness figures of a result DataFrame (:func:`quadsmc.run`,
    :func:`quadsmc.sweep`) or result file, drawn and returned, never written.

    Returns :class:`~quadsmc.figures.plots.Figures` (``{name: Figure}``,
    shown inline in a notebook; ``.save(prefix)`` writes them): the varied
    parameters ranked by how much they explain success (``drivers``), a
    metric against each varied parameter or ``x`` (``<metric>-vs-<param>``),
    the success map over ``x`` and ``y`` or the two top-ranked parameters,
    and the histograms. ``where``: ``NAME=VALUE`` filters. A parameter the
    result does not vary is refused as an axis. Matplotlib's backend and
    settings are left alone.
    """
    from quadsmc.results.analysis import result_of
    from quadsmc.results.summary import where as where_rows
    df, meta, label = result_of(result, "plot")
    check_plot_columns(df, meta, label, x, metric)
    df = where_rows(df, list(where or []))
    return sweep_figures(df, meta, x=x, y=y, metric=metric, bins=bins)
