"""Wind (SPEC §14): the Dryden filters against the Dryden spectra and an
independent discretisation, the kernel's wind against the filters, the gust
against its closed form, and the wind neutral when off (bit for bit against
metrics computed on main before the wind existed).

References: the spectra of MIL-F-8785C §3.7 / MIL-HDBK-1797 (Dryden form),
written out in :func:`dryden_psd`; Van Loan (1978), "Computing integrals
involving the matrix exponential", for Φ and Q by one block exponential
(scipy.linalg.expm); the sampled spectrum by Welch's method (scipy.signal.welch).
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm, solve_continuous_lyapunov

import quadsmc
from quadsmc.core import atmosphere as A
from quadsmc.core import layout as L
from quadsmc.core import wind as W
from quadsmc.core.derive import derive
from quadsmc.scenario.params import make_table
from quadsmc.scenario.specs import column

DATA = Path(__file__).parent / "data" / "neutral_metrics.json"


# --------------------------------------------------------------------------
# the spectra
# --------------------------------------------------------------------------
def dryden_psd(kind, omega, sigma, length, speed):
    """One-sided Dryden PSD Φ(ω) [(m/s)²/(rad/s)], ∫_0^∞ Φ dω = σ²."""
    x = length * omega / speed
    if kind == "u":
        return sigma ** 2 * 2.0 * length / (math.pi * speed) / (1.0 + x * x)
    return sigma ** 2 * length / (math.pi * speed) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def aliased_psd_hz(kind, f, fs, sigma, length, speed, terms=400):
    """The one-sided PSD per Hz of the continuous process sampled at fs:
    2π Σ_k Φ(2π |f + k fs|), k = −terms .. terms (the tail left out is below
    1/(2 terms) of the sum where it matters most, at Nyquist: Φ ∝ 1/ω² there)."""
    k = np.arange(-terms, terms + 1)[:, None]
    om = 2.0 * math.pi * np.abs(f[None, :] + k * fs)
    return 2.0 * math.pi * dryden_psd(kind, om, sigma, length, speed).sum(axis=0)


def constants(over):
    row = make_table(1, over)[0]
    c = np.zeros(L.N_DERIVED)
    derive(row, c)
    return row, c


#: intensities and scales given directly: T_u = 0.5 s, T_v = 0.3 s, T_w = 0.2 s
GIVEN = {"plant.drag": "on", "wind.speed": 10.0, "wind.sigma_u": 1.3, "wind.sigma_v": 0.8,
         "wind.sigma_w": 0.5, "wind.length_u": 5.0, "wind.length_v": 3.0, "wind.length_w": 2.0,
         "noise.seed": 11}


@pytest.mark.parametrize("dt, n, nperseg", [(1e-3, 2 ** 20, 2 ** 13), (0.1, 2 ** 17, 2 ** 10)])
def test_sampled_spectrum_is_the_dryden_form(dt, n, nperseg):
    """Welch's estimate of each component, in bands, against the Dryden
    PSD aliased at the step; at dt = 0.1 s (0.2 .. 0.5 of each T) the
    aliasing is large near Nyquist and an Euler step would be 10-30 % off."""
    over = {**GIVEN, "sim.dt": dt, "sim.horizon": 10.0}
    row, c = constants(over)
    out = np.empty((n, 3))
    W.turbulence_series(c, n, out)
    fs = 1.0 / dt
    for i, kind in enumerate("uvw"):
        name = {"u": "u", "v": "v", "w": "w"}[kind]
        sigma, length = row[column(f"wind.sigma_{name}")], row[column(f"wind.length_{name}")]
        f, pxx = signal.welch(out[:, i], fs=fs, nperseg=nperseg)
        want = aliased_psd_hz("u" if kind == "u" else "v", f, fs, sigma, length, 10.0)
        n_avg = 2 * n // nperseg - 1
        edges = np.unique(np.geomspace(4, len(f) - 2, 16).astype(int))
        for a, b in zip(edges[:-1], edges[1:]):
            ratio = pxx[a:b].mean() / want[a:b].mean()
            tol = 5.0 / math.sqrt(n_avg * (b - a)) + 0.03
            assert abs(ratio - 1.0) < tol, (kind, dt, f[a], f[b], ratio, tol)
        var = out[:, i].var()
        assert abs(var / sigma ** 2 - 1.0) < 0.08, (kind, dt, var, sigma ** 2)


def van_loan(A, B, dt):
    """Φ = e^{A dt} and Q = ∫_0^dt e^{As} B Bᵀ e^{Aᵀs} ds from one exponential."""
    k = A.shape[0]
    M = np.zeros((2 * k, 2 * k))
    M[:k, :k] = -A
    M[:k, k:] = B @ B.T
    M[k:, k:] = A.T
    E = expm(M * dt)
    Phi = E[k:, k:].T
    return Phi, Phi @ E[:k, k:]


@pytest.mark.parametrize("h", [1e-7, 1e-4, 0.05, 0.7, 1.0, 1.3, 4.0])
def test_second_order_coefficients_against_van_loan(h):
    """Φ, chol Q and the stationary stds of the v/w filter (the series for
    a dt <= T, the closed forms beyond) against scipy's matrix exponential
    and Lyapunov solver, to 1e-12 relative."""
    t, sigma = 0.8, 1.7
    dt = h * t
    co = W.second_order_coefficients(sigma, t * 10.0, 10.0, dt)
    a = 1.0 / t
    A = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
    B = np.array([[0.0], [1.0]])
    Phi, Q = van_loan(A, B, dt)
    np.testing.assert_allclose(np.array(co[:4]).reshape(2, 2), Phi, rtol=1e-12, atol=1e-15)
    lq = np.array([[co[4], 0.0], [co[5], co[6]]])
    Q = 0.5 * (Q + Q.T)       # expm's own rounding leaves it asymmetric by ~1e-11 at h = 4
    np.testing.assert_allclose(lq @ lq.T, Q, rtol=1e-9 if h < 1e-3 else 1e-12,
                               atol=1e-12 * np.abs(Q).max())
    P = solve_continuous_lyapunov(A, -B @ B.T)
    np.testing.assert_allclose([co[9] ** 2, co[10] ** 2], np.diag(P), rtol=1e-12)
    assert abs(P[0, 1]) < 1e-12 * P[0, 0]
    c = np.array(co[7:9])
    assert c @ P @ c == pytest.approx(sigma ** 2, rel=1e-12)      # var y = σ²
    # one exact step keeps the stationary law: Φ P Φᵀ + Q = P
    np.testing.assert_allclose(Phi @ P @ Phi.T + lq @ lq.T, P, rtol=1e-10, atol=1e-14 * P.max())


def test_first_order_coefficients():
    phi, q, s0 = W.first_order_coefficients(1.3, 5.0, 10.0, 0.01)
    assert phi == math.exp(-0.02) and s0 == 1.3
    assert phi ** 2 * s0 ** 2 + q ** 2 == pytest.approx(1.3 ** 2, rel=1e-14)


def test_low_altitude_forms():
    """MIL-F-8785C low altitude: at 1000 ft the forms meet the medium-altitude
    isotropy (σ_u = σ_w, L_u = L_w = 1000 ft); at 20 ft, σ_w = 0.1 W20."""
    su, sv, sw, lu, lv, lw = A.low_altitude(1000 * A.FOOT, 20.0)
    assert su == sv == pytest.approx(sw, rel=1e-12) and sw == pytest.approx(2.0)
    assert lu == lv == pytest.approx(1000 * A.FOOT, rel=1e-12) and lw == 1000 * A.FOOT
    su, _, sw, lu, _, lw = A.low_altitude(20 * A.FOOT, 15.0)
    base = 0.177 + 0.000823 * 20.0
    assert sw == pytest.approx(1.5) and su == pytest.approx(1.5 / base ** 0.4)
    assert lu == pytest.approx(20.0 / base ** 1.2 * A.FOOT) and lw == pytest.approx(20 * A.FOOT)
    # the parameter table derives the same from wind.w20 and wind.altitude (= ref.alt)
    t = make_table(1, {"wind.w20": 15.0, "ref.alt": 20 * A.FOOT, "init.z": 20 * A.FOOT,
                       "plant.drag": "on", "wind.speed": 5.0})[0]
    assert t[column("wind.sigma_u")] == pytest.approx(su, rel=1e-14)
    assert t[column("wind.length_u")] == pytest.approx(lu, rel=1e-14)
    assert t[column("wind.length_w")] == pytest.approx(lw, rel=1e-14)


# --------------------------------------------------------------------------
# the kernel's wind
# --------------------------------------------------------------------------
def test_kernel_wind_is_the_filters_output_bit_for_bit():
    """The traced wind at t_n is the mean wind plus the filters' output of
    turbulence_series (the same seed and counters), rotated into the world
    frame; the blocked driver gives the same metrics."""
    over = {**GIVEN, "sim.horizon": 0.3, "wind.vertical": -0.4}
    table = make_table(1, over)
    row, c = constants(over)
    res = quadsmc.run_table(table, trace_rows=[0], every=1)
    tr = res.traces[0]
    series = np.empty((tr.shape[0], 3))
    W.turbulence_series(c, tr.shape[0], series)
    np.testing.assert_array_equal(tr[:, L.T_WIND], 10.0 + series[:, 0])
    np.testing.assert_array_equal(tr[:, L.T_WIND + 1], series[:, 1])
    np.testing.assert_array_equal(tr[:, L.T_WIND + 2], -0.4 + series[:, 2])
    np.testing.assert_array_equal(quadsmc.run_table(table).metrics, res.metrics)
    # a turned mean wind turns the turbulence with it
    d = 0.9
    tr2 = quadsmc.run_table(make_table(1, {**over, "wind.direction": d}), trace_rows=[0],
                            every=1).traces[0]
    along, across = 10.0 + series[:, 0], series[:, 1]
    np.testing.assert_allclose(tr2[:, L.T_WIND], along * math.cos(d) - across * math.sin(d),
                               rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(tr2[:, L.T_WIND + 1], along * math.sin(d) + across * math.cos(d),
                               rtol=1e-15, atol=1e-15)


def test_gust_is_a_one_cosine_pulse():
    over = {"plant.drag": "on", "sim.horizon": 1.0, "wind.gust.amplitude": 3.0,
            "wind.gust.direction": math.pi / 2, "wind.gust.vertical": -1.0,
            "wind.gust.start": 0.2, "wind.gust.length": 6.0, "wind.airspeed": 12.0}
    table = make_table(1, over)
    assert table[0, column("wind.gust.duration")] == 0.5          # length / airspeed
    tr = quadsmc.run_table(table, trace_rows=[0], every=1).traces[0]
    t = tr[:, L.T_T]
    tau = t - 0.2
    shape = np.where((tau >= 0) & (tau <= 0.5), 0.5 * (1 - np.cos(2 * np.pi * tau / 0.5)), 0.0)
    np.testing.assert_allclose(tr[:, L.T_WIND + 1], 3.0 * shape, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(tr[:, L.T_WIND + 2], -1.0 * shape, rtol=1e-13, atol=1e-13)
    assert np.abs(tr[:, L.T_WIND]).max() < 1e-15
    assert tr[:, L.T_WIND + 1].max() == pytest.approx(3.0, rel=1e-6)


def test_a_steady_wind_pushes_the_vehicle_downwind():
    """Hovering with the position loop in a steady wind along +x (no other
    disturbance): the drag Ax (v − wx)/m pushes it downwind until the PD
    loop's lean balances it, at the offset x = Ax wx / (m kp) (kp = 1/s²)."""
    ax, wx = 0.25, 2.0
    over = {"plant.drag": "on", "control.position": "on", "sim.horizon": 40.0,
            "control.switching": "tanh", "control.derivative": "model", "wind.speed": wx,
            "init.z": 10.0, "dist.*.amplitude": 0.0}
    tr = quadsmc.run_table(make_table(1, over), trace_rows=[0], every=1000).traces[0]
    x = tr[:, L.T_STATE + L.X_X]
    assert x[-1] == pytest.approx(ax * wx / 0.468, rel=1e-4)
    # upwind: the same offset the other way
    tr = quadsmc.run_table(make_table(1, {**over, "wind.direction": math.pi}), trace_rows=[0],
                           every=1000).traces[0]
    assert tr[-1, L.T_STATE + L.X_X] == pytest.approx(-ax * wx / 0.468, rel=1e-4)


