"""Matplotlib figures: the paper's per-channel trios for one run, and the
robustness figures of a sweep.

Every drawing function returns a :class:`matplotlib.figure.Figure` made
without pyplot, so that matplotlib's backend and rcParams are never touched
(a notebook's inline backend keeps working after a quadsmc figure); the ones
that draw one panel take ``ax=`` to draw into the caller's axes instead.
Writing files is a separate step: :func:`save_figure`, the one saver, with
its overwrite rule. :class:`Figures` is a named set of figures that a
notebook shows inline.

Series take the Okabe–Ito colours and one marker each, maps viridis
(colour-blind safe, readable in grey); every axis
of a sweep figure names its column and the unit stored in the file; every
success rate is drawn with its 95 % Wilson interval; a file in which a
categorical parameter (control.kind, control.switching, ...) varies gets one
line or panel per label, never a pooled one (docs/results.md).
"""
from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np

from quadsmc.core import layout as L

_CH_LABEL = {"roll": ("roll φ", "rad", "U2", "N·m", "rad/s"),
             "pitch": ("pitch θ", "rad", "U3", "N·m", "rad/s"),
             "yaw": ("yaw ψ", "rad", "U4", "N·m", "rad/s"),
             "alt": ("altitude z", "m", "U1", "N", "m/s")}
_STATE_OF = {"roll": "phi", "pitch": "theta", "yaw": "psi", "alt": "z"}
#: paper figure numbers of each channel's trio (output, input, disturbance)
PAPER_FIGURES = {"roll": (4, 5, 6), "pitch": (7, 8, 9), "yaw": (10, 11, 12), "alt": (13, 14, 15)}
#: the colour map of every figure (colour-blind safe)
CMAP = "viridis"
#: windows over which the control-input envelope takes its min and max
ENVELOPE_WINDOWS = 400


_FIGURE_CLASS: list[type] = []


def _figure_class():
    """:class:`matplotlib.figure.Figure` with a ``_repr_png_``, made once (on
    first use, as matplotlib is imported only when something is drawn)."""
    if not _FIGURE_CLASS:
        from matplotlib.figure import Figure

        class QuadsmcFigure(Figure):
            """A matplotlib Figure that a notebook shows inline as a PNG without
            pyplot or a backend being set up for it."""

            def _repr_png_(self):
                import io
                buf = io.BytesIO()
                self.savefig(buf, format="png", dpi=DISPLAY_DPI)
                return buf.getvalue()
        _FIGURE_CLASS.append(QuadsmcFigure)
    return _FIGURE_CLASS[0]


#: resolution of a figure shown inline in a notebook
DISPLAY_DPI = 80


def new_figure(figsize=(6.4, 4.8), layout: str | None = "constrained"):
    """A :class:`matplotlib.figure.Figure` that belongs to no pyplot state and
    needs no backend (it is rendered by Agg, or the SVG writer, when it is
    saved or shown; a notebook shows it inline)."""
    return _figure_class()(figsize=figsize, layout=layout)


def _panel(ax, figsize):
    """(figure, axes) to draw one panel on: the caller's ``ax`` and its root
    figure, or a new figure of ``figsize`` with one axes."""
    if ax is not None:
        return ax.figure.figure, ax       # a SubFigure's .figure is its root Figure
    fig = new_figure(figsize)
    return fig, fig.add_subplot()


def release(fig) -> None:
    """Forget ``fig`` in pyplot if pyplot manages it (a figure the caller made
    with ``plt.figure``); a figure of :func:`new_figure` needs nothing."""
    import sys
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None and getattr(fig, "number", None) in plt.get_fignums():
        plt.close(fig)


class Figures(dict):
    """Named figures, ``{name: matplotlib.figure.Figure}``: shown inline in a
    notebook (each as a PNG under its name), written with :meth:`save`."""

    def __repr__(self) -> str:
        return f"Figures({len(self)}: {', '.join(self)})"

    def _repr_html_(self) -> str:
        import base64
        import html
        import io
        parts = []
        for name, fig in self.items():
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=DISPLAY_DPI)
            data = base64.b64encode(buf.getvalue()).decode()
            parts.append(f"<figure style='margin:0 0 1em 0'><img alt='{html.escape(name)}' "
                         f"src='data:image/png;base64,{data}'><figcaption><code>"
                         f"{html.escape(name)}</code></figcaption></figure>")
        return "<div class='quadsmc-figures'>" + "".join(parts) + "</div>"

    def save(self, prefix, fmt=("png",)) -> list[Path]:
        """Write each figure as ``<prefix><name>.<f>`` through :func:`save_figure`
        (its overwrite rule: only a file quadsmc wrote is replaced); the paths."""
        out: list[Path] = []
        for name, fig in self.items():
            out += _save(fig, Path(f"{prefix}{name}"), fmt)
        return out


