"""Disturbance observer and differentiator against closed forms (SPEC.md §3–4)."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from quadsmc import simulate
from quadsmc.core import layout as L
from quadsmc.core.fmath import sign
from quadsmc.core.model import levant_v0


def _error_closed_form(t, tau, phase, w, pole):
    """C exp((A - KC) t) e(0) with e(0) = [τ sin φ0, τ cos φ0] (Chen 2004)."""
    k1, k2 = 2 * pole, (pole ** 2 - w ** 2) / w
    M = np.array([[-k1, w], [-w - k2, 0.0]])
    e0 = np.array([tau * math.sin(phase), tau * math.cos(phase)])
    return np.array([(expm(M * ti) @ e0)[0] for ti in t])


@pytest.mark.parametrize("overrides", [
    {},  # the paper scenario
    {"dist.roll.amplitude": 1.3, "dist.roll.phase": 0.7, "dist.pitch.frequency": 2.0,
     "dist.yaw.phase": -1.1, "gain.yaw.observer_pole": 3.0, "dist.alt.amplitude": 0.2,
     "control.switching": "tanh"},
], ids=["paper", "varied"])
def test_estimation_error_follows_closed_form(overrides):
    traj = simulate({**overrides, "sim.horizon": 3.0}, every=1)
    f = traj.frame
    t = f["t"].to_numpy()
    sc = traj.scenario
    for ch in L.CHANNELS:
        tau = sc[f"dist.{ch}.amplitude"]
        ref = _error_closed_form(t[::10], tau, sc[f"dist.{ch}.phase"],
                                 sc[f"dist.{ch}.frequency"], sc[f"gain.{ch}.observer_pole"])
        err = (f[f"d_{ch}"] - f[f"dhat_{ch}"]).to_numpy()[::10]
        np.testing.assert_allclose(err, ref, rtol=0, atol=1e-9 * tau,
                                   err_msg=f"channel {ch}")


def test_rk4_order_on_observer_error_dynamics():
    """Log error against log dt of the kernel's integrator: slope 4 ± 0.3.

    The error e = ξ − ξ̂ obeys ė = (A − KC)e whatever the plant does, and the
    inputs are constant within a step, so the kernel's d − d̂ at t = 2 s
    against the matrix exponential measures RK4's global error alone."""
    dts = np.array([0.1, 0.05, 0.025, 0.0125])
    errs = []
    for dt in dts:
        traj = simulate({"sim.dt": dt, "sim.horizon": 2.0, "control.switching": "tanh",
                         "gain.*.observer_pole": 8.0}, every=1)
        assert traj.status.name == "FINISHED"
        last = traj.frame.iloc[-1]
        assert last["t"] == pytest.approx(2.0)
        exact = _error_closed_form([2.0], 0.5, 0.0, 1.0, 8.0)[0]
        errs.append(abs((last["d_roll"] - last["dhat_roll"]) - exact))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(4.0, abs=0.3), (slope, errs)


def _rk4_differentiator(f, t_end, dt, lam0, lam1):
    """Integrate Levant's differentiator on f(t) with the kernel's own
    v0 and sign functions, classic RK4, and return (t, v0(t))."""
    def rhs(t, r):
        e = r[0] - f(t)
        return np.array([levant_v0(r[0], r[1], f(t), lam0), -lam1 * sign(e)])
    n = int(round(t_end / dt))
    r = np.array([f(0.0), 0.0])
    ts, est = [], []
    for k in range(n + 1):
        t = k * dt
        ts.append(t)
        est.append(levant_v0(r[0], r[1], f(t), lam0))
        k1 = rhs(t, r)
        k2 = rhs(t + dt / 2, r + dt / 2 * k1)
        k3 = rhs(t + dt / 2, r + dt / 2 * k2)
        k4 = rhs(t + dt, r + dt * k3)
        r = r + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ts), np.array(est)


def test_differentiator_tracks_derivative_of_sine():
    t, est = _rk4_differentiator(math.sin, 10.0, 1e-3, 6.0, 8.0)
    sel = t >= 1.0
    worst = np.max(np.abs(est[sel] - np.cos(t[sel])))
    assert worst < 2e-2, worst


def test_paper_scenario_settles_as_spec_says(paper_run):
    """SPEC.md §6: angles < 1e-5 rad after 3 s, |z − 10| < 1e-5 m and
    |d − d̂| < 1e-6 after 5 s; largest angle about 2e-3 rad; U1 in 3.3–6.5 N."""
    f = paper_run.frame
    t = f["t"].to_numpy()
    for s in ("phi", "theta", "psi"):
        assert np.abs(f[s][t >= 3.0]).max() < 1e-5, s
        assert 1e-3 < np.abs(f[s]).max() < 3e-3, s
    assert np.abs(f["z"][t >= 5.0] - 10.0).max() < 1e-5
    for ch in L.CHANNELS:
        assert np.abs((f[f"d_{ch}"] - f[f"dhat_{ch}"])[t >= 5.0]).max() < 1e-6, ch
    assert f["U1"].min() >= 3.3 and f["U1"].max() <= 6.5
    assert paper_run.status.name == "FINISHED"