# --------------------------------------------------------------------------
# neutral when off
# --------------------------------------------------------------------------
def test_metrics_bit_identical_to_main_without_wind():
    """The rows of tests/data/neutral_metrics.json (the paper scenario, six
    rows of the amplitude study, drag, the position loop, the baselines, rotor
    limits and lag, noise) give the metrics computed on main before wind and
    presets existed, bit for bit; and so they do run in one table beside a
    turbulent row (their blocks then run the wind loop)."""
    data = json.loads(DATA.read_text())
    sets = [r["set"] for r in data["rows"]]
    tables = [make_table(1, {**s, "sim.horizon": 5.0}) for s in sets]
    gusty = make_table(1, {**GIVEN, "sim.horizon": 5.0, "wind.gust.amplitude": 1.0})
    alone = quadsmc.run_table(np.concatenate(tables)).metrics
    beside = quadsmc.run_table(np.concatenate(tables + [gusty])).metrics[:-1]
    # the metrics recorded then (later ones, diverged_by and diverged_channel, are new)
    names = list(data["rows"][0]["metrics"])
    assert set(names) <= set(L.METRIC_NAMES) and len(names) >= 51
    k = [L.METRIC_NAMES.index(m) for m in names]
    for i, r in enumerate(data["rows"]):
        want = np.array([float.fromhex(r["metrics"][m]) for m in names])
        for got in (alone[i][k], beside[i][k]):
            bad = [m for m, a, b in zip(names, got, want)
                   if not (a == b or (np.isnan(a) and np.isnan(b)))]
            assert not bad, (sets[i], bad)


