"""Each robustness extension of SPEC.md §10, kernel against the NumPy reference.

The kernel runs through the public API (``quadsmc.run_table`` with every row
traced); the reference (``quadsmc.oracle``) transcribes SPEC §1–5 and §10
independently. Per option: one short scenario compared signal by signal,
norm-relative over the trajectory (helpers and reasoning in
``test_oracle.py``), and one check that the option changes the trace
against the same scenario without it, so that an option silently ignored by
both implementations fails too.

Tolerance. The scenarios are 0.5 s (500 steps) of the smooth configuration
(tanh switching, model derivative of d̂, where the option allows) from a busy
initial state, where the closed loop does not amplify rounding: the measured
agreement (largest signal) is 2e-16 .. 1.3e-14 for every option; the largest
are motor lag with control.every = 3 (1.3e-14 on U2) and ntsmc_no_observer
(1.1e-14 on U2; test_oracle.py says why U is the signal that passes
on rounding near v = 0). Every case is held to RTOL = 1e-12, measurement and
disturbance noise included: the generator is exact uint64 arithmetic, and
NumPy's log/cos/sin agree with numba's to an ulp or so, which over these
horizons stays at 3e-15 (noise cases measured 1.2e-15 .. 3.8e-15). The
Levant-differentiator cases (noise through the differentiator) run 0.1 s,
inside the window where the discontinuous differentiator has not yet
amplified rounding (measured 1.2e-15 and 1.7e-16).
"""
import numpy as np
import pytest
from test_oracle import BUSY_START, SMOOTH, assert_traces_close, reference_traces, signal_errors

import quadsmc
from quadsmc import oracle as reference
from quadsmc.core import layout as L
from quadsmc.scenario.params import make_table

RTOL = 1e-12
HORIZON = 0.5
#: a noisy measurement of every channel, output and rate
NOISE = {"noise.seed": 7, "noise.angle_std": 1e-3, "noise.rate_std": 1e-2,
         "noise.alt_std": 1e-2, "noise.vz_std": 2e-2}
#: rotor limits that clip in the busy transient (at the low end too)
LIMITS = {"rotor.omega_min": 580.0, "rotor.omega_max": 700.0}
LEVANT = {"control.switching": L.SW_TANH, "control.derivative": L.DER_LEVANT}
#: turbulence from wind.w20 in a mean wind (its scales shortened so that it moves within 0.5 s)
WIND_TURB = {"plant.drag": "on", "wind.speed": 6.0, "wind.direction": 2.0, "wind.vertical": 0.3,
             "wind.w20": 15.4, "wind.length_u": 4.0, "wind.length_v": 3.0, "wind.length_w": 1.5,
             "noise.seed": 5}
#: PID, the configuration its own options are added to (and compared against)
PID = {**SMOOTH, "control.kind": "pid"}

