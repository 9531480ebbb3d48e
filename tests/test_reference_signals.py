"""Time-varying references and the tracking law (SPEC §11).

Each reference's derivatives are held to finite differences of the reference
itself; the closed loop is held to what the law predicts: on the sliding
manifold the tracking law's error goes to zero, where the regulation law
(v = x2 + d̂, no ṙ, r̈) would lag a ramp by a closed-form amount. Kernel against
the NumPy reference, signal by signal: ``test_oracle_options.py``.
"""
import subprocess
import sys

import numpy as np
import pytest

from quadsmc import ParameterError, make_table, run_table
from quadsmc import oracle as reference
from quadsmc.core import layout as L
from quadsmc.core.model import reference as kernel_reference

QUIET = {f"dist.{ch}.amplitude": 0.0 for ch in L.CHANNELS}
#: (kind, r0, A, rate, ω, start, duration) and times away from the kinks
SHAPES = {
    "ramp": ((L.RK_RAMP, 1.0, 0.0, 0.7, 0.0, 0.5, 1.0), [0.7, 1.3, 4.0]),
    "sine": ((L.RK_SINE, 0.2, 0.3, 0.0, 2.5, 0.4, 1.0), [0.0, 0.3, 1.1, 7.7]),
    "quintic": ((L.RK_QUINTIC, -0.1, 0.4, 0.0, 0.0, 1.0, 2.0), [1.01, 1.5, 2.0, 2.9]),
}
H = 1e-5


def _both(args, t):
    """(r, ṙ, r̈) from the kernel's function and from the NumPy reference's."""
    kind, r0, amp, rate, omega, t0, dur = args
    k = kernel_reference(float(kind), t, r0, amp, rate, omega, t0, 1.0 / dur)
    ch = reference.Channel(**{f: np.array([0.0]) for f in reference.Channel.__dataclass_fields__}
                           | dict(ref=np.array([r0]), ref_kind=np.array([kind]),
                                  ref_amp=np.array([amp]), ref_rate=np.array([rate]),
                                  ref_omega=np.array([omega]), ref_start=np.array([t0]),
                                  ref_duration=np.array([dur])))
    n = tuple(float(x[0]) for x in reference.reference_signal(ch, t))
    return k, n


@pytest.mark.parametrize("shape", list(SHAPES))
def test_derivatives_are_those_of_the_reference(shape):
    args, times = SHAPES[shape]
    for t in times:
        for fn in (0, 1):   # kernel, NumPy
            r, rd, rdd = _both(args, t)[fn]
            rp, rdp, _ = _both(args, t + H)[fn]
            rm, rdm, _ = _both(args, t - H)[fn]
            np.testing.assert_allclose(rd, (rp - rm) / (2 * H), rtol=1e-6, atol=1e-8,
                                       err_msg=f"{shape} r-dot at t={t}")
            np.testing.assert_allclose(rdd, (rdp - rdm) / (2 * H), rtol=1e-6, atol=1e-7,
                                       err_msg=f"{shape} r-ddot at t={t}")


def test_shapes_at_their_ends():
    """Closed forms: the step and the quintic reach r0 + A, the quintic at rest."""
    assert _both((L.RK_STEP, 1.0, 0.5, 0, 0, 2.0, 1.0), 1.999)[0] == (1.0, 0.0, 0.0)
    assert _both((L.RK_STEP, 1.0, 0.5, 0, 0, 2.0, 1.0), 2.0)[0] == (1.5, 0.0, 0.0)
    for t, r in ((0.5, -0.1), (3.0, 0.3), (9.0, 0.3)):
        assert _both(SHAPES["quintic"][0], t)[0] == pytest.approx((r, 0.0, 0.0), abs=1e-15)
    # the quintic's midpoint: half way, at its peak speed 15/8 · A / T
    r, rd, rdd = _both(SHAPES["quintic"][0], 2.0)[0]
    assert (r, rd, rdd) == pytest.approx((0.1, 15 / 8 * 0.4 / 2.0, 0.0), abs=1e-14)


def _metrics(over):
    return dict(zip(L.METRIC_NAMES, run_table(make_table(1, {**QUIET, **over})).metrics[0]))


