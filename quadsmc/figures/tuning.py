"""A tuning's figures: the objective history over the trials and the Pareto
front, each with the defaults marked."""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.goals import _BOOLEAN, PENALTY

# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
#: a positive axis whose values span more than this ratio is drawn on a log scale
LOG_SPAN = 20.0


def _unit(o) -> str:
    """The unit of an objective's values: its metric's (one per channel when
    the channels differ), ``-`` for a rate of success or divergence."""
    from quadsmc.results.columns import unit_of
    if o.metric[0] in _BOOLEAN:
        return "-"
    units = list(dict.fromkeys(unit_of(m) for m in o.metric))
    return units[0] if len(units) == 1 else " | ".join(units)


def _spans_decades(v) -> bool:
    return bool(v.size and np.nanmin(v) > 0 and np.nanmax(v) / np.nanmin(v) > LOG_SPAN)


def history_figure(tdef: TuneDef, df, defaults: Mapping[str, float], path_stem: Path,
                   fmt=("png",)) -> list[Path]:
    from quadsmc.figures.plots import new_figure
    k = len(tdef.objectives)
    fig = new_figure((7, 2.8 * k), layout="tight")
    axes = fig.subplots(k, 1, squeeze=False, sharex=True)
    done = df[df["state"] == "COMPLETE"]
    for ax, o in zip(axes[:, 0], tdef.objectives):
        col = f"value:{o.label}"
        v = done[col].to_numpy(float)
        ok = np.abs(v) < PENALTY
        feas = done["feasible"].to_numpy(bool)
        num = done["number"].to_numpy()
        ax.scatter(num[ok & feas], v[ok & feas], s=12, label="trial")
        if (ok & ~feas).any():
            ax.scatter(num[ok & ~feas], v[ok & ~feas], s=12, facecolors="none",
                       edgecolors="tab:gray", label="infeasible")
        if (~ok).any():
            top = np.nanmax(v[ok]) if ok.any() else 0.0
            if o.direction == "maximize":
                top = np.nanmin(v[ok]) if ok.any() else 0.0
            ax.scatter(num[~ok], np.full((~ok).sum(), top), marker="x", color="tab:red",
                       s=14, label="not finite (penalty)")
        if len(tdef.objectives) == 1 and (ok & feas).any():
            s = 1 if o.direction == "minimize" else -1
            vv = np.where(ok & feas, s * v, np.inf)
            ax.step(num, s * np.minimum.accumulate(vv), where="post", color="tab:orange",
                    label="best so far")
        if o.label in defaults and math.isfinite(defaults[o.label]):
            ax.axhline(defaults[o.label], color="k", ls="--", lw=0.8, label="default gains")
        ax.set_ylabel(f"{o.label} [{_unit(o)}]\n({o.direction})", fontsize=8)
        if o.metric[0] not in _BOOLEAN and ok.any() and _spans_decades(v[ok]):
            ax.set_yscale("log")
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("trial")
    fig.suptitle(f"tuning '{tdef.name}': optimisation history", fontsize=10)
    from quadsmc.figures.plots import save_figure
    return save_figure(fig, path_stem, fmt)


def pareto_figure(tdef: TuneDef, df, front: list[int], defaults: Mapping[str, float],
                  path_stem: Path, fmt=("png",)) -> list[Path]:
    from quadsmc.figures.plots import new_figure
    objs = tdef.objectives
    pairs = [(i, j) for i in range(len(objs)) for j in range(i + 1, len(objs))]
    fig = new_figure((5.5 * len(pairs), 4.3), layout="tight")
    axes = fig.subplots(1, len(pairs), squeeze=False)
    done = df[df["state"] == "COMPLETE"]
    for ax, (i, j) in zip(axes[0], pairs):
        x = done[f"value:{objs[i].label}"].to_numpy(float)
        y = done[f"value:{objs[j].label}"].to_numpy(float)
        ok = (np.abs(x) < PENALTY) & (np.abs(y) < PENALTY)
        feas = done["feasible"].to_numpy(bool)
        ax.scatter(x[ok & feas], y[ok & feas], s=12, color="tab:blue", alpha=0.6, label="trial")
        if (ok & ~feas).any():
            ax.scatter(x[ok & ~feas], y[ok & ~feas], s=12, facecolors="none",
                       edgecolors="tab:gray", label="infeasible")
        on = done["number"].isin(front).to_numpy() & ok
        order = np.argsort(x[on])
        ax.plot(x[on][order], y[on][order], "o-", color="tab:orange", ms=5, lw=1,
                label="Pareto-optimal")
        dx, dy = defaults.get(objs[i].label, math.nan), defaults.get(objs[j].label, math.nan)
        if math.isfinite(dx) and math.isfinite(dy):
            ax.scatter([dx], [dy], marker="*", s=180, color="k", zorder=5, label="default gains")
        ax.set_xlabel(f"{objs[i].label} [{_unit(objs[i])}] ({objs[i].direction})")
        ax.set_ylabel(f"{objs[j].label} [{_unit(objs[j])}] ({objs[j].direction})")
        for axis, lab, vals in (("x", objs[i], x), ("y", objs[j], y)):
            if lab.metric[0] not in _BOOLEAN and _spans_decades(vals[ok]):
                (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"tuning '{tdef.name}': Pareto front on the tuning scenarios", fontsize=10)
    from quadsmc.figures.plots import save_figure
    return save_figure(fig, path_stem, fmt)