#: name -> (configuration the option is added to, the option, horizon s)
CASES = {
    "every": (SMOOTH, {"control.every": 3}, HORIZON),
    "delay": (SMOOTH, {"control.delay": "on"}, HORIZON),
    "delay+every": (SMOOTH, {"control.delay": "on", "control.every": 4}, HORIZON),
    "measurement-noise": (SMOOTH, NOISE, HORIZON),
    "measurement-noise+every": (SMOOTH, {**NOISE, "control.every": 5}, HORIZON),
    "measurement-noise-seed0": (SMOOTH, {**NOISE, "noise.seed": 0}, HORIZON),
    "measurement-noise-levant": (LEVANT, NOISE, 0.1),
    "ntsmc_no_observer": (SMOOTH, {"control.kind": "ntsmc_no_observer"}, HORIZON),
    "linear_smc": (SMOOTH, {"control.kind": "linear_smc"}, HORIZON),
    "linear_smc-levant": (LEVANT, {"control.kind": "linear_smc"}, 0.1),
    # PID anti-windup: from the busy start a rotor is clipped (at w < 0) in
    # ~15 % of the updates (test_pid_anti_windup_is_exercised shows that the
    # rule matters)
    "pid": (SMOOTH, {"control.kind": "pid"}, HORIZON),
    "pid-clamped": (PID, {"gain.*.pid_imax": 0.01}, HORIZON),
    "pid-rotor-limits": (PID, {"rotor.omega_min": 450.0, "rotor.omega_max": 700.0}, HORIZON),
    # under delay, "the previous update's command" is the one *computed* at the
    # previous update (applied from this one on); reading it as the command
    # applied during the previous interval instead moves the trace by 3e-3
    "pid+delay+every": (PID, {"control.delay": "on", "control.every": 2}, HORIZON),
    "motor-lag": (SMOOTH, {"rotor.time_constant": 0.02}, HORIZON),
    # with every > 1 the law's Ωr is the previous *step's* applied speeds
    "motor-lag+every": (SMOOTH, {"rotor.time_constant": 0.05, "control.every": 3}, HORIZON),
    "mass-inertia-error": (SMOOTH, {"plant.mass_scale": 1.1, "plant.ixx_scale": 0.9,
                                    "plant.iyy_scale": 1.15, "plant.izz_scale": 1.05}, HORIZON),
    "rotor-coefficient-error": (SMOOTH, {"plant.thrust_scale": 1.08,
                                         "plant.torque_scale": 0.9}, HORIZON),
    "drag": (SMOOTH, {"plant.drag": "on", "vehicle.drag_z": 0.4}, HORIZON),
    "second-harmonic": (SMOOTH, {"dist.*.amplitude2": 0.3, "dist.*.phase2": 0.4,
                                 "dist.yaw.frequency2": 5.0}, HORIZON),
    # a step between stage times, and one on a grid time (t_250 = 0.25 exactly)
    "step": (SMOOTH, {"dist.*.step": 0.2, "dist.*.step_time": 0.3337,
                      "dist.roll.step": -0.3}, HORIZON),
    "step-on-grid": (SMOOTH, {"dist.*.step": 0.2, "dist.*.step_time": 0.25}, HORIZON),
    "disturbance-noise": (SMOOTH, {"noise.seed": 11, "dist.*.noise_std": 0.3,
                                   "dist.*.noise_bandwidth": 8.0}, HORIZON),
    "matched": (SMOOTH, {"dist.*.matched_amplitude": 0.5, "dist.*.matched_frequency": 2.0,
                         "dist.yaw.matched_phase": 1.1}, HORIZON),
    "switching-sat": (SMOOTH, {"control.switching": "sat"}, HORIZON),
    "derivative-zero": (SMOOTH, {"control.derivative": "zero"}, HORIZON),
    "sat-zero": (SMOOTH, {"control.switching": "sat", "control.derivative": "zero"}, HORIZON),
    "p/q=9/7": (SMOOTH, {"gain.*.p": 9, "gain.*.q": 7}, HORIZON),
    "p/q-per-channel": (SMOOTH, {"gain.roll.p": 7, "gain.roll.q": 5, "gain.pitch.p": 11,
                                 "gain.pitch.q": 7, "gain.yaw.p": 13, "gain.yaw.q": 11,
                                 "gain.alt.p": 9, "gain.alt.q": 5}, HORIZON),
    "rotor-limits": (SMOOTH, LIMITS, HORIZON),
    # time-varying references (SPEC §11): each shape, mid-move within the run
    "ref-sine": (SMOOTH, {"ref.*.kind": "sine", "ref.*.amplitude": 0.05, "ref.*.frequency": 4.0,
                          "ref.alt.amplitude": 0.5, "ref.yaw.start": 0.1}, HORIZON),
    "ref-ramp": (SMOOTH, {"ref.*.kind": "ramp", "ref.*.rate": 0.2, "ref.*.start": 0.1,
                          "ref.alt.rate": -1.0}, HORIZON),
    "ref-quintic": (SMOOTH, {"ref.*.kind": "quintic", "ref.*.amplitude": 0.1,
                             "ref.*.start": 0.05, "ref.*.duration": 0.3}, HORIZON),
    "ref-step": (SMOOTH, {"ref.*.kind": "step", "ref.*.amplitude": 0.05,
                          "ref.*.start": 0.2503}, HORIZON),
    "ref-sine-linear_smc": (SMOOTH, {"control.kind": "linear_smc", "ref.*.kind": "sine",
                                     "ref.*.amplitude": 0.05, "ref.*.frequency": 4.0}, HORIZON),
    "ref-sine-pid": (PID, {"ref.*.kind": "sine", "ref.*.amplitude": 0.05,
                           "ref.*.frequency": 4.0}, HORIZON),
    # the position loop (SPEC §12) on each path, short laps so that the 0.5 s
    # see the path turn; every = 2 holds the tilt commands between updates
    "position-hover": (SMOOTH, {"control.position": "on", "ref.x": 0.5, "ref.y": -0.3}, HORIZON),
    "position-circle": (SMOOTH, {"control.position": "on", "ref.path": "circle",
                                 "ref.path.period": 1.0, "ref.path.radius": 0.5}, HORIZON),
    "position-helix+every": (SMOOTH, {"control.position": "on", "ref.path": "helix",
                                      "ref.path.period": 1.0, "ref.path.climb_rate": 0.5,
                                      "control.every": 2, "init.psi": 0.4}, HORIZON),
    "position-figure8": (SMOOTH, {"control.position": "on", "ref.path": "figure8",
                                  "ref.path.period": 1.0, "control.max_tilt": 0.05}, HORIZON),
    "position-waypoints-pid": (PID, {"control.position": "on", "ref.path": "waypoints",
                                     "ref.path.period": 0.8, "control.filter_bandwidth": 20.0},
                               HORIZON),
    "ref-quintic-no-observer": (SMOOTH, {"control.kind": "ntsmc_no_observer",
                                         "ref.*.kind": "quintic", "ref.*.amplitude": 0.1,
                                         "ref.*.duration": 0.4}, HORIZON),
    # wind through the drag on the air-relative velocity (SPEC §14): mean, Dryden
    # turbulence (short scales and a fast airspeed so that 0.5 s sees it move),
    # a gust inside the run, and all of them on a preset vehicle
    "wind-mean": (SMOOTH, {"plant.drag": "on", "wind.speed": 4.0, "wind.direction": 0.7,
                           "wind.vertical": -0.5}, HORIZON),
    "wind-turbulence": (SMOOTH, {**WIND_TURB}, HORIZON),
    "wind-turbulence-given": (SMOOTH, {**WIND_TURB, "wind.sigma_u": 2.0, "wind.sigma_v": 0.0,
                                       "wind.length_u": 3.0, "wind.length_w": 2.0,
                                       "wind.airspeed": 12.0}, HORIZON),
    "wind-gust": (SMOOTH, {"plant.drag": "on", "wind.gust.amplitude": 3.0,
                           "wind.gust.direction": -1.0, "wind.gust.vertical": 1.5,
                           "wind.gust.start": 0.1003, "wind.gust.duration": 0.3}, HORIZON),
    "wind-everything": (SMOOTH, {**WIND_TURB, "wind.gust.amplitude": 2.0, "wind.gust.length": 2.0,
                                 "wind.gust.start": 0.05, "control.position": "on",
                                 "ref.x": 0.2, "control.every": 2}, HORIZON),
    "wind-hummingbird": (SMOOTH, {**WIND_TURB, "vehicle.preset": "hummingbird"}, HORIZON),
    "everything": (SMOOTH, {
        "control.kind": "linear_smc", "control.every": 2, "control.delay": "on",
        **NOISE, "rotor.time_constant": 0.03, "plant.mass_scale": 1.05,
        "plant.izz_scale": 0.95, "plant.thrust_scale": 0.95, "plant.drag": "on",
        "dist.*.amplitude2": 0.2, "dist.*.step": 0.1, "dist.*.step_time": 0.2503,
        "dist.*.noise_std": 0.2, "dist.*.matched_amplitude": 0.2, "rotor.omega_max": 720.0,
        "gain.*.p": 7, "gain.*.q": 5}, HORIZON),
}


