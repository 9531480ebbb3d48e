"""Robustness options and baseline controllers: each changes the result in the
direction physics says, and each is neutral when off."""
import numpy as np
import pytest
from typer.testing import CliRunner

from quadsmc import ParameterError, Scenario, make_table, run_table, simulate
from quadsmc.cli import app
from quadsmc.core import layout as L

runner = CliRunner()
K, B = 2.980e-6, 1.140e-7


def rotor_speeds_squared(u1, u2, u3, u4, k, b):
    """Inverse of SPEC §1's rotor map U1 = kΣw, U2 = k(w4 − w2), U3 = k(w3 − w1),
    U4 = b(w2 + w4 − w1 − w3), solved by hand (w = Ω²)."""
    s, dd = u1 / k, u4 / b
    even, odd = 0.5 * (s + dd), 0.5 * (s - dd)
    return (0.5 * (odd - u3 / k), 0.5 * (even - u2 / k), 0.5 * (odd + u3 / k),
            0.5 * (even + u2 / k))


def metrics(over, horizon=10.0):
    m = run_table(make_table(1, {"sim.horizon": horizon, **over})).metrics[0]
    return dict(zip(L.METRIC_NAMES, m))


def worst_late(m):
    return max(m[f"rms_e_late_{ch}"] for ch in L.CHANNELS)


# --------------------------------------------------------------------------
# neutral settings reproduce the paper run bit for bit
# --------------------------------------------------------------------------
@pytest.mark.parametrize("neutral", [
    {"noise.seed": 7, "noise.angle_std": 0.0, "noise.rate_std": 0.0, "noise.alt_std": 0.0,
     "noise.vz_std": 0.0, "dist.*.noise_std": 0.0},
    {"control.every": 1},
    {"control.delay": "off", "rotor.time_constant": 0.0, "plant.drag": "off"},
    {"plant.mass_scale": 1.0, "plant.ixx_scale": 1.0, "plant.thrust_scale": 1.0},
    {"dist.*.amplitude2": 0.0, "dist.*.step": 0.0, "rotor.omega_max": np.inf},
], ids=["zero-noise", "rate-1", "no-lag-delay-drag", "unit-scales", "no-extra-dist"])
def test_neutral_options_equal_the_default_bit_for_bit(neutral):
    base = make_table(1, {"sim.horizon": 3.0})
    other = make_table(1, {"sim.horizon": 3.0, **neutral})
    a = run_table(base, trace_rows=[0]).traces[0]
    b = run_table(other, trace_rows=[0]).traces[0]
    np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------
# plant and actuator realism
# --------------------------------------------------------------------------
def test_rotor_limit_caps_speed_and_raises_error_under_a_large_disturbance():
    over = {"dist.*.amplitude": 4.0, "sim.horizon": 8.0}
    free = simulate(over, every=1)
    capped = simulate({**over, "rotor.omega_max": 760.0}, every=1)
    f = capped.frame
    w = np.array(rotor_speeds_squared(f.U1.to_numpy(), f.U2.to_numpy(), f.U3.to_numpy(),
                                      f.U4.to_numpy(), K, B))
    assert np.sqrt(w.max()) <= 760.0 * (1 + 1e-9)
    w_free = np.array(rotor_speeds_squared(*(free.frame[u].to_numpy() for u in ("U1", "U2", "U3", "U4")),
                                           K, B))
    assert np.sqrt(w_free.max()) > 760.0            # the limit was binding
    assert capped.metrics["sat_fraction"] > free.metrics["sat_fraction"]
    worse = [capped.metrics[f"max_abs_e_{ch}"] > free.metrics[f"max_abs_e_{ch}"]
             for ch in ("roll", "pitch", "yaw")]
    assert capped.status.name == "DIVERGED" or all(worse)


def test_motor_lag_raises_the_error_monotonically():
    errs = [worst_late(metrics({"rotor.time_constant": tau})) for tau in (0.0, 0.01, 0.03)]
    assert errs[0] < errs[1] < errs[2]