#: categorical colours (Okabe & Ito 2008, "Color Universal Design"): told apart
#: with the common colour-vision deficiencies; black last, as a ninth is rare
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442",
             "#000000")
#: one marker per series, so that series stay apart in grey and in print
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def colors(k: int):
    """``k`` categorical colours: the Okabe–Ito palette for up to 8, viridis
    (stopping short of its pale yellow end) beyond."""
    k = max(k, 1)
    if k <= len(OKABE_ITO):
        return list(OKABE_ITO[:k])
    from matplotlib import colormaps
    return [colormaps[CMAP](v) for v in np.linspace(0.0, 0.8, k)]


def markers(k: int) -> list[str]:
    """``k`` markers, one per series (repeating after 8)."""
    return [MARKERS[i % len(MARKERS)] for i in range(max(k, 1))]


def _wrap(text: str, width: int = 50) -> str:
    return "\n".join(textwrap.wrap(text, width, break_long_words=False)) or text


def _output_panel(ax, frame, ch, ref):
    name, unit = _CH_LABEL[ch][:2]
    c = colors(3)
    ax.plot(frame["t"], frame[_STATE_OF[ch]], lw=1.0, color=c[0], label=name)
    ax.axhline(ref, color="k", lw=0.6, ls="--", label="reference")
    ax.set_ylabel(f"{name} [{unit}]")
    ax.legend(loc="best", fontsize=7)