def test_paper_preset_is_the_paper_vehicle():
    t = make_table(1, {})[0]
    assert t[column("vehicle.mass")] == 0.468 and t[column("rotor.omega_max")] == math.inf
    assert t[column("rotor.time_constant")] == 0.0 and t[column("vehicle.drag_x")] == 0.25


def test_drag_acts_on_the_air_relative_velocity():
    """translational_rhs at hover thrust, level: the drag is −A (v − v_wind)/m
    on each axis (closed form), and zero when the vehicle moves with the air."""
    from quadsmc.core.model import translational_rhs
    g, a = 9.81, 0.25 / 0.468
    v, wind = (0.3, -0.2, 0.1), (2.0, 1.0, -0.5)
    out = translational_rhs(v[0], v[1], v[2], 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, g, 1.0, g,
                            0.0, 0.0, True, a, a, a, *wind)
    assert out[3] == pytest.approx(-a * (v[0] - wind[0]), rel=1e-15)
    assert out[5] == pytest.approx(-a * (v[1] - wind[1]), rel=1e-15)
    assert out[1] == pytest.approx(-a * (v[2] - wind[2]), abs=1e-15)
    still = translational_rhs(*wind, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, g, 1.0, g, 0.0, 0.0, True,
                              a, a, a, *wind)
    assert still[3] == still[5] == 0.0 and abs(still[1]) < 1e-15