# --------------------------------------------------------------------------
# fixtures: every scenario runs once per module, kernel and reference
# --------------------------------------------------------------------------
def kernel_traces(table):
    """The kernel's traces of every row, (N, R, N_TRACE), via the public API."""
    result = quadsmc.run_table(table, trace_rows=range(len(table)), every=1)
    assert not result.metrics[:, L.M_DIVERGED].any(), "a test scenario diverged"
    return np.stack([result.traces[i] for i in range(len(table))])


def _key(config, option, horizon):
    return repr((sorted(config.items()), sorted(option.items()), horizon))


def _table(config, option, horizon):
    return make_table(1, {**BUSY_START, **config, "sim.horizon": horizon, **option})


@pytest.fixture(scope="module")
def run():
    """``run(config, option, horizon) -> (kernel (R, T), reference (R, T))``
    for every case of :data:`CASES` and its baseline (the same configuration
    without the option, for the change test).

    All of them run up front, one table per horizon for each implementation:
    the reference's cost is per step (a few ms of NumPy calls), nearly
    whatever the row count, and a row's numbers do not depend on the rows
    beside it (test_per_row_options_in_one_batch for the reference,
    test_batch.py for the kernel). The kernel's first run compiles (or loads
    from numba's cache)."""
    scenarios = {}
    for config, option, horizon in CASES.values():
        for o in (option, {}):
            scenarios.setdefault(_key(config, o, horizon), (config, o, horizon))
    cache = {}
    for h in sorted({h for _, _, h in scenarios.values()}):
        keys = [k for k, (_, _, horizon) in scenarios.items() if horizon == h]
        table = np.concatenate([_table(*scenarios[k]) for k in keys])
        kernel = kernel_traces(table)
        ref = reference_traces(reference.simulate(table))
        for i, k in enumerate(keys):
            cache[k] = (kernel[i], ref[i])

    def go(config, option, horizon):
        return cache[_key(config, option, horizon)]

    return go


