"""The numba kernel against the independent NumPy reference (quadsmc.oracle).

Acceptance tests of the core: both transcribe SPEC.md §1–5, so agreement to
rounding says the kernel computes the specified closed loop.

How exact "exact" can be — measured, and the reason for each tolerance:

* Signals are compared *norm-relative over the recorded trajectory*:
  ``‖kernel − reference‖₂ ≤ rtol · ‖reference‖₂`` per signal. Pointwise
  relative errors are not meaningful for U: the law contains
  ``sig^(2−p/q)(v) = cbrt(v)`` of ``v = x2 + d̂``, whose slope is infinite at
  v = 0, so where v crosses zero a difference of one ulp in x2 or d̂ becomes a
  1e-12-relative difference in U for that one step (2.7e-12 at step 272 of the
  smooth run below, while its trajectory norm agrees to 1.3e-13).
* The paper's own configuration (``sign`` switching, Levant differentiator)
  amplifies rounding exponentially: the differentiator's ``√|r0 − f|`` near
  r0 = f, then the sign flips of chattering. Kernel and reference agree to
  1e-15 for the first ~20 steps and to 1e-10 up to step ~250; after that, sign
  decisions are made by rounding. A one-ulp change of z(0) *in the kernel
  itself* moves φ̇, θ̇, ψ̇ at t = 2 s by ~4e-3 rad/s and z by ~1e-3 m, so no
  pair of implementations that round differently can agree to 1e-5 there. The
  t = 2 s test therefore compares against that measured rounding envelope.
* The same discrete-time mechanism exists with tanh/sat switching once a channel
  reaches |v| ≲ (dt·β·q/p)^(p/q) (ZOH makes the cube-root term overshoot):
  random scenarios are run for 1 s with β ≤ 2.5, and each row's own rounding
  sensitivity is checked before the comparison, so that a failure here means a
  kernel mistake, not chaos.
"""
import numpy as np
import pytest
from conftest import SESSION_PATHS

from quadsmc import oracle as reference
from quadsmc.core import layout as L
from quadsmc.scenario.params import make_table
from quadsmc.scenario.specs import column

SMOOTH = {"control.switching": L.SW_TANH, "control.derivative": L.DER_MODEL}
#: A state away from hover and every channel excited, so that one step
#: exercises every term (gyroscopic Ωr terms need nonzero rates).
BUSY_START = {
    "init.phi": 0.12, "init.phi_dot": -0.3, "init.theta": -0.07,
    "init.theta_dot": 0.4, "init.psi": 0.2, "init.psi_dot": 0.25,
    "init.z": 13.0, "init.z_dot": -0.5, "init.x": 0.3, "init.x_dot": 0.1,
    "init.y": -0.2, "init.y_dot": 0.05,
    "dist.*.phase": 0.7, "dist.roll.matched_amplitude": 0.4,
    "dist.alt.matched_amplitude": 0.3, "dist.pitch.observer_frequency": 1.3,
}
RTOL = 1e-12


# --------------------------------------------------------------------------
# fixtures and helpers
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run_kernel():
    """``run(table, every) -> traces (N, R, N_TRACE)``, every row traced, on
    the session's one specialisation (conftest.SESSION_PATHS).

    The first call compiles (or loads from numba's cache) once per session.
    """
    from quadsmc.core.blocked import run_traced

    def run(table, every=1):
        n = table.shape[0]
        n_steps = int(round(table[0, column("sim.horizon")] / table[0, column("sim.dt")]))
        n_rec = n_steps // every + 1
        traces = np.zeros((n, n_rec, L.N_TRACE))
        n_records = np.zeros(n, dtype=np.int64)
        metrics = np.zeros((n, L.N_METRICS))
        run_traced(table, every, traces, n_records, metrics, paths=SESSION_PATHS)
        assert (n_records == n_rec).all(), n_records
        assert (metrics[:, L.M_DIVERGED] == 0).all(), "a test scenario diverged"
        return traces

    run(make_table(1, {"sim.horizon": 1e-3}))   # compile outside the timed tests
    return run


def reference_traces(out):
    """The reference's output in the kernel's trace layout, (N, R, N_TRACE)."""
    n, r = out["state"].shape[:2]
    tr = np.full((n, r, L.N_TRACE), np.nan)   # a column left unset fails the comparison
    tr[:, :, L.T_T] = out["t"]
    tr[:, :, L.T_STATE:L.T_STATE + L.N_PLANT] = out["state"][:, :, :L.N_PLANT]
    tr[:, :, L.T_U:L.T_U + 4] = out["U"]
    tr[:, :, L.T_D:L.T_D + L.N_CH] = out["d"]
    tr[:, :, L.T_DHAT:L.T_DHAT + L.N_CH] = out["dhat"]
    tr[:, :, L.T_S:L.T_S + L.N_CH] = out["s"]
    tr[:, :, L.T_REF:L.T_REF + L.N_CH] = out["r"]
    tr[:, :, L.T_PREF:L.T_PREF + 2] = out["pref"]
    tr[:, :, L.T_WIND:L.T_WIND + 3] = out["wind"]
    return tr


