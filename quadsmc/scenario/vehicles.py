"""Vehicle presets and the actuator headroom they leave (SPEC.md §15).

A preset fills, together, the columns of :data:`PRESET_COLUMNS` (mass,
inertia, arm, thrust and rotor-drag coefficients, rotor inertia, the
translational drag, rotor speed limits and motor time constant) of every row
whose ``vehicle.preset`` names it; a column set explicitly (``--set``, a
sweep's ``[base]`` or ``[vary]``) keeps its own value (``params.resolve``).
Each value's source is given beside it and in docs/SPEC.md §15.

The plant is the paper's "+" quadrotor (SPEC §1): rotor i at distance l from
the centre on the body axes. The Crazyflie and the Hummingbird presets keep
their published motor-to-centre distance as l; an X frame's geometry (each
rotor at 45°, torque arm l/√2 on both axes) is not modelled.
"""
from __future__ import annotations

import math

#: the preset names, in code order (vehicle.preset = 0, 1, 2)
PRESET_NAMES = ("paper", "crazyflie2", "hummingbird")

#: the columns a preset sets
PRESET_COLUMNS = (
    "vehicle.mass", "vehicle.arm_length", "vehicle.thrust_coeff", "vehicle.drag_coeff",
    "vehicle.rotor_inertia", "vehicle.ixx", "vehicle.iyy", "vehicle.izz",
    "vehicle.drag_x", "vehicle.drag_y", "vehicle.drag_z",
    "rotor.omega_min", "rotor.omega_max", "rotor.time_constant",
)

_G = 9.81


def _hover_speed(mass, k, g=_G):
    """Ω at hover, √(m g / (4 k)) [rad/s]."""
    return math.sqrt(mass * g / (4.0 * k))


def _rod_inertia(mass, radius):
    """A rotor as a uniform bar over its diameter: m (2r)²/12 [kg·m²]."""
    return mass * (2.0 * radius) ** 2 / 12.0


# Crazyflie 2.0 --------------------------------------------------------------
# J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter",
# BSc thesis, ETH Zürich, 2015: mass, the diagonal of the identified inertia,
# the thrust coefficient and the torque-to-thrust ratio, as carried by
# CrazyS (G. Silano et al., rotors_description/urdf/crazyflie2.xacro, marked
# "Forster's"), which also gives the arm, the rotor mass and radius, the
# speed limit and the motor time constant (its rise constant; the fall
# constant 0.025 s is not modelled). Translational drag: the rotor-drag and
# induced-inflow coefficients k_d = 10.2506e-7 and k_z = 7.553e-7 kg/rad that
# RotorPy (S. Folk et al., rotorpy/vehicles/crazyflie_params.py) takes from
# Förster, times the rotor-speed sum 4 Ω_hover: the drag force k Σ Ω v
# linearised at hover.
_CF_MASS, _CF_K = 0.027, 1.28192e-8
_CF_SUM = 4.0 * _hover_speed(_CF_MASS, _CF_K)
_CRAZYFLIE = {
    "vehicle.mass": _CF_MASS,
    "vehicle.arm_length": 0.046,
    "vehicle.thrust_coeff": _CF_K,
    "vehicle.drag_coeff": 5.964552e-3 * _CF_K,
    "vehicle.rotor_inertia": _rod_inertia(0.0005, 0.0225),
    "vehicle.ixx": 1.657171e-5,
    "vehicle.iyy": 1.6655602e-5,
    "vehicle.izz": 2.9261652e-5,
    "vehicle.drag_x": 10.2506e-7 * _CF_SUM,
    "vehicle.drag_y": 10.2506e-7 * _CF_SUM,
    "vehicle.drag_z": 7.553e-7 * _CF_SUM,
    "rotor.omega_min": 0.0,
    "rotor.omega_max": 2618.0,
    "rotor.time_constant": 0.0125,
}

# AscTec Hummingbird ------------------------------------------------------------
# RotorS (F. Furrer et al., "RotorS — A Modular Gazebo MAV Simulator
# Framework", Robot Operating System, Springer 2016;
# rotors_description/urdf/hummingbird.xacro, whose values are "taken from
# Novel Dynamic Inversion Architecture Design for Quadrocopter Control" by
# J. Wang et al., 2011): mass, arm, inertia, motor constant, moment constant
# 0.016 m (b = 0.016 k), speed limit 838 rad/s, rise time constant, rotor mass
# and radius. Horizontal drag: RotorS's rotor drag coefficient 8.06428e-5
# (force per rotor −k_d Ω v⊥) times 4 Ω_hover; RotorS models no vertical drag,
# so drag_z is 0.
_HB_MASS, _HB_K = 0.68, 8.54858e-6
_HB_SUM = 4.0 * _hover_speed(_HB_MASS, _HB_K)
_HUMMINGBIRD = {
    "vehicle.mass": _HB_MASS,
    "vehicle.arm_length": 0.17,
    "vehicle.thrust_coeff": _HB_K,
    "vehicle.drag_coeff": 0.016 * _HB_K,
    "vehicle.rotor_inertia": _rod_inertia(0.009, 0.1),
    "vehicle.ixx": 0.007,
    "vehicle.iyy": 0.007,
    "vehicle.izz": 0.012,
    "vehicle.drag_x": 8.06428e-5 * _HB_SUM,
    "vehicle.drag_y": 8.06428e-5 * _HB_SUM,
    "vehicle.drag_z": 0.0,
    "rotor.omega_min": 0.0,
    "rotor.omega_max": 838.0,
    "rotor.time_constant": 0.0125,
}