# --------------------------------------------------------------------------
# per option: agreement, and the option is not ignored
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_option_agrees_with_reference(run, name):
    config, option, horizon = CASES[name]
    kernel, ref = run(config, option, horizon)
    assert kernel.shape == ref.shape == (round(horizon / 1e-3) + 1, L.N_TRACE)
    assert_traces_close(kernel, ref, RTOL, name)


@pytest.mark.parametrize("name", list(CASES))
def test_option_changes_the_trace(run, name):
    config, option, horizon = CASES[name]
    kernel, ref = run(config, option, horizon)
    kernel0, ref0 = run(config, {}, horizon)
    for label, with_, without in (("kernel", kernel, kernel0), ("reference", ref, ref0)):
        change = signal_errors(with_, without).max()
        assert change > 1e-4, f"{name}: the {label}'s trace moves by only {change:.1e}"


def test_pid_anti_windup_is_exercised(run, monkeypatch):
    """Without the anti-windup rule (integrate even after a clipped command)
    the reference leaves the kernel by far more than RTOL in the pid
    scenario: the rule is tested, not just present."""
    config, option, horizon = CASES["pid"]
    kernel, _ = run(config, option, horizon)
    allocate = reference.allocate
    clips = []

    def never_clipped(U_cmd, model):
        w, clipped = allocate(U_cmd, model)
        clips.append(bool(clipped[0]))
        return w, np.zeros_like(clipped)

    monkeypatch.setattr(reference, "allocate", never_clipped)
    table = _table(config, option, horizon)
    ignoring = reference_traces(reference.simulate(table))[0]
    assert 0.05 < np.mean(clips) < 0.5, np.mean(clips)   # measured 0.15
    assert signal_errors(kernel, ignoring).max() > 1e-3     # measured 0.28