def test_lagged_speeds_follow_the_command_with_the_time_constant():
    """A thrust step seen through the lag: applied U1 approaches the commanded
    one as 1 − exp(−t/τ) (the lag acts on Ω; at hover U ∝ Ω², small steps)."""
    tau = 0.05
    traj = simulate({"rotor.time_constant": tau, "sim.horizon": 0.3,
                     "dist.*.amplitude": 0.0, "init.z": 10.0, "ref.alt": 10.02}, every=1)
    u1 = traj.frame.U1.to_numpy()
    ref = simulate({"sim.horizon": 0.3, "dist.*.amplitude": 0.0, "init.z": 10.0,
                    "ref.alt": 10.02}, every=1).frame.U1.to_numpy()
    assert abs(u1[0] - ref[0]) < 1e-12          # starts at the first command
    assert np.max(np.abs(np.diff(u1))) < np.max(np.abs(np.diff(ref)))  # smoother


def test_translational_drag_slows_horizontal_and_vertical_motion():
    over = {"init.x_dot": 2.0, "init.y_dot": -1.0, "dist.*.amplitude": 0.0, "sim.horizon": 6.0}
    free = simulate(over, every=100).frame.iloc[-1]
    drag = simulate({**over, "plant.drag": "on"}, every=100).frame.iloc[-1]
    assert free.x_dot == pytest.approx(2.0, abs=1e-6) and free.y_dot == pytest.approx(-1.0, abs=1e-6)
    decay = np.exp(-0.25 / 0.468 * 6.0)          # v(t) = v0 exp(−A t / m), level flight
    assert drag.x_dot == pytest.approx(2.0 * decay, rel=1e-3)
    assert drag.y_dot == pytest.approx(-1.0 * decay, rel=1e-3)
    m_free = metrics({"dist.*.amplitude": 0.0})
    m_drag = metrics({"dist.*.amplitude": 0.0, "plant.drag": "on"})
    assert m_drag["settle_time_alt"] > m_free["settle_time_alt"]   # drag opposes the descent


def test_heavier_plant_sags_below_the_set_point():
    traj = simulate({"plant.mass_scale": 1.2, "sim.horizon": 15.0}, every=10)
    f = traj.frame
    late = f[f.t > 10.0]
    assert (late.z - 10.0).mean() < -1e-3
    ok = simulate({"sim.horizon": 15.0}, every=10).frame
    assert abs((ok[ok.t > 10.0].z - 10.0).mean()) < 1e-5


def test_inertia_error_is_absorbed_by_the_switching_term():
    m = metrics({"plant.ixx_scale": 1.3, "plant.iyy_scale": 0.8})
    assert m["diverged"] == 0 and worst_late(m) < 1e-3


# --------------------------------------------------------------------------
# disturbance-model error
# --------------------------------------------------------------------------
def test_frequency_mismatch_leaves_an_estimation_error_that_grows_with_it():
    errs = [metrics({"dist.*.observer_frequency": w})["rms_dtilde_late_roll"]
            for w in (1.0, 1.1, 1.5)]
    assert errs[0] < 1e-9 < errs[1] < errs[2]


def test_second_harmonic_step_and_noise_disturbances():
    base = metrics({})
    two = metrics({"dist.roll.amplitude2": 0.3, "dist.roll.frequency2": 3.0})
    assert two["rms_dtilde_late_roll"] > 1e3 * base["rms_dtilde_late_roll"]
    traj = simulate({"dist.roll.step": 0.4, "dist.roll.step_time": 4.0, "sim.horizon": 6.0},
                    every=1).frame
    jump = traj.d_roll.to_numpy() - 0.5 * np.sin(traj.t.to_numpy())
    # 1e-15: the kernel's vectorised sine is within 2 ulp of numpy's
    assert np.all(np.abs(jump[traj.t < 4.0]) < 1e-15)
    np.testing.assert_allclose(jump[traj.t >= 4.0], 0.4, rtol=1e-14)
    # a step is outside the harmonic observer's model: d̂ keeps an error after it
    err = (traj.d_roll - traj.dhat_roll).abs()
    assert err[traj.t < 4.0].iloc[-1] < 1e-6 and err[traj.t > 5.0].max() > 1e-2
    noisy = [simulate({"dist.roll.noise_std": 0.2, "noise.seed": s, "sim.horizon": 20.0},
                      every=1).frame for s in (1, 1, 2)]
    d = [(f.d_roll - 0.5 * np.sin(f.t)).to_numpy() for f in noisy]
    np.testing.assert_array_equal(d[0], d[1])            # same seed, same noise
    assert not np.array_equal(d[0], d[2])
    assert 0.1 < d[0].std() < 0.3                       # about the std asked for
    spectrum = np.abs(np.fft.rfft(d[0] * np.hanning(d[0].size)))
    freqs = 2 * np.pi * np.fft.rfftfreq(d[0].size, 1e-3)
    assert spectrum[freqs > 7.0].max() < 0.02 * spectrum.max()   # band-limited to 5 rad/s


