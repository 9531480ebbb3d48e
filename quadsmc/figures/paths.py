"""Figures of one run's tracking (SPEC §11–12): the 3-D path flown against
its reference, and each channel's tracking error with the 3-D position error.
Written by ``quadsweep simulate`` beside the paper's figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from quadsmc.core import layout as L

#: trajectory column of each channel's output
_OUTPUT = {"roll": "phi", "pitch": "theta", "yaw": "psi", "alt": "z"}


def tracking_errors(frame) -> dict[str, np.ndarray]:
    """e = x − r per channel (columns of ``layout.CHANNELS``) and ``pos``, the
    3-D position error |p − p_r|, from a trajectory frame."""
    err = {ch: frame[_OUTPUT[ch]].to_numpy() - frame[f"r_{ch}"].to_numpy() for ch in L.CHANNELS}
    ex = frame["x"].to_numpy() - frame["r_x"].to_numpy()
    ey = frame["y"].to_numpy() - frame["r_y"].to_numpy()
    err["pos"] = np.sqrt(ex * ex + ey * ey + err["alt"] * err["alt"])
    return err


def tracking_figures(frame, out_dir: Path, fmt=("png",), t_diverged=None) -> list[Path]:
    """Write :func:`tracking_figure_set` into ``out_dir``."""
    return tracking_figure_set(frame, t_diverged=t_diverged).save(f"{Path(out_dir)}/", fmt)


def tracking_figure_set(frame, *, t_diverged=None):
    """``path3d`` (:func:`path3d_figure`) and ``tracking_error``
    (:func:`tracking_error_figure`) as :class:`~quadsmc.figures.plots.Figures`."""
    from quadsmc.figures.plots import Figures
    return Figures(path3d=path3d_figure(frame),
                   tracking_error=tracking_error_figure(frame, t_diverged=t_diverged))


def path3d_figure(frame, *, ax=None):
    """The path flown against its reference, x–y–z. One panel: ``ax=`` (a 3-D
    axes, ``projection="3d"``) draws into it."""
    from quadsmc.figures.plots import new_figure
    if ax is None:
        fig = new_figure((6.5, 5.5))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure.figure
    ax.plot(frame["r_x"], frame["r_y"], frame["r_alt"], color="0.4", ls="--", lw=1.2,
            label="reference")
    ax.plot(frame["x"], frame["y"], frame["z"], color="#0072B2", lw=1.2, label="flown")
    ax.scatter([frame["x"].iloc[0]], [frame["y"].iloc[0]], [frame["z"].iloc[0]], color="k", s=12,
               label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    ax.set_title("path: flown against reference")
    return fig


def tracking_error_figure(frame, *, t_diverged=None):
    """e = x − r per channel, and |p − p_r| on a log scale."""
    from quadsmc.figures.plots import _mark_divergence, new_figure
    from quadsmc.results.columns import unit_of
    err = tracking_errors(frame)
    t = frame["t"].to_numpy()
    fig = new_figure((7, 10))
    axes = fig.subplots(5, 1, sharex=True)
    for ax, ch in zip(axes, L.CHANNELS):
        ax.plot(t, err[ch], lw=0.9)
        ax.set_ylabel(f"e {ch} [{unit_of('r_' + ch)}]")
        ax.grid(alpha=0.3)
    pos = np.where(err["pos"] > 0, err["pos"], np.nan)
    axes[-1].semilogy(t, pos, lw=0.9, color="k")
    axes[-1].set_ylabel("|p − p_r| [m]")
    axes[-1].set_xlabel("t [s]")
    axes[-1].grid(alpha=0.3, which="both")
    axes[0].set_title("tracking error e = x − r per channel, and the 3-D position error")
    _mark_divergence(list(axes), t_diverged)
    return fig