# the paper's vehicle (Ahmed & Chen 2018, Table 1): unbounded, ideal rotors
_PAPER = {
    "vehicle.mass": 0.468,
    "vehicle.arm_length": 0.225,
    "vehicle.thrust_coeff": 2.980e-6,
    "vehicle.drag_coeff": 1.140e-7,
    "vehicle.rotor_inertia": 3.357e-5,
    "vehicle.ixx": 4.856e-3,
    "vehicle.iyy": 4.856e-3,
    "vehicle.izz": 8.801e-3,
    "vehicle.drag_x": 0.25,
    "vehicle.drag_y": 0.25,
    "vehicle.drag_z": 0.25,
    "rotor.omega_min": 0.0,
    "rotor.omega_max": math.inf,
    "rotor.time_constant": 0.0,
}

#: preset name -> {column: value}
PRESETS = {"paper": _PAPER, "crazyflie2": _CRAZYFLIE, "hummingbird": _HUMMINGBIRD}


def preset_table():
    """(len(PRESET_NAMES), len(PRESET_COLUMNS)) array: row p is preset p's values."""
    import numpy as np
    return np.array([[PRESETS[p][c] for c in PRESET_COLUMNS] for p in PRESET_NAMES])


def _check():
    for name, values in PRESETS.items():
        if set(values) != set(PRESET_COLUMNS):  # pragma: no cover - a preset missing a column
            raise RuntimeError(f"vehicles: preset {name} sets {sorted(values)}, "
                               f"not {sorted(PRESET_COLUMNS)}")


_check()


# --------------------------------------------------------------------------
# Headroom (SPEC §15): arrays broadcast (numpy is imported where it is used,
# so that the parameter names load without it)
# --------------------------------------------------------------------------
def hover_speed(mass, gravity, thrust_coeff):
    """The rotor speed at hover, Ω_hover = √(m g / (4 k)) [rad/s] (arrays broadcast)."""
    import numpy as np
    return np.sqrt(np.asarray(mass) * gravity / (4.0 * np.asarray(thrust_coeff)))


def hover_throttle(mass, gravity, thrust_coeff, omega_max):
    """Ω_hover / Ω_max [-]: 0 with unbounded rotors, above 1 where the
    vehicle cannot hover."""
    import numpy as np
    with np.errstate(divide="ignore"):
        return hover_speed(mass, gravity, thrust_coeff) / np.asarray(omega_max, dtype=float)


def thrust_to_weight(mass, gravity, thrust_coeff, omega_max):
    """The largest thrust over the weight, 4 k Ω_max² / (m g) [-] (inf
    with unbounded rotors)."""
    import numpy as np
    w = np.asarray(omega_max, dtype=float)
    return 4.0 * np.asarray(thrust_coeff) * w * w / (np.asarray(mass) * gravity)


def holding_thrust(mass, gravity, drag_x, drag_y, drag_z, wind_x, wind_y, wind_z):
    """The thrust [N] that holds the vehicle still in a steady wind, and the
    tilt [rad] it needs: at rest the drag on the air-relative velocity is
    A (v_wind − 0), so the thrust vector must be (−Ax wx, −Ay wy, m g − Az wz)
    (SPEC §14)."""
    import numpy as np
    fx = np.asarray(drag_x) * wind_x
    fy = np.asarray(drag_y) * wind_y
    fz = np.asarray(mass) * gravity - np.asarray(drag_z) * wind_z
    horizontal = np.hypot(fx, fy)
    return np.sqrt(horizontal * horizontal + fz * fz), np.arctan2(horizontal, fz)


def plant_headroom(table, column):
    """Hover speed [rad/s], hover throttle and thrust-to-weight [-] of each
    row of a resolved parameter table (N, P) (``column`` maps a parameter
    name to its index), of the plant: m·plant.mass_scale and
    k·plant.thrust_scale, for the rotors lift the true vehicle."""
    m = table[:, column("vehicle.mass")] * table[:, column("plant.mass_scale")]
    k = table[:, column("vehicle.thrust_coeff")] * table[:, column("plant.thrust_scale")]
    g, wmax = table[:, column("vehicle.gravity")], table[:, column("rotor.omega_max")]
    return hover_speed(m, g, k), hover_throttle(m, g, k, wmax), thrust_to_weight(m, g, k, wmax)


def headroom(row, column) -> dict:
    """:func:`plant_headroom` of one row, with its preset's name."""
    speed, throttle, tw = (float(v[0]) for v in plant_headroom(row[None, :], column))
    return {"preset": PRESET_NAMES[int(row[column("vehicle.preset")])], "hover_speed": speed,
            "hover_throttle": throttle, "thrust_to_weight": tw}


def headroom_line(fig: dict) -> str:
    """One line of :func:`headroom`'s figures, for ``simulate``."""
    if math.isinf(fig["thrust_to_weight"]):
        tail = "unbounded rotors"
    else:
        tail = (f"hover throttle {fig['hover_throttle']:.3f} of rotor.omega_max, "
                f"thrust-to-weight {fig['thrust_to_weight']:.3g}")
    return f"vehicle {fig['preset']}: hover at {fig['hover_speed']:.1f} rad/s per rotor; {tail}"
