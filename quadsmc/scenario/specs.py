"""The one table of named parameters: names, defaults, units and rules.

Every scalar of a scenario has a stable dotted name (``dist.roll.amplitude``,
``gain.alt.L``, ``vehicle.mass``, ...) and a column in the parameter table; the
column order is fixed by :mod:`quadsmc.core.layout`. Modes (switching law,
derivative source) are numbers in the row, so one compiled kernel serves every
configuration. This module is plain Python (no numpy): ``quadsweep params``
and the parsing of ``--set`` need nothing more. The tables themselves are
:mod:`quadsmc.scenario.params`.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass

from quadsmc.core import layout as L
from quadsmc.errors import ParameterError, shown
from quadsmc.scenario.vehicles import PRESET_NAMES

__all__ = [
    "ParamSpec", "SPECS", "PARAM_NAMES", "N_PARAMS", "column", "expand_name", "parse_value",
    "parse_assignment", "parse_assignments", "format_value", "DRIVERS",
]

# kinds of rule -------------------------------------------------------------
REAL, POS, NONNEG, ODD, MODE, POS_INF, ANGLE, POSINT, NATURAL = (
    "real", "pos", "nonneg", "odd", "mode", "pos_inf", "angle", "posint", "natural")
_RULE_TEXT = {
    POSINT: "a positive whole number",
    NATURAL: "a whole number >= 0",
    REAL: "any finite number",
    POS: "> 0 and finite",
    NONNEG: ">= 0 and finite",
    ODD: "a positive odd integer",
    MODE: "one of {choices}",
    POS_INF: "> 0 (inf = no limit)",
    ANGLE: "in (0, pi/2]",
}


@dataclass(frozen=True)
class ParamSpec:
    """One named scalar: its default, unit, rule and meaning."""

    name: str
    default: float
    unit: str
    kind: str
    help: str
    choices: tuple[str, ...] = ()
    derived: str = ""   # how a NaN default is filled in, if it is derived
    extra_rule: str = ""
    #: the drivers (``DRIVERS``) that honour this parameter; a driver refuses a
    #: row that moves a parameter off its default unless it is named here
    #: (fail closed: a parameter that declares nothing runs nowhere)
    drivers: tuple[str, ...] = ()

    def __post_init__(self):
        if self.kind not in _RULE_TEXT:
            raise ValueError(f"{self.name}: unknown rule kind {self.kind!r}")
        if self.kind == MODE and not self.choices:
            raise ValueError(f"{self.name}: a mode needs its choices")
        if math.isnan(self.default) and not self.derived:
            raise ValueError(f"{self.name}: a NaN default must say how it is derived")
        if not set(self.drivers) <= set(DRIVERS):
            raise ValueError(f"{self.name}: unknown driver in {self.drivers}")

    @property
    def rule(self) -> str:
        text = _RULE_TEXT[self.kind].format(
            choices=", ".join(f"{c} ({i})" for i, c in enumerate(self.choices)))
        return text + (f"; {self.extra_rule}" if self.extra_rule else "")

    @property
    def limits(self) -> dict:
        """The rule as data: :data:`_RULE_LIMITS` of its kind, the choices and
        their codes of a mode, and ``also``: the rules that involve other
        parameters, in words (empty if none)."""
        out = dict(_RULE_LIMITS[self.kind])
        if self.kind == MODE:
            out["choices"] = list(self.choices)
            out["codes"] = {c: i for i, c in enumerate(self.choices)}
        out["also"] = self.extra_rule
        return out

    @property
    def default_value(self):
        """The default for machines: a number (a whole one as an int), a mode's
        label, the string ``"inf"`` for no limit (as result metadata stores
        it), or None when it is derived from other parameters (``derived``)."""
        if self.derived:
            return None
        if self.kind == MODE:
            return format_value(self, self.default)
        if math.isinf(self.default):
            return "inf" if self.default > 0 else "-inf"
        if float(self.default).is_integer() and self.kind in (POSINT, NATURAL, ODD):
            return int(self.default)
        return float(self.default)

    @property
    def default_text(self) -> str:
        if self.derived:
            return self.derived
        return format_value(self, self.default)


def format_value(spec: ParamSpec, value: float) -> str:
    if spec.kind == MODE and float(value).is_integer() and 0 <= value < len(spec.choices):
        return spec.choices[int(value)]
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


# the specs -----------------------------------------------------------------
#: The kernel's drivers (quadsmc.core.blocked): the lane-blocked one that sweeps
#: use, and its one-lane form that records a trajectory. Both call the same
#: equations (core/model.py), so today every parameter declares both.
DRIVERS = ("blocked", "trace")
#: units per channel of the tracked output, of its rate, and of each state (also results.py)
OUTPUT_UNIT = {"roll": "rad", "pitch": "rad", "yaw": "rad", "alt": "m"}
RATE_UNIT = {"roll": "rad/s", "pitch": "rad/s", "yaw": "rad/s", "alt": "m/s"}
_ACC_UNIT = {"roll": "rad/s^2", "pitch": "rad/s^2", "yaw": "rad/s^2", "alt": "m/s^2"}

_GLOBAL_SPECS = {
    "sim.dt": (1e-3, "s", POS, "fixed RK4 step; the control is updated once per step (ZOH)"),
    "sim.horizon": (20.0, "s", POS, "simulated time; must be a whole number of steps"),
    "sim.max_angle": (math.pi / 2, "rad", ANGLE,
                      "a sample diverges when |phi| or |theta| reaches this (Assumption 2)"),
    "sim.max_alt_error": (math.inf, "m", POS_INF,
                          "a sample diverges when |z - ref.alt| exceeds this"),
    "vehicle.gravity": (9.81, "m/s^2", POS, "gravitational acceleration g (Table 1)"),
    "vehicle.mass": (0.468, "kg", POS, "mass m (Table 1)"),
    "vehicle.arm_length": (0.225, "m", POS, "rotor arm length l (Table 1)"),
    "vehicle.thrust_coeff": (2.980e-6, "N·s^2", POS, "thrust coefficient k (Table 1)"),
    "vehicle.drag_coeff": (1.140e-7, "N·m·s^2", POS, "rotor drag coefficient b (Table 1)"),
    "vehicle.rotor_inertia": (3.357e-5, "kg·m^2", NONNEG, "rotor inertia Jr (Table 1)"),
    "vehicle.ixx": (4.856e-3, "kg·m^2", POS, "airframe inertia about x (Table 1)"),
    "vehicle.iyy": (4.856e-3, "kg·m^2", POS, "airframe inertia about y (Table 1)"),
    "vehicle.izz": (8.801e-3, "kg·m^2", POS, "airframe inertia about z (Table 1)"),
    "vehicle.drag_x": (0.25, "kg/s", NONNEG,
                       "translational drag Ax (Table 1; not in eq. 7, unused by the paper scenario)"),
    "vehicle.drag_y": (0.25, "kg/s", NONNEG, "translational drag Ay (Table 1; unused, as drag_x)"),
    "vehicle.drag_z": (0.25, "kg/s", NONNEG, "translational drag Az (Table 1; unused, as drag_x)"),
    "rotor.omega_min": (0.0, "rad/s", NONNEG,
                        "lowest rotor speed; squared speeds below it are clipped"),
    "rotor.omega_max": (math.inf, "rad/s", POS_INF,
                        "highest rotor speed (inf = no limit); applied U recomputed from clipped speeds"),
}
_ROBUST_SPECS = {
    "control.every": (1.0, "steps", POSINT,
                      "update the control every k integration steps (ZOH in between)"),
    "rotor.time_constant": (0.0, "s", NONNEG,
                            "first-order motor lag of the rotor speeds (0 = none)"),
    "plant.mass_scale": (1.0, "-", POS, "true mass / vehicle.mass (the controller keeps the nominal)"),
    "plant.ixx_scale": (1.0, "-", POS, "true Ixx / vehicle.ixx (model error)"),
    "plant.iyy_scale": (1.0, "-", POS, "true Iyy / vehicle.iyy (model error)"),
    "plant.izz_scale": (1.0, "-", POS, "true Izz / vehicle.izz (model error)"),
    "plant.thrust_scale": (1.0, "-", POS,
                           "true thrust coefficient / vehicle.thrust_coeff (model error)"),
    "plant.torque_scale": (1.0, "-", POS,
                           "true rotor drag coefficient / vehicle.drag_coeff (model error)"),
    "noise.seed": (0.0, "-", NATURAL,
                   "seed of the measurement and disturbance noise (same seed, same noise)"),
    "noise.angle_std": (0.0, "rad", NONNEG,
                        "std of the Gaussian noise on measured phi, theta, psi"),
    "noise.rate_std": (0.0, "rad/s", NONNEG,
                       "std of the Gaussian noise on measured angular rates"),
    "noise.alt_std": (0.0, "m", NONNEG, "std of the Gaussian noise on measured z"),
    "noise.vz_std": (0.0, "m/s", NONNEG, "std of the Gaussian noise on measured z_dot"),
    "metric.thrust_weight_limit": (
        4.0, "-", POS, "feasible = 1 when the applied thrust U1 never exceeds this many "
        "times the weight m g (chosen: 4, about twice the thrust-to-weight of 2 that "
        "multirotor design practice asks for; no metric but `feasible` depends on it)"),
    # the outer position loop (SPEC §12)
    "control.position_kp": (1.0, "1/s^2", NONNEG,
                            "position loop's proportional gain (chosen: a critically damped "
                            "1 rad/s outer loop, well below the attitude loop)"),
    "control.position_kd": (2.0, "1/s", NONNEG, "position loop's derivative gain (chosen: as position_kp)"),
    "control.max_tilt": (0.35, "rad", POS,
                         "largest roll or pitch the position loop commands (chosen: 20 degrees)"),
    "control.filter_bandwidth": (8.0, "rad/s", POS,
                                 "natural frequency w_f of the critically damped command filter "
                                 "that gives the roll and pitch references their rates (chosen)"),
    "ref.x": (0.0, "m", REAL, "x target of the position loop (the path's origin)"),
    "ref.y": (0.0, "m", REAL, "y target of the position loop (the path's origin)"),
    "ref.path.radius": (1.0, "m", NONNEG, "radius of the circle and helix; size of the figure-eight "
                                          "and of the waypoint square"),
    "ref.path.period": (20.0, "s", POS, "time of one lap of the path"),
    "ref.path.climb_rate": (0.1, "m/s", REAL, "climb rate of the helix (added to the altitude reference)"),
}
#: wind (SPEC §14): name -> (default, unit, kind, help, derived)
_WIND_SPECS = {
    "wind.speed": (0.0, "m/s", NONNEG, "mean horizontal wind at the vehicle (acts through the "
                   "drag on the air-relative velocity; needs plant.drag = on)", ""),
    "wind.direction": (0.0, "rad", REAL, "direction the mean wind blows toward, from +x "
                       "counter-clockwise (the turbulence's u axis)", ""),
    "wind.vertical": (0.0, "m/s", REAL, "vertical mean wind, + up", ""),
    "wind.w20": (0.0, "m/s", NONNEG, "wind speed at 20 ft that sets the Dryden intensities "
                 "(MIL-F-8785C low altitude; light 7.7, moderate 15.4, severe 23.2 m/s); "
                 "0 = no turbulence unless wind.sigma_* are given", ""),
    "wind.altitude": (math.nan, "m", REAL, "height above ground of the low-altitude turbulence "
                      "forms (10 ft .. 1000 ft while turbulence is on)", "= ref.alt"),
    "wind.sigma_u": (math.nan, "m/s", NONNEG, "turbulence intensity along the mean wind",
                     "0.1 wind.w20 / (0.177 + 0.000823 h)^0.4, h = wind.altitude in ft"),
    "wind.sigma_v": (math.nan, "m/s", NONNEG, "turbulence intensity across the mean wind",
                     "= wind.sigma_u's form"),
    "wind.sigma_w": (math.nan, "m/s", NONNEG, "vertical turbulence intensity", "0.1 wind.w20"),
    "wind.length_u": (math.nan, "m", POS, "turbulence scale length along the mean wind",
                      "h / (0.177 + 0.000823 h)^1.2 (h = wind.altitude in ft)"),
    "wind.length_v": (math.nan, "m", POS, "turbulence scale length across the mean wind",
                      "= wind.length_u's form"),
    "wind.length_w": (math.nan, "m", POS, "vertical turbulence scale length", "wind.altitude"),
    "wind.airspeed": (math.nan, "m/s", NONNEG, "speed V of the air past the vehicle in the "
                      "Dryden spectra (Taylor's frozen turbulence; > 0 while turbulence is on)",
                      "= wind.speed"),
    "wind.gust.amplitude": (0.0, "m/s", REAL, "peak of the horizontal 1-cosine gust (0 = none)", ""),
    "wind.gust.direction": (0.0, "rad", REAL, "direction the gust blows toward, from +x", ""),
    "wind.gust.vertical": (0.0, "m/s", REAL, "peak of the gust's vertical component, + up", ""),
    "wind.gust.start": (1.0, "s", NONNEG, "time the gust begins", ""),
    "wind.gust.duration": (math.nan, "s", POS, "time the gust takes to rise and fall; it must "
                           "end within the run", "wind.gust.length / wind.airspeed, or 1 s"),
    "wind.gust.length": (0.0, "m", NONNEG, "length of the gust, crossed at wind.airspeed "
                         "(0: wind.gust.duration gives it)", ""),
}
_MODE_SPECS = {
    "control.kind": (L.CONTROLLERS,
                     "controller: the paper's DO-based NTSMC, the same without observer, "
                     "a linear sliding surface with the observer, or PID"),
    "control.delay": (L.OFF_ON, "apply each control one update late (one-sample delay)"),
    "plant.drag": (L.OFF_ON, "translational drag -A·v/m with vehicle.drag_x/y/z"),
    "control.switching": (L.SWITCHING, "switching function sw(s): sign (paper), sat(s/Phi) or tanh(s/Phi)"),
    "control.position": (L.OFF_ON, "outer x-y position loop: a PD with feed-forward turns the "
                                   "path's error into roll and pitch references (SPEC §12)"),
    "ref.path": (L.PATHS, "the x-y path the position loop flies from (ref.x, ref.y): hover there, a "
                          "circle, a helix (circle plus climb), a figure-eight, or a square of "
                          "waypoints with quintic legs"),
    "vehicle.preset": (PRESET_NAMES,
                       "vehicle whose published parameters fill vehicle.*, rotor.omega_* and "
                       "rotor.time_constant unless they are set (SPEC §15)"),
    "control.derivative": (L.DERIVATIVE,
                           "source of the d-hat derivative: Levant differentiator (paper), "
                           "the exogenous model C A xi-hat, or zero"),
}
_INIT_DEFAULT = {"z": 15.0}
STATE_UNIT = {
    "phi": "rad", "phi_dot": "rad/s", "theta": "rad", "theta_dot": "rad/s",
    "psi": "rad", "psi_dot": "rad/s", "z": "m", "z_dot": "m/s",
    "x": "m", "x_dot": "m/s", "y": "m", "y_dot": "m/s",
}
_REF_DEFAULT = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "alt": 10.0}
_BAND_DEFAULT = {"roll": 1e-3, "pitch": 1e-3, "yaw": 1e-3, "alt": 1e-2}
#: linear-SMC slope: the same convergence rate as the NTSMC's beta = 2
_LSMC_DEFAULT = {"roll": 2.0, "pitch": 2.0, "yaw": 2.0, "alt": 2.0}
#: PID (kp, ki, kd, imax) from a triple closed-loop pole at -w_c of
#: s^3 + kd s^2 + kp s + ki: kp = 3 w_c^2, ki = w_c^3, kd = 3 w_c; w_c = 4 rad/s
#: for the angles and 1 rad/s for altitude (whose 5 m step would otherwise ask
#: for negative thrust)
_PID_DEFAULT = {"roll": (48.0, 64.0, 12.0, 0.1), "pitch": (48.0, 64.0, 12.0, 0.1),
                "yaw": (48.0, 64.0, 12.0, 0.1), "alt": (3.0, 1.0, 3.0, 2.0)}


def _channel_specs(ch: str) -> dict[str, ParamSpec]:
    a, r, acc = OUTPUT_UNIT[ch], RATE_UNIT[ch], _ACC_UNIT[ch]
    rows = [
        ("dist.{ch}.amplitude", 0.5, r, NONNEG, "amplitude tau of the mismatched disturbance d = tau sin(w t + phase)", "", ""),
        ("dist.{ch}.frequency", 1.0, "rad/s", NONNEG, "true frequency w of d", "",
         "> 0 unless dist.{ch}.observer_frequency is set"),
        ("dist.{ch}.phase", 0.0, "rad", REAL, "phase of d", "", ""),
        ("dist.{ch}.observer_frequency", math.nan, "rad/s", POS,
         "frequency the disturbance observer assumes (its A matrix)", "= dist.{ch}.frequency", ""),
        ("dist.{ch}.matched_amplitude", 0.0, acc, NONNEG,
         "amplitude of an optional matched disturbance on the input row (0 = off)", "", ""),
        ("dist.{ch}.matched_frequency", 1.0, "rad/s", NONNEG, "frequency of the matched disturbance", "", ""),
        ("dist.{ch}.matched_phase", 0.0, "rad", REAL, "phase of the matched disturbance", "", ""),
        ("gain.{ch}.beta", 2.0, "-", POS, "sliding-surface gain beta", "", ""),
        ("gain.{ch}.p", 5.0, "-", ODD, "sliding-surface exponent numerator p", "", "1 < p/q < 2"),
        ("gain.{ch}.q", 3.0, "-", ODD, "sliding-surface exponent denominator q", "", "1 < p/q < 2"),
        ("gain.{ch}.L", 2.0, "-", POS, "switching gain L", "", ""),
        ("gain.{ch}.observer_pole", 5.0, "1/s", POS,
         "observer double pole at -lambda_o; sets k1, k2 unless they are given", "", ""),
        ("gain.{ch}.k1", math.nan, "1/s", REAL, "observer gain k1", "2·gain.{ch}.observer_pole",
         "A - K C Hurwitz: k1 > 0"),
        ("gain.{ch}.k2", math.nan, "-", REAL, "observer gain k2",
         "(pole² - w_obs²)/w_obs", "A - K C Hurwitz: w_obs² + w_obs·k2 > 0"),
        ("gain.{ch}.lambda0", 6.0, "-", POS, "Levant differentiator gain lambda0", "", ""),
        ("gain.{ch}.lambda1", 8.0, "-", POS, "Levant differentiator gain lambda1", "", ""),
        ("gain.{ch}.boundary_layer", 0.05, a, POS, "boundary layer Phi of sat/tanh switching", "", ""),
        ("ref.{ch}", _REF_DEFAULT[ch], a, REAL, f"set-point of the {ch} channel (the base of r(t))", "",
         "roll, pitch: |r(t)| < sim.max_angle over the run" if ch in ("roll", "pitch") else ""),
        ("metric.{ch}.band", _BAND_DEFAULT[ch], a, POS,
         "settling band: settled once |e| stays below it", "", ""),
        ("dist.{ch}.amplitude2", 0.0, r, NONNEG, "amplitude of a second harmonic added to d (0 = off)", "", ""),
        ("dist.{ch}.frequency2", 3.0, "rad/s", NONNEG, "frequency of the second harmonic", "", ""),
        ("dist.{ch}.phase2", 0.0, "rad", REAL, "phase of the second harmonic", "", ""),
        ("dist.{ch}.step", 0.0, r, REAL, "size of a step added to d at step_time (0 = off)", "", ""),
        ("dist.{ch}.step_time", 5.0, "s", NONNEG, "time of the step", "", ""),
        ("dist.{ch}.noise_std", 0.0, r, NONNEG,
         "std of band-limited noise added to d (a sum of random-phase sines, seeded by noise.seed)", "", ""),
        ("dist.{ch}.noise_bandwidth", 5.0, "rad/s", POS,
         "highest frequency of the disturbance noise", "", ""),
        ("gain.{ch}.lsmc_c", _LSMC_DEFAULT[ch], "1/s", POS,
         "slope c of the linear surface s = c e1 + (x2 + d-hat) (control.kind = linear_smc)", "", ""),
        ("gain.{ch}.pid_kp", _PID_DEFAULT[ch][0], "1/s^2", NONNEG, "PID proportional gain (control.kind = pid)", "", ""),
        ("gain.{ch}.pid_ki", _PID_DEFAULT[ch][1], "1/s^3", NONNEG, "PID integral gain", "", ""),
        ("gain.{ch}.pid_kd", _PID_DEFAULT[ch][2], "1/s", NONNEG, "PID derivative (rate) gain", "", ""),
        ("gain.{ch}.pid_imax", _PID_DEFAULT[ch][3], a + "·s", POS,
         "anti-windup clamp on the integral of e", "", ""),
    ]
    rows += [
        ("ref.{ch}.amplitude", 0.0, a, REAL,
         "size A of the step, sine or quintic reference r(t) = ref.{ch} + ... (SPEC §11)", "", ""),
        ("ref.{ch}.rate", 0.0, r, REAL, "slope of the ramp reference r = ref.{ch} + rate·(t - start)", "", ""),
        ("ref.{ch}.frequency", 1.0, "rad/s", NONNEG,
         "angular frequency w of the sine reference r = ref.{ch} + A sin(w (t - start))", "",
         "w·dt < pi (below Nyquist); |w·(t - start)| <= 1e6 rad over the run"),
        ("ref.{ch}.start", 0.0, "s", NONNEG, "time the step, ramp or quintic begins (sine: its time origin)", "", ""),
        ("ref.{ch}.duration", 5.0, "s", POS, "time the quintic point-to-point move takes", "", ""),
    ]
    out = {}
    for tmpl, default, unit, kind, text, derived, extra in rows:
        name = tmpl.format(ch=ch)
        out[name] = ParamSpec(name, default, unit, kind, text,
                              derived=derived.format(ch=ch), extra_rule=extra.format(ch=ch),
                              drivers=DRIVERS)
    name = f"ref.{ch}.kind"
    out[name] = ParamSpec(name, 0.0, "-", MODE,
                          f"shape of the {ch} reference r(t): constant (ref.{ch}, the paper's), a step "
                          "of amplitude at start, a ramp of rate from start, a sine, or a quintic "
                          "point-to-point move of amplitude over duration; r, r-dot and r-ddot feed "
                          "the law (SPEC §11)", choices=L.REF_KINDS, drivers=DRIVERS)
    return out


#: rules beyond the kind, checked across columns in validate_table
_EXTRA_RULES = {"sim.horizon": "a whole number of sim.dt",
                "control.every": "at most sim.horizon / sim.dt (the step count)",
                # enforced with the position loop on (params._check_position)
                "control.max_tilt": "below sim.max_angle (with control.position = on)",
                "control.filter_bandwidth": "below the Nyquist rate pi/sim.dt (with "
                                            "control.position = on)",
                "ref.path.period": "such that 2 pi sim.horizon / period <= 1e6 rad (with "
                                   "control.position = on)"}

#: the limits of each kind of rule, for machines (``quadsweep params --json``):
#: type, bounds (``min``/``max`` inclusive, ``exclusive_min`` exclusive),
#: whether the value must be finite, whether inf is allowed (no limit)
_RULE_LIMITS: dict[str, dict[str, object]] = {
    POSINT: {"type": "integer", "min": 1, "finite": True},
    NATURAL: {"type": "integer", "min": 0, "finite": True},
    REAL: {"type": "number", "finite": True},
    POS: {"type": "number", "exclusive_min": 0, "finite": True},
    NONNEG: {"type": "number", "min": 0, "finite": True},
    ODD: {"type": "integer", "min": 1, "odd": True, "finite": True},
    MODE: {"type": "choice"},
    POS_INF: {"type": "number", "exclusive_min": 0, "finite": False, "inf_means": "no limit"},
    ANGLE: {"type": "number", "exclusive_min": 0, "max": math.pi / 2, "finite": True},
}


def _build_specs() -> dict[str, ParamSpec]:
    specs: dict[str, ParamSpec] = {}
    for name, (default, unit, kind, text) in {**_GLOBAL_SPECS, **_ROBUST_SPECS}.items():
        specs[name] = ParamSpec(name, default, unit, kind, text,
                                extra_rule=_EXTRA_RULES.get(name, ""), drivers=DRIVERS)
    for name, (default, unit, kind, text, derived) in _WIND_SPECS.items():
        specs[name] = ParamSpec(name, default, unit, kind, text, derived=derived, drivers=DRIVERS)
    for name, (choices, text) in _MODE_SPECS.items():
        specs[name] = ParamSpec(name, 0.0, "-", MODE, text, choices=choices, drivers=DRIVERS)
    for s in L.STATE_NAMES:
        name = "init." + s
        specs[name] = ParamSpec(name, _INIT_DEFAULT.get(s, 0.0), STATE_UNIT[s], REAL,
                                f"initial {s}", drivers=DRIVERS)
    for ch in L.CHANNELS:
        specs.update(_channel_specs(ch))
    missing = set(L.PARAM_NAMES) ^ set(specs)
    if missing:  # layout and specs must name the same parameters
        raise RuntimeError(f"parameter layout and specs disagree on {sorted(missing)}")
    return {name: specs[name] for name in L.PARAM_NAMES}


SPECS: dict[str, ParamSpec] = _build_specs()
PARAM_NAMES: tuple[str, ...] = L.PARAM_NAMES
N_PARAMS: int = L.N_PARAMS
_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}
#: per driver, the columns it does not honour
_UNHONOURED = {d: tuple(i for i, n in enumerate(PARAM_NAMES) if d not in SPECS[n].drivers)
               for d in DRIVERS}


def column(name: str) -> int:
    """Column index of a parameter (raises ParameterError for unknown names)."""
    try:
        return _INDEX[name]
    except KeyError:
        raise _unknown(name) from None


#: the names with * for the channel that expand to a parameter of every channel
_PATTERNS = sorted({n.replace(f".{ch}.", ".*.") if f".{ch}." in n else n[: -len(ch)] + "*"
                    for n in PARAM_NAMES for ch in L.CHANNELS
                    if f".{ch}." in n or n.endswith("." + ch)})


def _unknown(name: str) -> ParameterError:
    close = difflib.get_close_matches(name, PARAM_NAMES, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(close)}?" if close else \
        "; 'quadsweep params' lists them all"
    return ParameterError(name, f"unknown parameter{hint}")


def expand_name(pattern: str) -> list[str]:
    """A dotted name, or one with ``*`` for the channel (``gain.*.L``): the
    ``*`` is one whole part of the name, once, and every channel's name must
    be a parameter; a refusal names the pattern as given."""
    if "*" not in pattern:
        column(pattern)
        return [pattern]
    if pattern.count("*") != 1 or "*" not in pattern.split(".") or "." not in pattern:
        raise ParameterError(pattern, "unknown parameter pattern; * stands for the channel, "
                                      "one whole part of a dotted name, e.g. gain.*.L")
    names = [pattern.replace("*", ch) for ch in L.CHANNELS]
    missing = [n for n in names if n not in _INDEX]
    if missing:
        close = difflib.get_close_matches(pattern, _PATTERNS, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else \
            "; 'quadsweep params' lists the names"
        raise ParameterError(pattern, f"unknown parameter pattern: {missing[0]} is not a "
                                      f"parameter{hint}")
    return names


def names_law(value) -> bool:
    """Whether a value given to ``control.kind`` names a law of quadsmc.laws
    (its name, ``PATH.py:NAME`` or ``MODULE:NAME``: docs/laws.md) rather
    than a built-in law's label or code."""
    if not isinstance(value, str) or value.strip() in L.CONTROLLERS:
        return False
    try:
        float(value)
    except ValueError:
        return bool(value.strip())
    return False