def signal_errors(actual, expected):
    """Norm-relative error per signal, (..., N_TRACE), over the record axis -2."""
    err = np.linalg.norm(actual - expected, axis=-2)
    scale = np.linalg.norm(expected, axis=-2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(err == 0.0, 0.0, err / scale)


def assert_traces_close(kernel, ref, rtol, label, dt=1e-3):
    """Every signal of ``kernel`` (R, N_TRACE) within ``rtol`` of ``ref``.

    The message names the signal and the step where it departs the most.
    """
    rel = signal_errors(kernel, ref)
    bad = np.flatnonzero(~(rel <= rtol))
    if bad.size:
        lines = []
        for k in bad:
            n = int(np.argmax(np.abs(kernel[:, k] - ref[:, k])))
            lines.append(
                f"  {L.TRACE_NAMES[k]}: ‖Δ‖/‖ref‖ = {rel[k]:.2e} > {rtol:.0e}; "
                f"largest at step {n} (t = {n * dt:g} s): kernel {kernel[n, k]!r}, "
                f"reference {ref[n, k]!r}")
        pytest.fail(f"{label}: kernel and reference disagree\n" + "\n".join(lines))


def nudge_initial_state(table, ulps=1):
    """The same table with every nonzero initial angle, rate and z moved by
    ``ulps`` units in the last place: a probe of rounding sensitivity."""
    out = table.copy()
    for name in ("phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot", "z"):
        c = column("init." + name)
        out[:, c] = out[:, c] + ulps * np.spacing(out[:, c])
    return out


# --------------------------------------------------------------------------
# one step, and 2,000 steps of the smooth configuration
# --------------------------------------------------------------------------
@pytest.mark.parametrize("config", [
    pytest.param(SMOOTH, id="tanh-model"),
    pytest.param({}, id="paper-sign-levant"),
    pytest.param({"control.switching": L.SW_SAT, "control.derivative": L.DER_ZERO,
                  "rotor.omega_min": 580.0, "rotor.omega_max": 700.0,   # clips at the low end
                  "gain.*.p": 7, "gain.*.q": 5}, id="sat-zero-clipped"),
])
def test_one_step(run_kernel, config):
    table = make_table(1, {**BUSY_START, **config, "sim.horizon": 1e-3})
    kernel = run_kernel(table)[0]
    out = reference.simulate(table)
    assert out["state"].shape == (1, 2, L.N_STATE)
    assert_traces_close(kernel, reference_traces(out)[0], RTOL, f"one step, {config}")


#: the 2 s scenarios of the tests below, by name: their tables
TWO_SECONDS = {
    "smooth": make_table(1, {**SMOOTH, "sim.horizon": 2.0}),
    "sign-model": make_table(1, {"sim.horizon": 2.0, "control.derivative": "model"}),
    # the paper defaults from z(0) = 15 m and 32 neighbours at most 16 ulp away
    "paper-ulps": make_table(33, {"sim.horizon": 2.0, "init.z": 15.0 + np.array(
        [0] + [k for k in range(-16, 17) if k]) * np.spacing(15.0)}),
}


@pytest.fixture(scope="module")
def two_seconds(run_kernel):
    """name -> (kernel traces (N, 2001, N_TRACE), reference output) of each
    :data:`TWO_SECONDS` table, for the slow tier's 2 s tests below (2000
    reference steps, about 8 s; their fast forms are the shorter agreements:
    test_random_smooth_batch, 1 s at RTOL, and test_paper_defaults_before_chattering). Each implementation runs the 35 rows as one
    table: the reference's cost is per step (2000 of them), nearly whatever
    the row count, and a row's numbers do not depend on the rows beside it
    (test_batch.py for the kernel, test_per_row_options_in_one_batch for the
    reference)."""
    table = np.concatenate(list(TWO_SECONDS.values()))
    kernel = run_kernel(table)
    out = reference.simulate(table)
    got, a = {}, 0
    for name, t in TWO_SECONDS.items():
        rows = slice(a, a + len(t))
        got[name] = kernel[rows], {k: (v if k == "t" else v[rows]) for k, v in out.items()}
        a += len(t)
    return got


@pytest.fixture(scope="module")
def smooth_2000(two_seconds):
    kernel, out = two_seconds["smooth"]
    return kernel[0], out


@pytest.mark.slow
def test_smooth_2000_steps(smooth_2000):
    kernel, out = smooth_2000
    assert kernel.shape[0] == 2001
    assert_traces_close(kernel, reference_traces(out)[0], RTOL, "tanh/model, 2000 steps")


@pytest.mark.slow
def test_smooth_final_state_is_the_last_record(smooth_2000):
    _, out = smooth_2000
    np.testing.assert_array_equal(out["final_state"][0], out["state"][0, -1])


def test_record_every_and_explicit_step_count(run_kernel):
    # 50 steps every 7: records at n = 0, 7, ..., 49 (R = 8), t computed as n·dt
    table = make_table(1, {**SMOOTH, **BUSY_START, "sim.horizon": 0.05})
    kernel = run_kernel(table, every=7)[0]
    out = reference.simulate(table, record_every=7)
    np.testing.assert_array_equal(out["t"], np.arange(0, 50, 7) * 1e-3)
    assert_traces_close(kernel, reference_traces(out)[0], RTOL, "every 7 steps")
    # n_steps overrides the horizon; the final state is after the last step
    short = reference.simulate(table, record_every=7, n_steps=21)
    np.testing.assert_array_equal(short["t"], out["t"][:4])
    np.testing.assert_array_equal(short["state"][0, -1], out["state"][0, 3])


def test_reference_refuses_rows_with_different_steps():
    table = make_table(2, {"sim.dt": [1e-3, 2e-3], "sim.horizon": 0.01})
    with pytest.raises(ValueError, match="sim.dt"):
        reference.simulate(table)


# --------------------------------------------------------------------------
# the paper's defaults: sign switching and Levant's differentiator
# --------------------------------------------------------------------------
def test_paper_defaults_before_chattering(run_kernel):
    """Over the first 0.15 s (150 steps) the sign/Levant paths agree to 1e-10.

    Not 1e-12: the differentiator's √|r0 − f| amplifies rounding about ×10
    every 25 steps (measured 5.6e-13 over 100 steps, 2.1e-11 over 150, 4.6e-11
    over 200); chattering, from step ~280, then makes it O(1).
    """
    table = make_table(1, {"sim.horizon": 0.15})
    kernel = run_kernel(table)[0]
    out = reference.simulate(table)
    assert_traces_close(kernel, reference_traces(out)[0], 1e-10, "paper defaults, 150 steps")


@pytest.mark.slow
def test_sign_switching_at_2s_agrees_to_1e5(two_seconds):
    """The paper's sign switching (with the model derivative of d̂): every
    plant state at t = 2 s agrees to 1e-5.

    With Levant's differentiator instead, no two implementations that round
    differently can agree this well: one ulp of z(0) in the kernel alone moves
    φ̇ by 3.5e-4 rad/s and z by 3.9e-5 m at t = 2 s (the differentiator's
    discrete sliding amplifies rounding), so that case is held to the kernel's
    own rounding envelope below. Sign switching itself is not the amplifier:
    with the model derivative the same one-ulp change moves nothing above 1e-13.
    """
    kernel, out = two_seconds["sign-model"]
    kernel, ref = kernel[0], reference_traces(out)[0]
    cols = [L.T_STATE + k for k in range(L.N_PLANT)]
    np.testing.assert_allclose(kernel[-1, cols], ref[-1, cols], rtol=0, atol=1e-5,
                               err_msg="plant state at t = 2 s")


@pytest.mark.slow
def test_paper_defaults_at_2s_within_rounding_envelope(two_seconds):
    """At t = 2 s every plant state agrees within the kernel's own rounding
    envelope: 33 runs whose z(0) differ by at most 16 ulp (2.8e-14 m).

    Per state i and ensemble row k, ``|ref_k,i − kernel_k,i| ≤ 3·range_i``
    where range_i is the spread of the kernel's 33 values (measured: the
    largest ratio is ≈ 1.2), and never more than 1e-2 in absolute terms
    (5·L·dt, the chattering amplitude of a rate). An absolute 1e-5 is out of
    reach: the envelope itself is ~4e-3 rad/s on the rates and ~1e-3 m on z.
    """
    kernel, out = two_seconds["paper-ulps"]
    assert len(kernel) == 33 and len(np.unique(TWO_SECONDS["paper-ulps"][:, column("init.z")])) == 33
    kernel = kernel[:, -1, L.T_STATE:L.T_STATE + L.N_PLANT]
    assert out["t"][0] == 0.0 and out["t"][-1] == 2.0
    ref = out["final_state"][:, :L.N_PLANT]
    envelope = kernel.max(axis=0) - kernel.min(axis=0)
    dev = np.abs(ref - kernel).max(axis=0)
    bound = np.minimum(3.0 * envelope, 1e-2)
    report = "\n".join(
        f"  {name:9s} |Δ| = {dev[i]:.2e}  envelope {envelope[i]:.2e}  bound {bound[i]:.2e}"
        for i, name in enumerate(L.STATE_NAMES))
    assert (dev <= bound).all(), f"plant state at t = 2 s outside the rounding envelope:\n{report}"


# --------------------------------------------------------------------------
# random smooth scenarios, one batch
# --------------------------------------------------------------------------
def random_smooth_table(seed, n=8, horizon=1.0):
    """Varied vehicles, disturbances (amplitude, frequency, phase, observer
    frequency mismatch, matched terms), gains (β, L, p/q including the pow
    path, observer pole, boundary layer), initial states, set-points, rotor
    limits, with tanh or sat switching and the model or zero derivative."""
    rng = np.random.default_rng(seed)

    def u(lo, hi):
        return rng.uniform(lo, hi, n)

    pq = np.array([(5, 3), (7, 5), (9, 7), (11, 7)])[rng.integers(0, 4, n)]
    over = {
        "sim.horizon": horizon,
        "control.switching": rng.choice([L.SW_SAT, L.SW_TANH], n),
        "control.derivative": rng.choice([L.DER_MODEL, L.DER_ZERO], n),
        "vehicle.mass": u(0.4, 0.55), "vehicle.ixx": u(4e-3, 6e-3),
        "vehicle.iyy": u(4e-3, 6e-3), "vehicle.izz": u(7e-3, 1e-2),
        "vehicle.rotor_inertia": u(2e-5, 5e-5),
        "rotor.omega_min": rng.choice([0.0, 450.0], n),
        "rotor.omega_max": rng.choice([np.inf, 760.0], n),
        "init.phi": u(-0.2, 0.2), "init.theta": u(-0.2, 0.2), "init.psi": u(-0.3, 0.3),
        "init.phi_dot": u(-0.5, 0.5), "init.theta_dot": u(-0.5, 0.5),
        "init.psi_dot": u(-0.5, 0.5), "init.z": u(5, 15), "init.z_dot": u(-1, 1),
    }
    for ch in L.CHANNELS:
        over.update({
            f"dist.{ch}.amplitude": u(0.2, 1.5), f"dist.{ch}.frequency": u(0.3, 3),
            f"dist.{ch}.phase": u(-np.pi, np.pi),
            f"dist.{ch}.observer_frequency": u(0.3, 3),
            f"dist.{ch}.matched_amplitude": u(0, 1) * (rng.random(n) < 0.5),
            f"dist.{ch}.matched_frequency": u(0.5, 5), f"dist.{ch}.matched_phase": u(-np.pi, np.pi),
            f"gain.{ch}.beta": u(1, 2.5), f"gain.{ch}.L": u(1, 3),
            f"gain.{ch}.observer_pole": u(3, 10),
            f"gain.{ch}.p": pq[:, 0].astype(float), f"gain.{ch}.q": pq[:, 1].astype(float),
            f"gain.{ch}.boundary_layer": u(0.05, 0.2),
            f"ref.{ch}": u(8, 12) if ch == "alt" else u(-0.1, 0.1),
        })
    return make_table(n, over)


def test_random_smooth_batch(run_kernel):
    table = random_smooth_table(seed=20181031)
    kernel = run_kernel(table)
    # two rows spend ~12 % of their steps with a rotor clipped
    # precondition: every row is well conditioned. The kernel's own answer must
    # move by well under RTOL when its initial state moves by one ulp (the
    # reference's deviation has been measured at up to ~2x this sensitivity).
    sensitivity = signal_errors(run_kernel(nudge_initial_state(table)), kernel).max(axis=1)
    assert (sensitivity < RTOL / 2).all(), (
        f"rows {np.flatnonzero(sensitivity >= RTOL / 2)} amplify rounding "
        f"({sensitivity.max():.1e}); shorten the horizon or lower β")
    ref = reference_traces(reference.simulate(table))
    for i in range(len(table)):
        assert_traces_close(kernel[i], ref[i], RTOL, f"random scenario row {i}")


def test_reference_refuses_what_it_does_not_model():
    """Every column is read or inert today; a column the reference ignored
    would have to hold its default (the guard for columns added later)."""
    table = make_table(1, {"sim.horizon": 0.01, "plant.mass_scale": 1.1})
    read = set()
    reference.Model.from_table(table, read)
    assert "plant.mass_scale" in read
    with pytest.raises(ValueError, match="plant.mass_scale.*does not model"):
        reference._check_modelled(table, read - {"plant.mass_scale"})
    reference._check_modelled(make_table(1, {"plant.mass_scale": 1.0}),
                              read - {"plant.mass_scale"})
