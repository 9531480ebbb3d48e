"""Trajectory as a notebook user meets it: a short repr, units in
frame.attrs, .plot() for the standard figures, .to_xarray() (xarray is in the
test extra, so this runs) and a clear ImportError without xarray."""
import sys
from pathlib import Path

import numpy as np
import pytest

from quadsmc import UserError, simulate
from quadsmc.core import layout as L
from quadsmc.scenario.specs import STATE_UNIT


@pytest.fixture(scope="module")
def traj():
    return simulate({"sim.horizon": 2.0, "dist.roll.amplitude": 1.0}, every=50)


def test_repr_is_short_and_says_what_ran(traj):
    text = repr(traj)
    assert len(text) < 200 and "\n" not in text
    assert f"{len(traj.frame)} points" in text and "dist.roll.amplitude=1" in text
    assert len(traj.frame) == 2000 // 50 + 1


def test_units_in_frame_attrs(traj):
    units = traj.frame.attrs["units"]
    assert set(units) == set(L.TRACE_NAMES)
    for s, u in STATE_UNIT.items():
        assert units[s] == u
    assert units["t"] == "s" and units["U1"] == "N" and units["U2"] == "N·m"
    assert units["d_roll"] == "rad/s" and units["d_alt"] == "m/s"


def test_plot_never_replaces_figures_unless_told(traj, tmp_path, monkeypatch):
    """The fast tier's form of the next test: Trajectory.plot's own rules
    (write into a new directory, refuse to replace a figure there, replace
    with overwrite=True) with the figure functions stood in for by ones that
    write a small PNG per name. Drawing the real 16 figures is checked by the
    next test (slow tier) and by test_cli's ``simulate --plot`` (fast tier),
    which goes through this method."""
    from quadsmc.figures import paths as path_plots
    from quadsmc.figures import plots
    from quadsmc.files import owned
    png = b"\x89PNG" + bytes(2000)

    def stand_in(*names):
        def draw(frame, *a, **k):
            where = next(x for x in a if isinstance(x, Path))     # the directory drawn into
            out = []
            for n in names:      # as save_figure writes: atomically, with a write token
                with owned.OwnedWrite(where / n) as w:
                    w.fh.write(png + w.token.encode())
                out.append(where / n)
            return out
        return draw
    monkeypatch.setattr(plots, "trajectory_figures", stand_in("fig04_roll_output.png",
                                                              "overview.png", "sliding.png"))
    monkeypatch.setattr(path_plots, "tracking_figures", stand_in("path3d.png",
                                                                 "tracking_error.png"))
    out = tmp_path / "figs"
    written = traj.save_figures(out)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(p.name for p in written) and len(names) == 5
    before = {p: p.stat().st_mtime_ns for p in written}
    with pytest.raises(UserError, match="exists; pass overwrite=True"):
        traj.save_figures(out)
    assert {p: p.stat().st_mtime_ns for p in written} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]     # no temporary left
    assert len(traj.save_figures(out, overwrite=True)) == len(written)       # its own: replaced
    (out / "overview.png").write_bytes(b"old")     # now the user's: never replaced
    with pytest.raises(UserError, match="overview.png: exists and carries no quadsmc write record"):
        traj.save_figures(out, overwrite=True)
    assert (out / "overview.png").read_bytes() == b"old"


@pytest.mark.slow
def test_plot_writes_the_standard_figures_and_never_replaces_them(traj, tmp_path):
    out = tmp_path / "figs"
    written = traj.save_figures(out)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(p.name for p in written)
    # figures 4-15, the overview, the sliding variables, the path and the tracking errors
    assert len(written) == 4 * 3 + 4 and {"overview.png", "sliding.png", "path3d.png",
                                          "tracking_error.png"} <= set(names)
    assert all(p.stat().st_size > 1000 and p.read_bytes()[:4] == b"\x89PNG" for p in written)
    before = {p: p.stat().st_mtime_ns for p in written}
    with pytest.raises(UserError, match="exists; pass overwrite=True"):
        traj.save_figures(out)
    assert {p: p.stat().st_mtime_ns for p in written} == before
    assert len(traj.save_figures(out, overwrite=True)) == len(written)


def test_to_xarray_carries_signals_units_and_metrics(traj):
    import xarray as xr  # in the test extra: a missing one fails here
    ds = traj.to_xarray()
    assert isinstance(ds, xr.Dataset)
    np.testing.assert_array_equal(ds["t"].to_numpy(), traj.frame["t"].to_numpy())
    for c in L.TRACE_NAMES[1:]:
        np.testing.assert_array_equal(ds[c].to_numpy(), traj.frame[c].to_numpy())
        assert ds[c].attrs["units"] == traj.frame.attrs["units"][c]
    assert ds["t"].attrs["units"] == "s"
    assert ds.attrs["status"] == "FINISHED"
    assert ds.attrs["metric_rms_e_late_roll"] == traj.metrics["rms_e_late_roll"]


def test_to_xarray_without_xarray_is_a_clear_import_error(traj, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)   # import xarray now fails
    with pytest.raises(ImportError, match="needs xarray.*pip install xarray"):
        traj.to_xarray()