# --------------------------------------------------------------------------
# per-row values in one batch
# --------------------------------------------------------------------------
def test_per_row_options_in_one_batch():
    """Rows with different kinds, update periods, delays, lags and noise run
    in one table, each on its own schedule (measured agreement 3.5e-14 at worst, row 2)."""
    table = make_table(6, {
        **BUSY_START, **SMOOTH, "sim.horizon": HORIZON,
        "control.kind": [0, 1, 2, 3, 0, 3], "control.every": [1, 3, 2, 4, 5, 1],
        "control.delay": [0, 1, 1, 0, 1, 1], "rotor.time_constant": [0, 0.02, 0, 0.05, 0.01, 0],
        "noise.seed": [1, 2, 3, 4, 5, 6], "noise.rate_std": [0, 1e-2, 2e-2, 1e-2, 0, 5e-3],
        "plant.mass_scale": [1, 1.1, 0.9, 1, 1.05, 1], "plant.drag": [0, 1, 0, 1, 0, 1],
        "dist.*.noise_std": [0, 0.2, 0, 0.1, 0.3, 0], "rotor.omega_max": [np.inf, 700, 720,
                                                                      np.inf, 700, 690],
    })
    kernel = kernel_traces(table)
    ref = reference_traces(reference.simulate(table))
    for i in range(len(table)):
        assert_traces_close(kernel[i], ref[i], RTOL, f"mixed batch row {i}")
    # each row equals its own run alone (no cross-row leakage in the reference)
    alone = reference_traces(reference.simulate(table[3:4]))[0]
    np.testing.assert_array_equal(alone, ref[3])


# --------------------------------------------------------------------------
# the generator of SPEC §10, from its definition
# --------------------------------------------------------------------------
def test_splitmix64_finaliser_matches_the_published_sequence():
    # SplitMix64 with state 0: the first output is mix(γ) = 0xE220A8397B1DCDAF
    gamma = np.uint64(0x9E3779B97F4A7C15)
    assert int(reference.splitmix64(np.array([gamma]))[0]) == 0xE220A8397B1DCDAF
    assert int(reference.splitmix64(np.array([0], dtype=np.uint64))[0]) == 0


def test_uniform_and_normal_streams():
    # the finaliser's fixed point is 0; the +1s of SPEC §10 keep the default
    # seed's first draws ordinary (without them U(0, 0, 0) = 2⁻⁵³, a −8.5σ draw)
    first = reference.normal(0, np.arange(8), 0)
    assert (np.abs(first) < 4.0).all(), first
    assert reference.uniform(0, 0, 0)[0] > 1e-6
    k = np.arange(200_000)
    u = reference.uniform(12345, 3, k)
    assert ((u > 0) & (u < 1)).all()
    assert abs(u.mean() - 0.5) < 0.005
    g = reference.normal(12345, 3, k)
    assert abs(g.mean()) < 0.01 and abs(g.std() - 1.0) < 0.01
    # the two halves of a Box–Muller pair (streams 2i, 2i + 1) are uncorrelated
    g_odd = reference.normal(12345, 2, k)
    assert abs(np.corrcoef(g, g_odd)[0, 1]) < 0.01 and abs(g_odd.std() - 1.0) < 0.01
    # counter-based: one draw does not depend on the others
    assert reference.normal(12345, 3, 777)[0] == g[777]
    # streams and seeds differ
    assert not np.array_equal(reference.uniform(12345, 4, k[:100]), u[:100])
    assert not np.array_equal(reference.uniform(12346, 3, k[:100]), u[:100])


def test_measurement_noise_is_exactly_zero_where_its_std_is():
    table = make_table(2, {"noise.seed": 3, "noise.rate_std": [0.0, 0.1],
                           "noise.alt_std": 0.2})
    model = reference.Model.from_table(table)
    noise = reference.measurement_noise(model, np.array([4, 4]))
    rates, angles = noise[1:6:2], noise[0:6:2]
    assert (rates[:, 0] == 0.0).all() and (rates[:, 1] != 0.0).all()
    assert (angles == 0.0).all() and (noise[L.X_ZD] == 0.0).all()
    np.testing.assert_array_equal(noise[L.X_Z], 0.2 * reference.normal(3, 6, [4, 4]))
