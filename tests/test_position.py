"""The outer x–y position loop, its command filter and its paths (SPEC §12).

Closed forms: the critically damped filter's step response; the paths'
derivatives against finite differences. Behaviour the design guarantees:
hover held at a displaced target, a circle flown with bounded error. Kernel
against the NumPy reference on every path: ``test_oracle_options.py``.
"""
import math

import numpy as np
import pytest

from quadsmc import ParameterError, make_table, run_table
from quadsmc.core import layout as L
from quadsmc.core.model import command_filter, filter_acceleration, path_reference

QUIET = {f"dist.{ch}.amplitude": 0.0 for ch in L.CHANNELS} | {"init.z": 10.0}


def test_command_filter_step_response_is_the_closed_form():
    """x(t) = u (1 − (1 + ω t) e^{−ω t}), ẋ = u ω² t e^{−ω t} from rest, and
    ẍ = u ω² (1 − ω t) e^{−ω t}, at every step of a 2 s run."""
    wf, h, u = 8.0, 1e-3, 0.3
    e = math.exp(-wf * h)
    x = v = 0.0
    for n in range(1, 2001):
        x, v = command_filter(x, v, u, wf, e, h)
        t = n * h
        decay = math.exp(-wf * t)
        assert x == pytest.approx(u * (1 - (1 + wf * t) * decay), abs=1e-14)
        assert v == pytest.approx(u * wf * wf * t * decay, abs=1e-13)
        assert filter_acceleration(x, v, u, wf) == pytest.approx(
            u * wf * wf * (1 - wf * t) * decay, abs=1e-12)


@pytest.mark.parametrize("path", ["circle", "figure8", "waypoints"])
def test_path_derivatives_are_those_of_the_path(path):
    k = float(L.PATHS.index(path))
    R, period, h = 1.5, 8.0, 1e-5
    args = (k, 0.3, -0.2, R, 2 * math.pi / period, period / 4)
    for t in (0.7, 1.3, 2.9, 5.1, 7.5, 11.0):   # inside legs, past one lap
        f = path_reference(args[0], t, *args[1:])
        p = path_reference(args[0], t + h, *args[1:])
        m = path_reference(args[0], t - h, *args[1:])
        for i in (0, 3):   # x, y
            assert f[i + 1] == pytest.approx((p[i] - m[i]) / (2 * h), rel=1e-6, abs=1e-8)
            assert f[i + 2] == pytest.approx((p[i + 1] - m[i + 1]) / (2 * h), rel=1e-6, abs=1e-7)


def test_waypoints_visit_the_corners_at_rest():
    """At each quarter period the waypoint path sits on the next corner of the
    R-square, at rest."""
    k = float(L.PATHS.index("waypoints"))
    R, period = 2.0, 8.0
    corners = [(0, 0), (R, 0), (R, R), (0, R), (0, 0)]
    for i, (cx, cy) in enumerate(corners):
        x, xd, xdd, y, yd, ydd = path_reference(k, i * period / 4, 1.0, 1.0, R, 2 * math.pi / period,
                                                period / 4)
        assert (x, y) == pytest.approx((1.0 + cx, 1.0 + cy), abs=1e-12)
        assert (xd, yd, xdd, ydd) == pytest.approx((0, 0, 0, 0), abs=1e-12)


def _run(over, every=100):
    res = run_table(make_table(1, {**QUIET, **over}), trace_rows=[0], every=every)
    return dict(zip(L.METRIC_NAMES, res.metrics[0])), res.traces[0]


def test_hover_is_held_at_a_displaced_target():
    """From the origin to (1, −0.5): the vehicle gets there and stays (within
    2 mm over the second half), tilting no more than the loop allows."""
    m, tr = _run({"control.position": "on", "ref.x": 1.0, "ref.y": -0.5})
    assert m["diverged"] == 0.0
    assert m["max_pos_e_late"] < 2e-3
    assert tr[-1, 1 + L.X_X] == pytest.approx(1.0, abs=2e-3)
    assert tr[-1, 1 + L.X_Y] == pytest.approx(-0.5, abs=2e-3)
    assert np.abs(tr[:, 1 + L.X_PHI]).max() <= 0.35 + 1e-3


def test_without_the_loop_x_and_y_are_left_free():
    """control.position = off (the paper): a tilted start drifts away from
    (ref.x, ref.y) and nothing brings it back."""
    m, tr = _run({"init.phi": 0.05, "init.x_dot": 0.2})
    assert m["max_pos_e_late"] > 1.0


@pytest.mark.parametrize("path, bound", [("circle", 0.02), ("helix", 0.02), ("figure8", 0.05)])
def test_paths_are_flown_with_bounded_error(path, bound):
    """A 1 m, 20 s lap: the late 3-D error stays below ``bound`` (measured
    0.007 m for the circle and helix, 0.024 m for the figure-eight), well below
    the 1 m radius, and the helix climbs as asked."""
    m, tr = _run({"control.position": "on", "ref.path": path, "ref.path.climb_rate": 0.1})
    assert m["diverged"] == 0.0
    assert m["max_pos_e_late"] < bound
    z_end = tr[-1, 1 + L.X_Z]
    assert z_end == pytest.approx(12.0 if path == "helix" else 10.0, abs=0.01)


@pytest.mark.parametrize("over, name, rule", [
    ({"control.position": "on", "control.filter_bandwidth": 4000.0}, "control.filter_bandwidth",
     "Nyquist"),
    ({"control.position": "on", "control.max_tilt": 1.6}, "control.max_tilt", "sim.max_angle"),
    ({"control.position": "on", "ref.path.period": 0.0}, "ref.path.period", "> 0"),
    ({"control.position": "on", "ref.path.period": 1e-5}, "ref.path.period", "1e6"),
    ({"ref.path": "circle"}, "ref.path", "control.position = on"),
    ({"control.position": "on", "ref.roll.kind": "sine"}, "ref.roll.kind", "control.position"),
    ({"control.position": "on", "ref.pitch": 0.1}, "ref.pitch", "control.position"),
])
def test_loops_the_vehicle_cannot_fly_are_refused(over, name, rule):
    with pytest.raises(ParameterError) as err:
        make_table(1, over)
    assert str(err.value).startswith(name + ":") and rule in str(err.value)


def test_tracking_figures_and_their_errors(tmp_path):
    """simulate's tracking figures are written, and the errors they draw are
    the ones the metrics summarise (the 3-D error's maxima, every step)."""
    from quadsmc import simulate
    from quadsmc.figures.paths import tracking_errors, tracking_figures
    from quadsmc.scenario.params import Scenario

    sc = Scenario.from_assignments(["control.position=on", "ref.path=helix", "sim.horizon=4",
                                    "ref.path.period=4"])
    traj = simulate(sc, every=1)
    err = tracking_errors(traj.frame)
    half = len(err["pos"]) // 2
    assert err["pos"].max() == pytest.approx(traj.metrics["max_pos_e"], rel=1e-12)
    assert err["pos"][half:].max() == pytest.approx(traj.metrics["max_pos_e_late"], rel=1e-12)
    assert np.abs(err["alt"]).max() == pytest.approx(traj.metrics["max_abs_e_alt"], rel=1e-12)
    written = tracking_figures(traj.frame, tmp_path)
    assert sorted(p.name for p in written) == ["path3d.png", "tracking_error.png"]
    assert all(p.stat().st_size > 10_000 for p in written)