def envelope(t: np.ndarray, u: np.ndarray, windows: int = ENVELOPE_WINDOWS):
    """``(t_mid, u_min, u_max, u_mean)`` of ``u`` over about ``windows``
    consecutive windows of equal length: chattering shows as the band between
    min and max instead of a solid block of lines."""
    w = max(1, len(u) // windows)
    k = len(u) // w
    if k == 0:
        return t, u, u, u
    tt, uu = t[:k * w].reshape(k, w), u[:k * w].reshape(k, w)
    return tt.mean(1), uu.min(1), uu.max(1), uu.mean(1)


def _input_panel(ax, frame, ch, ref, inset: bool = True):
    uname, uunit = _CH_LABEL[ch][2:4]
    t, u = frame["t"].to_numpy(float), frame[uname].to_numpy(float)
    tm, lo, hi, mean = envelope(t, u)
    c = colors(3)
    span = (t[-1] - t[0]) / max(len(tm), 1) if len(t) > 1 else 0.0
    ax.fill_between(tm, lo, hi, color=c[1], alpha=0.45, lw=0,
                    label=f"min–max over {span:.2g} s windows")
    ax.plot(tm, mean, lw=0.8, color=c[0], label="window mean")
    ax.set_ylabel(f"{uname} [{uunit}]")
    ax.legend(loc="upper left", fontsize=7)
    if inset and len(t) > 40:
        # the raw signal over a short stretch in the second half, where it chatters
        i0 = len(t) * 3 // 4
        i1 = min(len(t), i0 + max(20, len(t) // 200))
        ins = ax.inset_axes([0.58, 0.52, 0.4, 0.44])
        ins.plot(t[i0:i1], u[i0:i1], lw=0.7, color=c[0], marker=".", ms=2)
        ins.set_title(f"raw, t = {t[i0]:.3g}–{t[i1 - 1]:.3g} s", fontsize=6)
        ins.tick_params(labelsize=5)
        ax.indicate_inset_zoom(ins, edgecolor="0.4")


def _disturbance_panel(ax, frame, ch, ref):
    c = colors(3)
    ax.plot(frame["t"], frame[f"d_{ch}"], lw=1.4, color="0.6", label="d (true)")
    ax.plot(frame["t"], frame[f"dhat_{ch}"], lw=0.9, ls="--", color=c[0],
            label=r"$\hat d$ (observer)")
    ax.set_ylabel(f"d_{ch} [{_CH_LABEL[ch][4]}]")
    ax.legend(loc="best", fontsize=7)


def _dtilde_panel(ax, frame, ch, ref):
    """|d − d̂| on a log scale (exact zeros are not drawn)."""
    err = np.abs(frame[f"d_{ch}"].to_numpy(float) - frame[f"dhat_{ch}"].to_numpy(float))
    err = np.where(err > 0, err, np.nan)
    ax.semilogy(frame["t"], err, lw=0.8, color=colors(3)[1], label=r"$|d - \hat d|$")
    ax.set_ylabel(rf"$|d - \hat d|$ {ch} [{_CH_LABEL[ch][4]}]")
    ax.legend(loc="best", fontsize=7)


def _sliding_panel(ax, frame, ch, ref):
    from quadsmc.results.columns import unit_of
    ax.plot(frame["t"], frame[f"s_{ch}"], lw=0.7, color=colors(3)[0], label=f"s_{ch}")
    ax.axhline(0.0, color="k", lw=0.5, ls="--")
    ax.set_ylabel(f"s_{ch} [{unit_of(f's_{ch}')}]")
    ax.legend(loc="best", fontsize=7)


def _finish(ax):
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)


def _mark_divergence(axes, t_diverged) -> None:
    """A red vertical line at the time the run diverged, on every axes."""
    if t_diverged is None or not np.isfinite(t_diverged):
        return
    for ax in axes:
        ax.axvline(t_diverged, color="#D55E00", lw=1.0, ls=":", zorder=5)
    first = axes[0]
    first.annotate(f"diverged, t = {t_diverged:.3g} s", xy=(t_diverged, 1.0),
                   xycoords=("data", "axes fraction"), xytext=(-4, -4),
                   textcoords="offset points", ha="right", va="top", fontsize=7,
                   color="#D55E00")


def output_figure(frame, ch: str, ref: float, *, ax=None, t_diverged=None):
    """The paper's output figure of channel ``ch`` (figs. 4, 7, 10, 13): the
    output against its reference. One panel: ``ax=`` draws into it."""
    fig, ax = _panel(ax, (6, 3.2))
    _output_panel(ax, frame, ch, ref)
    _finish(ax)
    _mark_divergence([ax], t_diverged)
    ax.set_title(f"Fig. {PAPER_FIGURES[ch][0]}: {ch} output")
    return fig


def input_figure(frame, ch: str, ref: float = 0.0, *, ax=None, t_diverged=None):
    """The paper's control-input figure of ``ch`` (figs. 5, 8, 11, 14): the
    min–max envelope over short windows, the window mean and an inset of the
    raw signal. One panel: ``ax=`` draws into it."""
    fig, ax = _panel(ax, (6, 3.2))
    _input_panel(ax, frame, ch, ref)
    _finish(ax)
    _mark_divergence([ax], t_diverged)
    ax.set_title(f"Fig. {PAPER_FIGURES[ch][1]}: {ch} control input")
    return fig


def disturbance_figure(frame, ch: str, ref: float = 0.0, *, t_diverged=None):
    """The paper's disturbance figure of ``ch`` (figs. 6, 9, 12, 15): d and d̂
    above, |d − d̂| on a log scale below."""
    fig = new_figure((6, 4.6))
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    _disturbance_panel(ax, frame, ch, ref)
    _dtilde_panel(ax2, frame, ch, ref)
    ax.grid(alpha=0.3)
    _finish(ax2)
    _mark_divergence([ax, ax2], t_diverged)
    ax.set_title(f"Fig. {PAPER_FIGURES[ch][2]}: {ch} disturbance estimate")
    return fig


def sliding_figure(frame, refs=None, *, t_diverged=None):
    """The sliding variable s of each channel, one panel a channel."""
    fig = new_figure((7, 8))
    axes = fig.subplots(4, 1, sharex=True)
    for ax, ch in zip(axes, L.CHANNELS):
        _sliding_panel(ax, frame, ch, 0.0)
        ax.grid(alpha=0.3)
    _finish(axes[-1])
    _mark_divergence(list(axes), t_diverged)
    fig.suptitle("sliding variable s per channel")
    return fig


def overview_figure(frame, refs: dict[str, float], *, t_diverged=None):
    """4 × 4 panels: output, control input (envelope), |d − d̂| and s per channel."""
    panels = (_output_panel, _input_panel, _dtilde_panel, _sliding_panel)
    fig = new_figure((17, 11))
    axes = fig.subplots(4, 4)
    for i, ch in enumerate(L.CHANNELS):
        for ax, panel in zip(axes[i], panels):
            panel(ax, frame, ch, refs[ch])
            _finish(ax)
    _mark_divergence(list(axes.flat), t_diverged)
    fig.suptitle("quadsmc: output, control input (envelope), observer error |d − d̂| "
                 "and sliding variable per channel")
    return fig


def trajectory_figure_set(frame, refs: dict[str, float], *, t_diverged=None) -> Figures:
    """The paper's figures 4–15, ``sliding`` and ``overview`` as :class:`Figures`
    named as their files (``fig04_roll_output``, ...); none is rendered yet.
    ``t_diverged`` (s): marked on every panel when the run diverged."""
    figs = Figures()
    draw: dict[str, Callable[..., object]] = {"output": output_figure, "input": input_figure,
                                              "disturbance": disturbance_figure}
    for ch in L.CHANNELS:
        for fig_no, what in zip(PAPER_FIGURES[ch], ("output", "input", "disturbance")):
            figs[f"fig{fig_no:02d}_{ch}_{what}"] = draw[what](frame, ch, refs[ch],
                                                              t_diverged=t_diverged)
    figs["sliding"] = sliding_figure(frame, t_diverged=t_diverged)
    figs["overview"] = overview_figure(frame, refs, t_diverged=t_diverged)
    return figs


def trajectory_figures(frame, refs: dict[str, float], out_dir: Path, fmt=("png",),
                       t_diverged=None) -> list[Path]:
    """Write :func:`trajectory_figure_set` into ``out_dir`` (one file a figure
    and format)."""
    return trajectory_figure_set(frame, refs, t_diverged=t_diverged).save(f"{Path(out_dir)}/", fmt)


# ---------------------------------------------------------------------------
# sweep figures
# ---------------------------------------------------------------------------
def series(df, split: list[str]):
    """One ``(label, row mask)`` per combination of the labels of ``split``
    present in ``df`` (a single ``("all samples", all rows)`` without split)."""
    from quadsmc.results.summary import grouping
    if not split:
        return [("all samples", np.ones(len(df), bool))]
    flat, combos = grouping(df, split, 1)
    out = []
    for g, combo in enumerate(combos):
        sel = flat == g
        if sel.any():
            out.append((", ".join(f"{k} = {combo[k]}" if len(split) > 1 else str(combo[k])
                                  for k in split), sel))
    return out


def _positions(kind, labels, lo, hi):
    """x positions, cell edges and tick labels (None: a numeric axis) of the
    groups of :func:`quadsmc.results.summary.levels_of`."""
    k = len(labels)
    if kind == "bins":
        edges = np.array(list(lo) + [hi[-1]])
        return 0.5 * (edges[1:] + edges[:-1]), edges, None
    if kind == "log bins":             # centred in log10, drawn on a log axis
        edges = np.array(list(lo) + [hi[-1]])
        return np.sqrt(edges[1:] * edges[:-1]), edges, None
    return np.arange(k, dtype=float), np.arange(k + 1) - 0.5, list(labels)


def _log_axis(ax, which: str, edges) -> None:
    """Axis ``which`` of ``ax`` on a log scale, labelled in plain numbers
    (0.5, 1, 2, 5, ...): 1, 2 and 5 of each decade over up to two decades,
    the powers of ten beyond."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    axis = getattr(ax, f"{which}axis")
    getattr(ax, f"set_{which}scale")("log")
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_formatter(plain)
    if np.log10(edges[-1] / edges[0]) <= 2.0:
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        axis.set_minor_formatter(plain)
    else:
        axis.set_minor_formatter(NullFormatter())


def _ticks(ax, which, centers, labels):
    if labels is None:
        return
    getattr(ax, f"set_{which}ticks")(centers)
    getattr(ax, f"set_{which}ticklabels")(labels, fontsize=7,
                                          rotation=45 if which == "x" and len(labels) > 6 else 0)


def _split_title(split):
    return f"one line per {' × '.join(split)}" if split else ""


def metric_vs_param(df, param: str, metric: str, bins: int, path: Path, fmt=("png",),
                    split: list[str] | None = None, tied: list[str] | None = None,
                    meta: dict | None = None) -> list[Path]:
    """Write :func:`metric_figure` as ``path.<f>`` for each format."""
    return _save(metric_figure(df, param, metric, bins, split=split, tied=tied, meta=meta),
                 path, fmt)


def metric_figure(df, param: str, metric: str | list[str], bins: int = 10,
                  split: list[str] | None = None, tied: list[str] | None = None,
                  meta: dict | None = None):
    """Above: the median and the 5–95 % band of ``metric`` per group of
    ``param`` (label, grid value or equal-width bin), one panel per metric
    when ``metric`` is a list. Below: the success rate per group with its
    95 % Wilson interval. One line per label of every categorical column that
    varies (``split``; default: all of them). ``tied``: the parameters whose
    columns are ``param``'s (:func:`quadsmc.results.ranking.tied_groups`),
    named with it on the axis and in the title. A parameter sampled
    log-uniformly (:func:`quadsmc.results.summary.sampled_log`, from the sweep
    definition in ``meta``, default ``df.attrs["quadsmc"]``) is binned and
    drawn on a log axis."""
    from quadsmc.results.summary import (
        binomial_interval,
        label_of,
        levels_of,
        sampled_log,
        split_columns,
    )
    metrics = [metric] if isinstance(metric, str) else list(metric)
    names = list(dict.fromkeys([param, *(tied or [])]))
    split = split_columns(df, exclude=names) if split is None else split
    codes, kind, labels, lo, hi = levels_of(df, param, bins, option="--x",
                                            log=sampled_log(df, param, meta))
    centers, _, ticklabels = _positions(kind, labels, lo, hi)
    ok = df["success"].to_numpy(bool)
    ser = series(df, split)
    cols = colors(len(ser))
    marks = markers(len(ser))
    fig = new_figure((10.5, 2.6 + 2.2 * len(metrics)))
    axes = fig.subplots(len(metrics) + 1, 1, sharex=True, squeeze=False,
                        height_ratios=[3] * len(metrics) + [2])[:, 0]
    axr = axes[-1]
    width = 0.6 / max(len(ser), 1) if ticklabels is not None else 0.0
    for ax, m in zip(axes, metrics):
        y = df[m].to_numpy(float)
        for j, ((name, sel), c) in enumerate(zip(ser, cols)):
            med, q5, q95 = (np.full(len(centers), np.nan) for _ in range(3))
            for b in range(len(centers)):
                v = y[sel & (codes == b) & np.isfinite(y)]
                if v.size:
                    q5[b], med[b], q95[b] = np.percentile(v, [5, 50, 95])
            xs = centers + (j - (len(ser) - 1) / 2) * width
            tag = "" if not split else f"{name}: "
            if ticklabels is not None:      # categories or grid values: points with bars
                ax.errorbar(xs, med, yerr=[med - q5, q95 - med], fmt=marks[j], ms=4, color=c,
                            capsize=2, label=f"{tag}median, bar 5–95 %")
            else:
                ax.fill_between(xs, q5, q95, color=c, alpha=0.2, lw=0, label=f"{tag}5–95 % band")
                ax.plot(xs, med, marker=marks[j], ms=3, color=c, label=f"{tag}median (50 %)")
        fin = y[np.isfinite(y)]
        if fin.size and fin.min() > 0 and fin.max() / fin.min() > 100:
            ax.set_yscale("log")
        ax.set_ylabel(_wrap(f"{label_of(df, m)}, finite values", 40))
    for j, ((name, sel), c) in enumerate(zip(ser, cols)):
        n = np.array([(sel & (codes == b)).sum() for b in range(len(centers))], float)
        k = np.array([ok[sel & (codes == b)].sum() for b in range(len(centers))], float)
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        clo, chi = binomial_interval(k.astype(int), n.astype(int))
        xs = centers + (j - (len(ser) - 1) / 2) * width
        tag = "" if not split else f"{name}: "
        if ticklabels is not None:
            axr.errorbar(xs, rate, yerr=[rate - clo, chi - rate], fmt=marks[j], ms=4, color=c,
                         capsize=2, label=f"{tag}success rate, 95 % Wilson")
        else:
            axr.fill_between(xs, clo, chi, color=c, alpha=0.2, lw=0,
                             label=f"{tag}95 % Wilson interval")
            axr.plot(xs, rate, marker=marks[j], ms=3, color=c, label=f"{tag}success rate")
    axr.set_ylabel("success rate [-]")
    axr.set_ylim(-0.02, 1.02)
    _ticks(axr, "x", centers, ticklabels)
    if kind == "log bins":
        _log_axis(axr, "x", [lo[0], hi[-1]])   # the axes share x
    axr.set_xlabel(_wrap(label_of(df, param) if len(names) == 1 else
                         " = ".join(names) + f" [{label_of(df, param).rsplit(' [', 1)[1]}", 70))
    for a in axes:
        a.grid(alpha=0.3)
        # beside the axes, never over the data (constrained layout makes room)
        a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    what = metrics[0] if len(metrics) == 1 else ", ".join(metrics)
    against = param if len(names) == 1 else f"{param} (tied: {', '.join(names[1:])})"
    axes[0].set_title(_wrap(f"{what} against {against}" + (f" ({_split_title(split)})" if split
                                                            else ""), 80), fontsize=9)
    return fig


def _rate_grid(codes_x, codes_y, nx, ny, ok):
    tot = np.zeros((nx, ny))
    good = np.zeros_like(tot)
    use = (codes_x >= 0) & (codes_y >= 0)
    np.add.at(tot, (codes_x[use], codes_y[use]), 1.0)
    np.add.at(good, (codes_x[use], codes_y[use]), ok[use])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = good / tot
    return rate, good, tot


def success_map(df, px: str, py: str, bins: int, path: Path, fmt=("png",),
                split: list[str] | None = None, note: str = "",
                meta: dict | None = None) -> list[Path]:
    """Write :func:`success_map_figure` as ``path.<f>`` for each format."""
    return _save(success_map_figure(df, px, py, bins, split=split, note=note, meta=meta),
                 path, fmt)


def success_map_figure(df, px: str, py: str, bins: int = 10, split: list[str] | None = None,
                       note: str = "", meta: dict | None = None):
    """Success rate over two parameters (bins × bins cells, or one cell per
    label or grid value), with the width of each cell's 95 % Wilson interval
    below it; one column of panels per label of every categorical column that
    varies (``split``). An axis sampled log-uniformly
    (:func:`quadsmc.results.summary.sampled_log`: the sweep definition in
    ``meta``, default ``df.attrs["quadsmc"]``, or positive values over more
    than a decade where no definition says) has log-spaced bins on a log axis."""
    from quadsmc.results.summary import (
        binomial_interval,
        label_of,
        levels_of,
        sampled_log,
        split_columns,
    )
    split = split_columns(df, exclude=[px, py]) if split is None else split
    ser = series(df, split)
    bins = map_bins(min(int(sel.sum()) for _, sel in ser), bins)
    cx_, kx, lx, lox, hix = levels_of(df, px, bins, option="--x", log=sampled_log(df, px, meta))
    cy_, ky, ly, loy, hiy = levels_of(df, py, bins, option="--y", log=sampled_log(df, py, meta))
    cx, ex, tx = _positions(kx, lx, lox, hix)
    cy, ey, ty = _positions(ky, ly, loy, hiy)
    ok = df["success"].to_numpy(float)
    fig = new_figure((4.6 * len(ser) + 1.2, 8.2))
    axes = fig.subplots(2, len(ser), squeeze=False)
    for j, (name, sel) in enumerate(ser):
        rate, good, tot = _rate_grid(np.where(sel, cx_, -1), np.where(sel, cy_, -1),
                                     len(cx), len(cy), ok)
        lo, hi = binomial_interval(good.astype(int), tot.astype(int))
        im = axes[0, j].pcolormesh(ex, ey, rate.T, vmin=0, vmax=1, cmap=CMAP, shading="flat")
        if tot.size <= MAX_COUNTED_CELLS:      # the samples behind each cell, written in it
            for (a, b), n_cell in np.ndenumerate(tot):
                axes[0, j].text(cx[a], cy[b], f"{int(n_cell)}", ha="center", va="center",
                                fontsize=6,
                                color="0.4" if n_cell == 0 else ("w" if rate[a, b] < 0.6 else "k"))
        iw = axes[1, j].pcolormesh(ex, ey, (hi - lo).T, vmin=0, vmax=1, cmap="cividis",
                                   shading="flat")
        for a in axes[:, j]:
            _ticks(a, "x", cx, tx)
            _ticks(a, "y", cy, ty)
            if kx == "log bins":
                _log_axis(a, "x", ex)
            if ky == "log bins":
                _log_axis(a, "y", ey)
            a.set_xlabel(_wrap(label_of(df, px), 40))
            a.set_ylabel(_wrap(label_of(df, py), 40))
        axes[0, j].set_title(_wrap(name if split else "success rate", 40), fontsize=9)
        axes[1, j].set_title("width of the 95 % Wilson interval", fontsize=8)
    fig.colorbar(im, ax=axes[0, :].tolist(), label="success rate [-]")
    fig.colorbar(iw, ax=axes[1, :].tolist(), label="interval width [-]")
    width = int(fig.get_figwidth() * 10)       # characters that fit at this font size
    counted = " (the number in a cell: its samples; empty cells white)" \
        if len(cx) * len(cy) <= MAX_COUNTED_CELLS else ""
    fig.suptitle(_wrap(f"success rate over {px} × {py}" + (f"; {note}" if note else "")
                       + f"; up to {bins} bins per axis, about {MIN_PER_CELL}+ samples a cell"
                       + "".join(f", log-spaced over {p} (sampled log-uniformly)"
                                 for p, k in ((px, kx), (py, ky)) if k == "log bins")
                       + counted, width), fontsize=10)
    return fig


#: the fewest samples a success-map cell should hold on average: the bins per
#: axis of a map are cut to √(n / MIN_PER_CELL) (a cell of 2.5 samples says little)
MIN_PER_CELL = 10
#: a map of at most this many cells has each cell's sample count written in it
MAX_COUNTED_CELLS = 144


def map_bins(n: int, bins: int) -> int:
    """Bins per axis of a success map of ``n`` samples: at most ``bins``, and
    few enough that a cell holds about MIN_PER_CELL samples (at least 2)."""
    return max(2, min(bins, int(math.sqrt(max(n, 0) / MIN_PER_CELL))))


def ranking_figure(ranking, path: Path, fmt=("png",)) -> list[Path]:
    """Write :func:`ranking_chart` as ``path.<f>`` for each format."""
    return _save(ranking_chart(ranking), path, fmt)


def ranking_chart(ranking, *, ax=None):
    """The varied parameters ranked by how much they explain success
    (:func:`quadsmc.results.ranking.rank_drivers`): mutual information per bar, the
    spread of the group success rates written beside it."""
    k = len(ranking)
    fig, ax = _panel(ax, (8, 1.2 + 0.45 * k))
    names = [r.parameter + (f" (= {r.same_as})" if r.same_as else "")
             for r in ranking.itertuples()]
    mi = ranking["mutual_information"].to_numpy(float)
    pos = np.arange(k)[::-1]
    ax.barh(pos, mi, color=colors(2)[0], height=0.6)
    for p, r in zip(pos, ranking.itertuples()):
        ax.text(r.mutual_information, p, f"  spread {r.spread:.2f} ({r.kind}, {r.groups})",
                va="center", fontsize=7)
    ax.set_yticks(pos)
    ax.set_yticklabels([_wrap(n, 45) for n in names], fontsize=7)
    ax.set_xlabel("mutual information of the parameter's groups and success [bit] "
                  "(bias-corrected)")
    ax.set_xlim(0, max(mi.max() if k else 0.0, 1e-3) * 1.6)
    ax.set_title("what explains success: varied parameters ranked", fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    return fig


def histograms(df, metrics: list[str], path: Path, fmt=("png",),
               split: list[str] | None = None) -> list[Path]:
    """Write :func:`histogram_figure` as ``path.<f>`` for each format."""
    return _save(histogram_figure(df, metrics, split=split), path, fmt)


def histogram_figure(df, metrics: list[str], split: list[str] | None = None):
    """One histogram per metric (finite values; log10 where they span decades),
    successful samples solid, failed ones dashed, one colour per label of
    every categorical column that varies (``split``)."""
    from quadsmc.results.summary import label_of, split_columns
    split = split_columns(df) if split is None else split
    ser = series(df, split)
    cols = colors(len(ser))
    ok = df["success"].to_numpy(bool)
    k = len(metrics)
    ncol = min(4, k)
    rows = (k + ncol - 1) // ncol
    fig = new_figure((3.6 * ncol + 2.2, 2.9 * rows))
    axes = fig.subplots(rows, ncol, squeeze=False)
    handles = {}
    for ax, m in zip(axes.flat, metrics):
        v = df[m].to_numpy(float)
        fin = np.isfinite(v)
        logx = fin.any() and v[fin].min() > 0 and v[fin].max() / v[fin].min() > 100
        w = np.log10(np.where(fin & (v > 0), v, np.nan)) if logx else np.where(fin, v, np.nan)
        good = w[np.isfinite(w)]
        if good.size:
            lo_, hi_ = good.min(), good.max()
            edges = np.linspace(lo_, hi_ if hi_ > lo_ else lo_ + 1.0, 31)
            for (name, sel), c in zip(ser, cols):
                for flag, ls, what in ((True, "-", "successful"), (False, "--", "failed")):
                    if not split:      # one series: the two outcomes in two colours as well
                        c = colors(2)[0 if flag else 1]
                    x = w[sel & (ok == flag) & np.isfinite(w)]
                    if x.size:
                        h = ax.hist(x, bins=edges, histtype="step", lw=1.2, ls=ls, color=c)[2][0]
                        handles[f"{name}: {what}" if split else what] = h
        ax.set_xlabel(_wrap(("log10 " if logx else "") + label_of(df, m), 36), fontsize=8)
        ax.set_ylabel("samples")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[k:]:
        ax.set_visible(False)
    if handles:
        fig.legend(list(handles.values()), list(handles.keys()), loc="outside right upper",
                   fontsize=7)
    fig.suptitle("metric distributions, successful (solid) and failed (dashed) samples"
                 + (f"; {_split_title(split)}" if split else ""), fontsize=9)
    return fig


#: written into every figure (PNG text chunk, SVG metadata) so that quadsmc
#: recognises its own figures before replacing one (docs/data-safety.md)
FIGURE_MARK = "quadsmc figure"
#: the formats a figure may be saved in, and the metadata key that carries its
#: mark and write token (quadsmc.files.owned) in each
_TOKEN_FIELD = {"png": "quadsmc", "svg": "Identifier"}


def figure_is_ours(p: Path) -> bool:
    """A figure quadsmc wrote and nobody changed since (its write token)."""
    from quadsmc.files.owned import file_problem
    return file_problem(p) is None


def check_figure_target(p: Path) -> None:
    """Refuse to replace a file that quadsmc cannot prove it wrote."""
    from quadsmc.errors import UserError
    from quadsmc.files.owned import file_problem
    if os.path.lexists(p):
        why = file_problem(p)
        if why:
            raise UserError(f"{p}: exists and {why}; quadsmc replaces only what it can prove "
                            "it wrote (move it away)")


#: the resolution of every PNG quadsmc writes [dots per inch], stored in the
#: file (pHYs). Journals ask for about 300 dpi at the printed size; quadsmc's
#: figures are 6 to 17 in wide and are printed smaller, so at 200 dpi a 6 in
#: figure scaled to a 3.5 in column, or a 10.5 in one to a 7 in page, has
#: 300 dpi or more. For any size: the vector output (``svg``).
PRINT_DPI = 200


def save_figure(fig, path: Path, fmt=("png",), register=None) -> list[Path]:
    """The one figure saver: ``fig`` as ``<path>.<f>`` for each format ``f``
    (``png`` at :data:`PRINT_DPI`, ``svg``), each written atomically with
    quadsmc's mark and write token in its metadata; an existing file there is
    replaced only if quadsmc wrote it. A figure pyplot manages is closed
    afterwards."""
    from quadsmc.files.owned import OwnedWrite
    out = []
    try:
        for f in fmt:
            p = Path(f"{path}.{f}")
            check_figure_target(p)
            with OwnedWrite(p, register) as w:
                md = ({"Software": FIGURE_MARK, _TOKEN_FIELD[f]: w.token} if f == "png" else
                      {"Creator": FIGURE_MARK, _TOKEN_FIELD[f]: w.token})
                fig.savefig(w.fh, format=f, dpi=PRINT_DPI, metadata=md)
            out.append(p)
    finally:
        release(fig)
    return out


_save = save_figure


def compare_figures(df, amp_col: str, base: Path, bins: int = 12, fmt=("png",)) -> list[Path]:
    """Write :func:`compare_figure_set` as ``<base>-<name>.<f>``."""
    return compare_figure_set(df, amp_col, bins).save(f"{base}-", fmt)


def compare_figure_set(df, amp_col: str, bins: int = 12) -> Figures:
    """``success-by-controller`` (:func:`compare_success_figure`) and
    ``errors-by-controller`` (:func:`compare_errors_figure`)."""
    return Figures({"success-by-controller": compare_success_figure(df, amp_col, bins),
                    "errors-by-controller": compare_errors_figure(df)})


def _controllers(d):
    from quadsmc.results.summary import category_labels
    cat = category_labels(d, "controller")
    labels = np.asarray(cat.astype(object))
    return labels, [c for c in cat.categories if (labels == c).any()]   # built-in, then users'


def compare_success_figure(df, amp_col: str, bins: int = 12, *, ax=None):
    """Success rate (with its 95 % Wilson band) against the disturbance
    amplitude per controller. One panel: ``ax=`` draws into it."""
    from quadsmc.results.compare import comparison_columns
    from quadsmc.results.summary import binomial_interval, label_of
    d = comparison_columns(df)
    labels, names = _controllers(d)
    cols = colors(len(names))
    x = d[amp_col].to_numpy(float)
    edges = np.linspace(np.nanmin(x), np.nanmax(x), bins + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    fig, ax = _panel(ax, (10, 4.2))
    for name, c, mk in zip(names, cols, markers(len(names))):
        sel = labels == name
        idx = np.clip(np.searchsorted(edges, x[sel], side="right") - 1, 0, bins - 1)
        ok = d["success"].to_numpy(bool)[sel]
        n = np.bincount(idx, minlength=bins)
        k = np.bincount(idx, weights=ok, minlength=bins).astype(int)
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        lo, hi = binomial_interval(k, n)
        ax.fill_between(centers, lo, hi, color=c, alpha=0.2, lw=0)
        ax.plot(centers, rate, marker=mk, ms=4, color=c,
                label=f"{name} (band: 95 % Wilson, ~{int(np.median(n))} per bin)")
    ax.set_xlabel(_wrap(label_of(df, amp_col), 70))
    ax.set_ylabel("success rate [-]")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_title(_wrap("success rate against disturbance amplitude, same samples per "
                       "controller", 80), fontsize=9)
    return fig


def compare_errors_figure(df):
    """The distributions of the late RMS errors (angles, altitude) per controller."""
    from quadsmc.results.compare import comparison_columns
    d = comparison_columns(df)
    labels, names = _controllers(d)
    cols = colors(len(names))
    fig = new_figure((11, 4.2))
    axes = fig.subplots(1, 2)
    for ax, col, label in ((axes[0], "rms_e_angles", "worst late RMS angle error [rad]"),
                           (axes[1], "rms_e_late_alt", "late RMS altitude error [m]")):
        allv = d[col].to_numpy(float)
        allv = allv[np.isfinite(allv) & (allv > 0)]
        if not allv.size:
            continue
        hb = np.linspace(np.log10(allv.min()), np.log10(allv.max()), 40)
        for name, c in zip(names, cols):
            v = d.loc[labels == name, col].to_numpy(float)
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                ax.hist(np.log10(v), bins=hb, histtype="step", lw=1.3, color=c,
                        label=f"{name} ({v.size})")
        ax.set_xlabel(f"log10 {label}")
        ax.set_ylabel("samples (not diverged)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return fig
