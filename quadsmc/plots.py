"""Matplotlib figures: the paper's per-channel trios for one run, and the
robustness figures of a sweep. Uses the non-interactive Agg backend."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .core import layout as L

_CH_LABEL = {"roll": ("roll φ", "rad", "U2", "N·m", "rad/s"),
             "pitch": ("pitch θ", "rad", "U3", "N·m", "rad/s"),
             "yaw": ("yaw ψ", "rad", "U4", "N·m", "rad/s"),
             "alt": ("altitude z", "m", "U1", "N", "m/s")}
_STATE_OF = {"roll": "phi", "pitch": "theta", "yaw": "psi", "alt": "z"}
#: paper figure numbers of each channel's trio (output, input, disturbance)
PAPER_FIGURES = {"roll": (4, 5, 6), "pitch": (7, 8, 9), "yaw": (10, 11, 12), "alt": (13, 14, 15)}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _output_panel(ax, frame, ch, ref):
    name, unit = _CH_LABEL[ch][:2]
    ax.plot(frame["t"], frame[_STATE_OF[ch]], lw=1.0, label=name)
    ax.axhline(ref, color="k", lw=0.6, ls="--", label="reference")
    ax.set_ylabel(f"{name} [{unit}]")
    ax.legend(loc="best", fontsize=7)


def _input_panel(ax, frame, ch, ref):
    uname, uunit = _CH_LABEL[ch][2:4]
    ax.plot(frame["t"], frame[uname], lw=0.6, color="tab:orange")
    ax.set_ylabel(f"{uname} [{uunit}]")


def _disturbance_panel(ax, frame, ch, ref):
    ax.plot(frame["t"], frame[f"d_{ch}"], lw=1.4, color="0.6", label="d (true)")
    ax.plot(frame["t"], frame[f"dhat_{ch}"], lw=0.9, ls="--", color="tab:red",
            label=r"$\hat d$ (observer)")
    ax.set_ylabel(f"d_{ch} [{_CH_LABEL[ch][4]}]")
    ax.legend(loc="best", fontsize=7)


_PANELS = (("output", "output", _output_panel), ("input", "control input", _input_panel),
           ("disturbance", "disturbance estimate", _disturbance_panel))


def _finish(ax):
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)


def trajectory_figures(frame, refs: dict[str, float], out_dir: Path) -> list[Path]:
    """The paper's figures 4–15 (one PNG each) and ``overview.png`` (4 × 3)."""
    plt = _plt()
    out_dir = Path(out_dir)
    written = []
    for ch in L.CHANNELS:
        for fig_no, (what, title, panel) in zip(PAPER_FIGURES[ch], _PANELS):
            fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
            panel(ax, frame, ch, refs[ch])
            _finish(ax)
            ax.set_title(f"Fig. {fig_no}: {ch} {title}")
            path = out_dir / f"fig{fig_no:02d}_{ch}_{what}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    fig, axes = plt.subplots(4, 3, figsize=(13, 11), constrained_layout=True)
    for i, ch in enumerate(L.CHANNELS):
        for ax, (_, _, panel) in zip(axes[i], _PANELS):
            panel(ax, frame, ch, refs[ch])
            _finish(ax)
    fig.suptitle("quadsmc: DO-based NTSMC — output, control input and disturbance estimate per channel")
    path = out_dir / "overview.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    written.append(path)
    return written


# ---------------------------------------------------------------------------
# sweep figures
# ---------------------------------------------------------------------------
def _column(df, name: str):
    """``(values as floats, labels or None)``: a label column such as
    ``controller`` by the position of each label (NaN where missing)."""
    from .results import is_numeric
    col = df[name]
    if is_numeric(col):
        return col.to_numpy(float), None
    text = col.astype(object).where(col.notna(), None)
    labels = ([str(c) for c in col.cat.categories] if hasattr(col, "cat")
              else sorted({str(v) for v in text if v is not None}))
    labels = [lab for lab in labels if (text.astype(str) == lab).any()]
    pos = {lab: float(k) for k, lab in enumerate(labels)}
    return np.array([pos.get(str(v), np.nan) if v is not None else np.nan for v in text]), labels