# --------------------------------------------------------------------------
# measurement and sampling
# --------------------------------------------------------------------------
def test_measurement_noise_raises_error_and_is_seeded():
    quiet = worst_late(metrics({}))
    n1 = metrics({"noise.angle_std": 1e-4, "noise.rate_std": 1e-3, "noise.seed": 3})
    n1b = metrics({"noise.angle_std": 1e-4, "noise.rate_std": 1e-3, "noise.seed": 3})
    n2 = metrics({"noise.angle_std": 1e-4, "noise.rate_std": 1e-3, "noise.seed": 4})
    assert worst_late(n1) > 10 * quiet
    np.testing.assert_array_equal(list(n1.values()), list(n1b.values()))
    assert n1["rms_e_late_roll"] != n2["rms_e_late_roll"]


def test_noise_reaches_the_controller_not_the_plant():
    traj = simulate({"noise.alt_std": 0.05, "sim.horizon": 1.0}, every=1).frame
    assert np.all(np.diff(traj.z) < 0.1)           # the true height stays smooth
    quiet = simulate({"sim.horizon": 1.0}, every=1).frame
    assert np.abs(traj.U1 - quiet.U1).max() > 0.1   # the thrust reacts to the noise


def test_slower_control_and_delay_raise_the_error():
    e1 = worst_late(metrics({}))
    e5 = worst_late(metrics({"control.every": 5}))
    e20 = worst_late(metrics({"control.every": 20}))
    assert e1 < e5 < e20
    ed = worst_late(metrics({"control.delay": "on"}))
    assert ed > e1
    traj = simulate({"control.every": 10, "sim.horizon": 0.1}, every=1).frame
    u = traj.U2.to_numpy()[:100].reshape(10, 10)
    assert np.all(u == u[:, :1])                    # held between updates


# --------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["linear_smc", "pid"])
def test_baselines_settle_the_paper_scenario_without_disturbance(kind):
    m = metrics({"control.kind": kind, "dist.*.amplitude": 0.0}, horizon=20.0)
    assert m["diverged"] == 0
    for ch in L.CHANNELS:
        assert np.isfinite(m[f"settle_time_{ch}"]), ch
        assert m[f"final_abs_e_{ch}"] < 0.5 * Scenario()[f"metric.{ch}.band"], ch


@pytest.mark.parametrize("switching", ["sign", "tanh"])
def test_observer_off_equals_observer_on_without_disturbance(switching):
    """With d = 0 the observer's estimate stays at round-off (ξ̂(0) = ξ(0) = 0,
    so there is no transient), and the two laws coincide. The Levant
    differentiator is replaced by the model derivative here: on a zero input it
    chatters at about λ1·dt, which the law passes on (next test)."""
    over = {"dist.*.amplitude": 0.0, "sim.horizon": 5.0, "control.switching": switching,
            "control.derivative": "model"}
    on = simulate(over, every=1).frame
    off = simulate({**over, "control.kind": "ntsmc_no_observer"}, every=1).frame
    assert np.abs(on.dhat_alt).max() < 1e-11
    for s in L.STATE_NAMES:
        np.testing.assert_allclose(off[s], on[s], rtol=0, atol=1e-9, err_msg=s)


