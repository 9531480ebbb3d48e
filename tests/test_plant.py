"""Plant and rotor map: properties the physics guarantees (SPEC.md §1)."""
import numpy as np
import pytest

from quadsmc.core import layout as L
from quadsmc.core.derive import derive
from quadsmc.core.model import (
    allocate,
    attitude_rhs,
    omega_r,
    rotor_inputs,
    translational_rhs,
)
from quadsmc.scenario.params import make_table


def _accel(overrides, u1, u2=0.0, u3=0.0, u4=0.0):
    """The plant's right-hand side (core/model.py) at the initial state of a
    scenario without disturbance, as a state-derivative vector."""
    row = make_table(1, {**overrides, "dist.*.amplitude": 0.0})[0]
    c = np.empty(L.N_DERIVED)
    derive(row, c)
    y = row[L.P_INIT: L.P_INIT + L.N_PLANT]
    dy = np.zeros(L.N_PLANT)
    dy[[L.X_PHI, L.X_PHID, L.X_THETA, L.X_THETAD, L.X_PSI, L.X_PSID]] = attitude_rhs(
        y[L.X_PHID], y[L.X_THETAD], y[L.X_PSID], 0.0,
        *(c[L.D_A1 + k] for k in range(8)), u2, u3, u4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    phi, theta, psi = y[L.X_PHI], y[L.X_THETA], y[L.X_PSI]
    dy[[L.X_Z, L.X_ZD, L.X_X, L.X_XD, L.X_Y, L.X_YD]] = translational_rhs(
        y[L.X_XD], y[L.X_YD], y[L.X_ZD], np.sin(phi), np.cos(phi), np.sin(theta),
        np.cos(theta), np.sin(psi), np.cos(psi), u1 * c[L.D_INV_M], u1 * c[L.D_INV_MG],
        c[L.D_G], 0.0, 0.0, False, 0.0, 0.0, 0.0)
    return dy


def rotor_speeds_squared(u1, u2, u3, u4, k, b):
    w1, w2, w3, w4, _ = allocate(u1, u2, u3, u4, 1.0 / k, 1.0 / b, 0.0, np.inf)
    return w1, w2, w3, w4


def apply_rotors(u1, u2, u3, u4, k, b, lo, hi):
    """Commanded U → clipped squared speeds → applied U and Ωr (model.py)."""
    w1, w2, w3, w4, sat = allocate(u1, u2, u3, u4, 1.0 / k, 1.0 / b, lo, hi)
    return (*rotor_inputs(w1, w2, w3, w4, k, b), omega_r(w1, w2, w3, w4), sat)


@pytest.mark.parametrize("mass", [0.468, 0.3, 1.7, 2.345, 0.0123])
@pytest.mark.parametrize("g", [9.81, 9.80665, 1.62])
def test_hover_thrust_gives_zero_vertical_acceleration(mass, g):
    """z̈ = g (U1/(m g) − 1) with U1/(m g) = U1 · (1/(m g)): one rounding of the
    reciprocal and one of the product, so at most 2 ulp of 1 away from it."""
    dy = _accel({"vehicle.mass": mass, "vehicle.gravity": g}, mass * g)
    assert abs(dy[L.X_ZD]) <= 2 * g * 2.0 ** -52
    assert dy[L.X_XD] == 0.0 and dy[L.X_YD] == 0.0


@pytest.mark.parametrize("mass", [0.468, 0.3, 1.7])
def test_no_thrust_is_free_fall(mass):
    dy = _accel({"vehicle.mass": mass}, 0.0)
    assert dy[L.X_ZD] == -9.81
    assert np.all(dy[[L.X_PHID, L.X_THETAD, L.X_PSID, L.X_XD, L.X_YD]] == 0.0)


def test_tilted_thrust_components():
    """At roll φ the thrust has vertical part cosφ and lateral part along -y."""
    phi = 0.3
    m, g = 0.468, 9.81
    dy = _accel({"init.phi": phi}, 2.0)
    assert dy[L.X_ZD] == pytest.approx(-g + np.cos(phi) * 2.0 / m, rel=1e-14)
    assert dy[L.X_YD] == pytest.approx(-np.sin(phi) * 2.0 / m, rel=1e-14)
    assert dy[L.X_XD] == pytest.approx(0.0, abs=1e-15)


def test_rotor_map_round_trip(rng):
    k, b = 2.980e-6, 1.140e-7
    for _ in range(200):
        w = rng.uniform(1e3, 1e6, size=4)
        u = rotor_inputs(*w, k, b)
        back = rotor_speeds_squared(*u, k, b)
        np.testing.assert_allclose(back, w, rtol=1e-12)
        u2 = rotor_inputs(*back, k, b)
        np.testing.assert_allclose(u2, u, rtol=1e-12, atol=1e-12 * abs(u[0]))


def test_rotor_map_hover_and_clipping():
    k, b = 2.980e-6, 1.140e-7
    u1 = 0.468 * 9.81
    a1, a2, a3, a4, omr, sat = apply_rotors(u1, 0.0, 0.0, 0.0, k, b, 0.0, np.inf)
    assert not sat and omr == 0.0
    assert np.sqrt(u1 / (4 * k)) == pytest.approx(620.6, abs=0.1)  # SPEC §1 hover speed
    assert (a1, a2, a3, a4) == pytest.approx((u1, 0.0, 0.0, 0.0), abs=1e-15)
    # a roll torque larger than the thrust allows clips rotor 2 at zero speed
    a1, a2, a3, a4, omr, sat = apply_rotors(u1, 10.0, 0.0, 0.0, k, b, 0.0, np.inf)
    assert sat and a2 < 10.0
    # an upper limit caps the collective thrust at 4 k Ω_max²
    wmax = 500.0
    a1, *_ , sat = apply_rotors(u1, 0.0, 0.0, 0.0, k, b, 0.0, wmax ** 2)
    assert sat and a1 == pytest.approx(4 * k * wmax ** 2, rel=1e-14)