def _axis(x: np.ndarray, bins: int, labels=None):
    """How a parameter is binned on an axis: ``(index per sample, edges,
    centers, tick labels or None)``; index -1 for NaN.

    A parameter with at most ``bins`` distinct values, or one holding ±inf (a
    grid over ``rotor.omega_max`` includes inf = no limit), is put on an axis
    of its levels, one cell each, labelled with the values; otherwise
    ``bins`` equal-width bins span its finite values. ``labels`` (a label
    column's, see :func:`_column`) give one cell per label."""
    if labels is not None:
        idx = np.where(np.isnan(x), -1, x).astype(int)
        k = len(labels)
        return idx, np.arange(k + 1) - 0.5, np.arange(k, dtype=float), list(labels)
    values = np.unique(x[~np.isnan(x)])
    finite = values[np.isfinite(values)]
    if values.size and (values.size <= bins or (finite.size < values.size and values.size <= 100)):
        idx = np.where(np.isnan(x), -1, np.searchsorted(values, x))
        k = values.size
        labels = [f"{v:.4g}" for v in values]
        return idx, np.arange(k + 1) - 0.5, np.arange(k, dtype=float), labels
    lo, hi = (finite[0], finite[-1]) if finite.size else (0.0, 1.0)
    if lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, bins + 1)
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    idx = np.where(np.isfinite(x), idx, -1)      # ±inf among many values: not drawn
    return idx, edges, 0.5 * (edges[1:] + edges[:-1]), None


def _ticks(set_ticks, set_labels, centers, labels):
    if labels is not None:
        set_ticks(centers)
        set_labels(labels, fontsize=7, rotation=45 if len(labels) > 8 else 0)


def metric_vs_param(df, param: str, metric: str, bins: int, path: Path, fmt=("png",)):
    """Binned median and 5–95 % band of ``metric`` against ``param``; failed
    samples marked along the bottom."""
    plt = _plt()
    x, names = _column(df, param)
    y = df[metric].to_numpy(float)
    ok = df["success"].to_numpy(bool)
    idx, edges, centers, labels = _axis(x, bins, names)
    xpos = centers[np.maximum(idx, 0)] if labels is not None else x
    med, lo, hi = (np.full(len(centers), np.nan) for _ in range(3))
    for b in range(len(centers)):
        v = y[(idx == b) & np.isfinite(y)]
        if v.size:
            lo[b], med[b], hi[b] = np.percentile(v, [5, 50, 95])
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.fill_between(centers, lo, hi, alpha=0.25, label="5–95 %")
    ax.plot(centers, med, marker="o", ms=3, label="median")
    fin = y[np.isfinite(y)]
    if fin.size and np.nanmin(fin) > 0 and np.nanmax(fin) / np.nanmin(fin) > 100:
        ax.set_yscale("log")
    bad = ~ok & (idx >= 0)
    if bad.any():
        ymin = np.nanmin(lo) if np.isfinite(lo).any() else 0.0
        ax.plot(xpos[bad], np.full(bad.sum(), ymin), "x", color="tab:red", ms=4,
                alpha=0.5, label=f"failed ({bad.sum()})")
    rate = np.array([ok[idx == b].mean() if (idx == b).any() else np.nan
                     for b in range(len(centers))])
    ax2 = ax.twinx()
    ax2.plot(centers, rate, color="tab:green", lw=1.2, ls="-.", label="success rate")
    ax2.set_ylim(-0.02, 1.02)
    ax2.set_ylabel("success rate", color="tab:green")
    _ticks(ax.set_xticks, ax.set_xticklabels, centers, labels)
    ax.set_xlabel(param)
    ax.set_ylabel(f"{metric} (successful and failed, finite values)")
    ax.grid(alpha=0.3)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    return _save(fig, path, fmt)


def success_map(df, px: str, py: str, bins: int, path: Path, fmt=("png",)):
    """Success rate over two parameters (bins × bins cells, or one cell per
    level of a parameter with few values)."""
    plt = _plt()
    ix, ex, cx, lx = _axis(*_column(df, px)[:1], bins, _column(df, px)[1])
    iy, ey, cy, ly = _axis(*_column(df, py)[:1], bins, _column(df, py)[1])
    ok = df["success"].to_numpy(float)
    use = (ix >= 0) & (iy >= 0)
    tot = np.zeros((len(cx), len(cy)))
    good = np.zeros_like(tot)
    np.add.at(tot, (ix[use], iy[use]), 1.0)
    np.add.at(good, (ix[use], iy[use]), ok[use])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = good / tot
    fig, ax = plt.subplots(figsize=(6, 5), constrained_layout=True)
    im = ax.pcolormesh(ex, ey, rate.T, vmin=0, vmax=1, cmap="RdYlGn", shading="flat")
    fig.colorbar(im, ax=ax, label="success rate")
    _ticks(ax.set_xticks, ax.set_xticklabels, cx, lx)
    _ticks(ax.set_yticks, ax.set_yticklabels, cy, ly)
    ax.set_xlabel(px)
    ax.set_ylabel(py)
    ax.set_title("success rate")
    return _save(fig, path, fmt)