def test_levant_differentiator_chatter_reaches_the_law():
    """On d̂ ≈ 0 the discrete differentiator's r1 switches by ±λ1·dt each step;
    its v0 enters u directly, so the DO law with Levant's derivative differs
    from the observer-free law by a small, bounded amount."""
    over = {"dist.*.amplitude": 0.0, "sim.horizon": 5.0}
    on = simulate(over, every=1).frame
    off = simulate({**over, "control.kind": "ntsmc_no_observer"}, every=1).frame
    gap = np.abs(on.z - off.z).max()
    assert 1e-6 < gap < 0.05


def test_the_observer_is_what_rejects_the_disturbance():
    do = metrics({"dist.*.amplitude": 1.0})
    nodo = metrics({"dist.*.amplitude": 1.0, "control.kind": "ntsmc_no_observer"})
    pid = metrics({"dist.*.amplitude": 1.0, "control.kind": "pid"})
    assert worst_late(do) < 1e-4
    assert nodo["diverged"] or worst_late(nodo) > 100 * worst_late(do)
    assert worst_late(pid) > 100 * worst_late(do)


# --------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------
@pytest.mark.parametrize("over, fragment", [
    ({"rotor.time_constant": -0.01}, "rotor.time_constant: must be >= 0"),
    ({"rotor.omega_min": 800.0, "rotor.omega_max": 700.0}, "rotor.omega_min: must be <= rotor.omega_max"),
    ({"noise.angle_std": -1e-3}, "noise.angle_std: must be >= 0"),
    ({"dist.pitch.noise_std": -0.1}, "dist.pitch.noise_std: must be >= 0"),
    ({"control.every": 0}, "control.every: must be a positive whole number"),
    ({"control.every": 2.5}, "control.every: must be a positive whole number"),
    ({"control.kind": 7}, "control.kind: must be one of do_ntsmc (0)"),
    ({"plant.mass_scale": 0.0}, "plant.mass_scale: must be > 0"),
    ({"noise.seed": -1}, "noise.seed: must be a whole number >= 0"),
])
def test_bad_realism_values(over, fragment):
    with pytest.raises(ParameterError) as err:
        Scenario(over)
    assert fragment in str(err.value)


def test_bad_controller_kind_from_the_cli():
    r = runner.invoke(app, ["simulate", "--set", "control.kind=lqr"])
    assert r.exit_code == 2 and "control.kind: cannot read 'lqr'" in r.output


def test_compare_end_to_end(tmp_path):
    import pandas as pd
    out = tmp_path / "cmp.parquet"
    r = runner.invoke(app, ["compare", "--n", "6", "--max", "2", "--set", "sim.horizon=1",
                            "--out", str(out), "--plot"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(out)
    assert len(df) == 24 and sorted(df["controller"].astype(str).unique()) == sorted(L.CONTROLLERS)
    # same scenarios under each controller: identical amplitudes, in the same order
    amps = [df.loc[df["controller"] == k, "dist.yaw.amplitude"].to_numpy() for k in L.CONTROLLERS]
    for a in amps[1:]:
        np.testing.assert_array_equal(a, amps[0])
    for k in L.CONTROLLERS:
        assert k in r.output
    assert "success" in r.output and "effort" in r.output
    assert (tmp_path / "cmp-success-by-controller.png").exists()
    assert (tmp_path / "cmp-errors-by-controller.png").exists()
    csv = pd.read_csv(tmp_path / "cmp-compare.csv")
    assert list(csv["controller"]) == list(L.CONTROLLERS)
    from quadsmc.results.compare import compare_table
    t = compare_table(df).set_index("controller")
    for k in L.CONTROLLERS:
        g = df[df["controller"] == k]
        assert t.loc[k, "success_rate"] == pytest.approx(g["success"].mean())
        ok = g[~g["diverged"]]
        worst = ok[[f"rms_e_late_{c}" for c in ("roll", "pitch", "yaw")]].max(axis=1)
        if len(ok):
            assert t.loc[k, "rms_e_angles_p50"] == pytest.approx(worst.median(), rel=1e-12)


def test_compare_bad_controller_list():
    r = runner.invoke(app, ["compare", "--controllers", "do_ntsmc,lqr"])
    assert r.exit_code == 2 and "unknown controller 'lqr'" in r.output