def parse_value(name: str, text: str | float | int) -> float:
    """Turn a user value (text or number; a mode may be given by its label)."""
    spec = SPECS.get(name)
    if spec is None:
        raise _unknown(name)
    if isinstance(text, (bool, list, tuple, dict, set)):
        raise ParameterError(name, f"expected a number, got {shown(text)}")
    if spec.kind == MODE and isinstance(text, str):
        label = text.strip().lower()
        if label in spec.choices:
            return float(spec.choices.index(label))
    try:
        value = float(text)
    except (TypeError, ValueError, OverflowError):
        rule = spec.rule if spec.kind == MODE else "a number"
        raise ParameterError(name, f"cannot read {shown(text)} as {rule}") from None
    if math.isnan(value):
        raise ParameterError(name, "NaN is not a value")
    if math.isinf(value) and isinstance(text, str) and \
            text.strip().lstrip("+-").lower() not in ("inf", "infinity"):
        raise ParameterError(name, f"must be a number float64 holds (at most about 1.8e308 in "
                                   f"magnitude); got {shown(text)}")
    return value


def parse_assignment(text: str) -> tuple[list[str], float]:
    """``"name=value"`` (name may use ``*`` for the channel) → (names, value)."""
    if "=" not in text:
        raise ParameterError("--set", f"expected NAME=VALUE, e.g. gain.roll.L=3; got {shown(text)}")
    name, _, value = text.partition("=")
    name = name.strip()
    if not name:
        raise ParameterError("--set", "expected NAME=VALUE with a parameter name before the =, "
                                      f"e.g. gain.roll.L=3; got {shown(text)}")
    names = expand_name(name)
    return names, parse_value(names[0], value.strip())


def parse_assignments(texts: Iterable[str]) -> dict[str, float]:
    """Several ``"name=value"`` strings → {name: value}, patterns expanded; a
    later assignment to the same name wins."""
    over: dict[str, float] = {}
    for text in texts:
        names, value = parse_assignment(text)
        for name in names:
            over[name] = value
    return over