def histograms(df, metrics: list[str], path: Path, fmt=("png",)):
    """One histogram per metric (finite values; log-x where they span decades)."""
    plt = _plt()
    k = len(metrics)
    cols = min(4, k)
    rows = (k + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.6 * rows),
                             constrained_layout=True, squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        v = df[m].to_numpy(float)
        v = v[np.isfinite(v)]
        if v.size and v.min() > 0 and v.max() / v.min() > 100:
            ax.hist(np.log10(v), bins=40)
            ax.set_xlabel(f"log10 {m}")
        elif v.size:
            ax.hist(v, bins=40)
            ax.set_xlabel(m)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[k:]:
        ax.set_visible(False)
    return _save(fig, path, fmt)


#: written into every figure (PNG text chunk, SVG metadata) so that quadsmc
#: recognises its own figures before replacing one (docs/data-safety.md)
FIGURE_MARK = "quadsmc figure"


def figure_is_ours(p: Path) -> bool:
    """A PNG or SVG quadsmc wrote (its mark within the first 64 kB)."""
    try:
        with open(p, "rb") as fh:
            return os.path.isfile(p) and not os.path.islink(p) and \
                FIGURE_MARK.encode() in fh.read(65536)
    except OSError:
        return False


def check_figure_target(p: Path) -> None:
    """Refuse to replace a file beside a result that quadsmc did not write."""
    from .errors import UserError
    if os.path.lexists(p) and not figure_is_ours(p):
        raise UserError(f"{p}: exists and was not written by quadsmc; refusing to replace it "
                        "(move it away)")


def _save(fig, path: Path, fmt) -> list[Path]:
    plt = _plt()
    out = []
    try:
        for f in fmt:
            p = Path(f"{path}.{f}")
            check_figure_target(p)
            key = "Software" if f == "png" else "Creator"
            fig.savefig(p, dpi=110, metadata={key: FIGURE_MARK} if f in ("png", "svg") else None)
            out.append(p)
    finally:
        plt.close(fig)
    return out


def compare_figures(df, amp_col: str, base: Path, bins: int = 12, fmt=("png",)) -> list[Path]:
    """Success rate against the disturbance amplitude per controller, and the
    distributions of the late RMS errors per controller."""
    from .results import comparison_columns
    plt = _plt()
    d = comparison_columns(df)
    names = [c for c in L.CONTROLLERS if (d["controller"] == c).any()]
    x = d[amp_col].to_numpy(float)
    edges = np.linspace(np.nanmin(x), np.nanmax(x), bins + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    written = []
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for name in names:
        g = d[d["controller"] == name]
        idx = np.clip(np.searchsorted(edges, g[amp_col].to_numpy(float), side="right") - 1, 0, bins - 1)
        ok = g["success"].to_numpy(float)
        rate = [ok[idx == b].mean() if (idx == b).any() else np.nan for b in range(bins)]
        ax.plot(centers, rate, marker="o", ms=3, label=name)
    ax.set_xlabel(amp_col)
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("success rate against disturbance amplitude, same samples per controller")
    written += _save(fig, Path(f"{base}-success-by-controller"), fmt)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, col, label in ((axes[0], "rms_e_angles", "worst late RMS angle error [rad]"),
                           (axes[1], "rms_e_late_alt", "late RMS altitude error [m]")):
        allv = d[col].to_numpy(float)
        allv = allv[np.isfinite(allv) & (allv > 0)]
        if not allv.size:
            continue
        hb = np.linspace(np.log10(allv.min()), np.log10(allv.max()), 40)
        for name in names:
            v = d.loc[d["controller"] == name, col].to_numpy(float)
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                ax.hist(np.log10(v), bins=hb, histtype="step", lw=1.3, label=f"{name} ({v.size})")
        ax.set_xlabel(f"log10 {label}")
        ax.set_ylabel("samples (not diverged)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    written += _save(fig, Path(f"{base}-errors-by-controller"), fmt)
    return written