def test_slow_sine_altitude_is_tracked():
    """No disturbance, the model derivative of d̂: a 1 m, 0.5 rad/s altitude
    sine is tracked to the chattering level (measured 8.5e-7 m RMS over the
    second half; the stated bound is 1e-5 m)."""
    m = _metrics({"ref.alt.kind": "sine", "ref.alt.amplitude": 1.0, "ref.alt.frequency": 0.5,
                  "init.z": 10.0, "control.derivative": "model"})
    assert m["diverged"] == 0.0
    assert m["rms_e_late_alt"] < 1e-5


@pytest.mark.parametrize("ch, rate, over", [
    ("alt", 0.5, {"init.z": 10.0}),
    ("roll", 0.05, {}),
])
def test_ramp_is_tracked_without_the_regulation_lag(ch, rate, over):
    """On s = 0 the tracking law has e1 → 0 for a ramp. The regulation law
    (v = x2 + d̂) would settle at x2 = rate with s = 0, i.e. a steady lag
    e1 = −sig^(p/q)(rate)/β = −rate^(5/3)/2 (0.157 m for 0.5 m/s): the
    tracking error must be far below that."""
    m = _metrics({f"ref.{ch}.kind": "ramp", f"ref.{ch}.rate": rate, **over})
    lag = rate ** (5 / 3) / 2.0
    assert m["diverged"] == 0.0
    assert m[f"rms_e_late_{ch}"] < 1e-2 * lag
    assert m[f"final_abs_e_{ch}"] < 1e-2 * lag


def test_constant_reference_ignores_the_shape_parameters():
    """ref.*.kind = constant is the paper's set-point, whatever the other
    reference parameters say (bit for bit), and a zero-amplitude sine, which
    runs the time-varying path, gives the same bits too."""
    busy = {"init.phi": 0.1, "init.theta_dot": 0.3, "init.z_dot": -0.5, "sim.horizon": 1.0}
    shape = {"ref.*.amplitude": 0.05, "ref.*.rate": 0.3, "ref.*.frequency": 2.0,
             "ref.*.start": 0.1, "ref.*.duration": 0.5}
    table = make_table(3, {**busy, **shape, "ref.*.kind": [0.0, 0.0, float(L.RK_SINE)],
                           "ref.*.amplitude": [0.05, 0.05, 0.0]})
    plain = make_table(1, busy)
    got = run_table(table).metrics
    want = run_table(plain).metrics[0]
    np.testing.assert_array_equal(got[0], want)
    np.testing.assert_array_equal(got[1], want)
    np.testing.assert_array_equal(got[2], want)


@pytest.mark.parametrize("over, name, rule", [
    ({"ref.roll.kind": "sine", "ref.roll.amplitude": 1.6}, "ref.roll", "sim.max_angle"),
    ({"ref.pitch.kind": "ramp", "ref.pitch.rate": 0.1}, "ref.pitch", "sim.max_angle"),
    ({"ref.alt.kind": "sine", "ref.alt.frequency": 3200.0}, "ref.alt.frequency", "Nyquist"),
    ({"ref.yaw.duration": 0.0}, "ref.yaw.duration", "> 0"),
    ({"ref.roll.kind": "helix"}, "ref.roll.kind", "constant"),
])
def test_references_the_vehicle_cannot_follow_are_refused(over, name, rule):
    with pytest.raises(ParameterError) as err:
        make_table(1, over)
    assert str(err.value).startswith(name + ":") and rule in str(err.value)


def test_cli_refuses_in_one_line_in_process(tmp_path, monkeypatch):
    """The fast tier's form of the next test, in this process."""
    from typer.testing import CliRunner

    from quadsmc.cli import app
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["simulate", "--set", "ref.roll.kind=step",
                                 "--set", "ref.roll.amplitude=2"], catch_exceptions=False)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "ref.roll" in lines[0] and "sim.max_angle" in lines[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_cli_refuses_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "quadsmc.cli", "simulate",
                           "--set", "ref.roll.kind=step", "--set", "ref.roll.amplitude=2"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "ref.roll" in lines[0] and "sim.max_angle" in lines[0]
    assert list(tmp_path.iterdir()) == []
