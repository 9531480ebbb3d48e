"""The one table of named parameters: names, defaults, units and rules.

Every scalar of a scenario has a stable dotted name (``dist.roll.amplitude``,
``gain.alt.L``, ``vehicle.mass``, ...) and a column in the parameter table; the
column order is fixed by :mod:`quadsmc.core.layout`. A scenario is one float64
row, N scenarios an ``(N, P)`` array; modes (switching law, derivative source)
are numbers in the row, so one compiled kernel serves every configuration.

Three columns are *derived* unless set: ``dist.<ch>.observer_frequency`` (the
observer's assumed frequency) follows ``dist.<ch>.frequency``; ``gain.<ch>.k1``
and ``gain.<ch>.k2`` follow from a double observer pole at
``-gain.<ch>.observer_pole`` (SPEC.md §3: k1 = 2λo, k2 = (λo² − ω²)/ω). They are
NaN in the raw table and filled, row by row, by :func:`resolve`.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from quadsmc.core import layout as L
from quadsmc.errors import ParameterError, shown

__all__ = [
    "ParameterError", "ParamSpec", "SPECS", "PARAM_NAMES", "N_PARAMS", "column",
    "default_row", "expand_name", "parse_value", "parse_assignment", "parse_assignments", "resolve",
    "validate_table", "make_table", "Scenario", "format_value", "DRIVERS", "check_driver",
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
                "control.every": "at most sim.horizon / sim.dt (the step count)"}


def _build_specs() -> dict[str, ParamSpec]:
    specs: dict[str, ParamSpec] = {}
    for name, (default, unit, kind, text) in {**_GLOBAL_SPECS, **_ROBUST_SPECS}.items():
        specs[name] = ParamSpec(name, default, unit, kind, text,
                                extra_rule=_EXTRA_RULES.get(name, ""), drivers=DRIVERS)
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


def default_row() -> np.ndarray:
    """The paper scenario as one raw row (derived columns NaN)."""
    return np.array([SPECS[n].default for n in PARAM_NAMES], dtype=np.float64)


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


def resolve(table: np.ndarray) -> np.ndarray:
    """Fill the derived columns of ``table`` (N, P) in place, row by row."""
    for ch_i in range(L.N_CH):
        freq = table[:, L.ch_col(ch_i, L.F_FREQ)]
        ofreq = table[:, L.ch_col(ch_i, L.F_OBS_FREQ)]
        np.copyto(ofreq, freq, where=np.isnan(ofreq))
        pole = table[:, L.ch_col(ch_i, L.F_POLE)]
        k1 = table[:, L.ch_col(ch_i, L.F_K1)]
        k2 = table[:, L.ch_col(ch_i, L.F_K2)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.copyto(k1, 2.0 * pole, where=np.isnan(k1))
            np.copyto(k2, (pole * pole - ofreq * ofreq) / ofreq, where=np.isnan(k2))
    return table


def _fail(table_rows: int, name: str, bad: np.ndarray, values: np.ndarray, rule: str):
    idx = int(np.flatnonzero(bad)[0])
    where = f" in sample {idx}" if table_rows > 1 else ""
    raise ParameterError(name, f"must be {rule}; got {format_value(SPECS[name], values[idx])}{where}")


def _fail_derived(table: np.ndarray, name: str, bad: np.ndarray, values: np.ndarray) -> None:
    """A derived column (``= source``) that breaks its rule because it
    followed its source: refused under the source's name, which the user set."""
    spec = SPECS[name]
    source = spec.derived[2:] if spec.derived.startswith("= ") else ""
    if source not in SPECS:
        return
    same = bad & (values == table[:, column(source)])
    if same.any():
        idx = int(np.flatnonzero(same)[0])
        where = f" in sample {idx}" if table.shape[0] > 1 else ""
        got = format_value(SPECS[source], values[idx])
        raise ParameterError(source, f"must be {spec.rule} while {name} follows it (set {name} "
                                     f"to run it at {got}); got {got}{where}")


def _breaks_kind(spec, v: np.ndarray) -> np.ndarray:
    """Where the column ``v`` breaks the rule of its parameter's kind."""
    if spec.kind == POS_INF:
        return ~(v > 0)
    finite = np.isfinite(v)

    def whole():
        with np.errstate(invalid="ignore"):       # inf and NaN are refused as not finite
            return np.mod(v, 1.0) == 0
    ok = {REAL: lambda: finite,
          POS: lambda: finite & (v > 0),
          NONNEG: lambda: finite & (v >= 0),
          ODD: lambda: finite & (v > 0) & (np.mod(np.where(finite, v, 1.0), 2.0) == 1.0),
          POSINT: lambda: finite & (v >= 1) & whole(),
          NATURAL: lambda: finite & (v >= 0) & whole() & (v < 2.0 ** 53),
          MODE: lambda: finite & (v >= 0) & (v < len(spec.choices or ())) & whole(),
          }.get(spec.kind, lambda: finite & (v > 0) & (v <= math.pi / 2))     # ANGLE
    return ~ok()


def validate_table(table: np.ndarray) -> None:
    """Check every rule on a resolved table; raise the first break found."""
    if table.ndim != 2 or table.shape[1] != N_PARAMS:
        raise ValueError(f"parameter table must have shape (N, {N_PARAMS}); got {table.shape}")
    from quadsmc.limits import MAX_MAGNITUDE
    n = table.shape[0]
    for i, name in enumerate(PARAM_NAMES):
        spec = SPECS[name]
        v = table[:, i]
        bad = _breaks_kind(spec, v)
        if bad.any():
            _fail_derived(table, name, bad, v)
            _fail(n, name, bad, v, spec.rule)
        big = np.isfinite(v) & (np.abs(v) > MAX_MAGNITUDE)
        if big.any():
            _fail(n, name, big, v, f"at most {MAX_MAGNITUDE:g} in magnitude (the value budget)")
    # cross-parameter rules
    from quadsmc.limits import steps as checked_steps
    horizon = table[:, column("sim.horizon")]
    steps = checked_steps(table)          # finite, 1 .. budget.MAX_STEPS
    bad = np.abs(steps - np.round(steps)) > 1e-9 * np.maximum(1.0, steps)
    if bad.any():
        _fail(n, "sim.horizon", bad, horizon, "a whole number of sim.dt steps")
    every = table[:, column("control.every")]
    bad = every > np.rint(steps)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" in sample {i}" if n > 1 else ""
        raise ParameterError("control.every", f"must be at most sim.horizon / sim.dt = "
                                              f"{int(np.rint(steps[i]))} steps (the control would "
                                              f"never be updated); got {every[i]:g}{where}")
    wmin = table[:, column("rotor.omega_min")]
    wmax = table[:, column("rotor.omega_max")]
    if (wmin > wmax).any():
        _fail(n, "rotor.omega_min", wmin > wmax, wmin, "<= rotor.omega_max")
    max_angle = table[:, column("sim.max_angle")]
    for s in ("phi", "theta"):
        v = table[:, column("init." + s)]
        bad = np.abs(v) >= max_angle
        if bad.any():
            _fail(n, "init." + s, bad, v, "inside (-sim.max_angle, sim.max_angle)")
    _check_references(table, n, max_angle)
    _check_position(table, n, max_angle)
    for ch_i, ch in enumerate(L.CHANNELS):
        p = table[:, L.ch_col(ch_i, L.F_P)]
        q = table[:, L.ch_col(ch_i, L.F_Q)]
        ratio = p / q
        bad = ~((ratio > 1.0) & (ratio < 2.0))
        if bad.any():
            _fail(n, f"gain.{ch}.p", bad, p, f"such that 1 < p/q < 2 (gain.{ch}.q = "
                  f"{format_value(SPECS[f'gain.{ch}.q'], q[np.flatnonzero(bad)[0]])})")
        w = table[:, L.ch_col(ch_i, L.F_OBS_FREQ)]
        k1 = table[:, L.ch_col(ch_i, L.F_K1)]
        k2 = table[:, L.ch_col(ch_i, L.F_K2)]
        bad = ~(k1 > 0)
        if bad.any():
            _fail(n, f"gain.{ch}.k1", bad, k1, "> 0 for A - K C to be Hurwitz")
        bad = ~(w * w + w * k2 > 0)
        if bad.any():
            _fail(n, f"gain.{ch}.k2", bad, k2,
                  "such that w_obs² + w_obs·k2 > 0 (A - K C Hurwitz)")


def reference_bound(table: np.ndarray, ch_i: int) -> np.ndarray:
    """The largest |r(t)| of channel ``ch_i``'s reference over [0, horizon],
    per row (SPEC §11; the sine's bound |r0| + |A| is reached or approached)."""
    kind, r0, amp, rate, t0 = (table[:, L.ch_col(ch_i, f)]
                               for f in (L.F_RKIND, L.F_REF, L.F_RAMP, L.F_RRATE, L.F_RT0))
    horizon = table[:, column("sim.horizon")]
    moved = np.maximum(np.abs(r0), np.abs(r0 + amp))
    ramp_end = r0 + rate * np.maximum(horizon - t0, 0.0)
    return np.select(
        [kind == L.RK_STEP, kind == L.RK_RAMP, kind == L.RK_SINE, kind == L.RK_QUINTIC],
        [moved, np.maximum(np.abs(r0), np.abs(ramp_end)), np.abs(r0) + np.abs(amp), moved],
        np.abs(r0))


def _check_references(table: np.ndarray, n: int, max_angle: np.ndarray) -> None:
    """References the vehicle cannot follow by construction (SPEC §11)."""
    dt = table[:, column("sim.dt")]
    horizon = table[:, column("sim.horizon")]
    for ch_i, ch in enumerate(L.CHANNELS):
        kind = table[:, L.ch_col(ch_i, L.F_RKIND)]
        if ch in ("roll", "pitch"):
            bound = reference_bound(table, ch_i)
            bad = ~(bound < max_angle)
            if bad.any():
                _fail(n, f"ref.{ch}", bad, table[:, L.ch_col(ch_i, L.F_REF)],
                      f"such that |r(t)| stays below sim.max_angle over the run (the {ch} "
                      f"reference reaches {np.nanmax(bound[bad]):.6g} rad)")
        sine = kind == L.RK_SINE
        w = table[:, L.ch_col(ch_i, L.F_RFREQ)]
        bad = sine & ~(w * dt < math.pi)
        if bad.any():
            _fail(n, f"ref.{ch}.frequency", bad, w, "below the Nyquist rate pi/sim.dt")
        t0 = table[:, L.ch_col(ch_i, L.F_RT0)]
        bad = sine & ~(w * np.maximum(horizon - t0, t0) <= 1e6)
        if bad.any():
            _fail(n, f"ref.{ch}.frequency", bad, w, "such that |w·(t - start)| <= 1e6 rad over the run")


def _check_position(table: np.ndarray, n: int, max_angle: np.ndarray) -> None:
    """The position loop's rules (SPEC §12)."""
    on = table[:, column("control.position")] == 1.0
    path = table[:, column("ref.path")]
    bad = (path != L.PATH_HOVER) & ~on
    if bad.any():
        _fail(n, "ref.path", bad, path, "hover unless control.position = on (the position loop flies it)")
    tilt = table[:, column("control.max_tilt")]
    bad = on & ~(tilt < max_angle)
    if bad.any():
        _fail(n, "control.max_tilt", bad, tilt, "below sim.max_angle")
    wf = table[:, column("control.filter_bandwidth")]
    bad = on & ~(wf * table[:, column("sim.dt")] < math.pi)
    if bad.any():
        _fail(n, "control.filter_bandwidth", bad, wf, "below the Nyquist rate pi/sim.dt")
    period = table[:, column("ref.path.period")]
    horizon = table[:, column("sim.horizon")]
    bad = on & ~(2.0 * math.pi * horizon / period <= 1e6)
    if bad.any():
        _fail(n, "ref.path.period", bad, period, "such that 2 pi sim.horizon / period <= 1e6 rad")
    for ch in ("roll", "pitch"):   # their references are the loop's
        for name, default in ((f"ref.{ch}", 0.0), (f"ref.{ch}.kind", 0.0)):
            v = table[:, column(name)]
            bad = on & (v != default)
            if bad.any():
                _fail(n, name, bad, v, f"{format_value(SPECS[name], default)} when control.position = on "
                                       f"(the position loop sets the {ch} reference)")


def check_driver(table: np.ndarray, driver: str) -> None:
    """Refuse a table in which some row moves a parameter that ``driver`` does
    not honour (its spec does not name it) away from its default: one
    :class:`ParameterError` naming the parameter, never a silently ignored
    value."""
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}; one of {DRIVERS}")
    for i in _UNHONOURED[driver]:
        name = PARAM_NAMES[i]
        spec = SPECS[name]
        col = table[:, i]
        if spec.derived:   # moved: not what its sources give
            ref = table.copy()
            ref[:, [j for j, nm in enumerate(PARAM_NAMES) if SPECS[nm].derived]] = np.nan
            moved = col != resolve(ref)[:, i]
        else:
            moved = col != spec.default
        if moved.any():
            idx = int(np.flatnonzero(moved)[0])
            where = f" (sample {idx})" if table.shape[0] > 1 else ""
            raise ParameterError(name, f"is not honoured by the {driver} driver; leave it at "
                                       f"its default{where}")


def make_table(n: int, overrides: Mapping[str, float | Iterable[float]] | None = None,
               base: np.ndarray | None = None) -> np.ndarray:
    """An (n, P) resolved and validated table.

    ``overrides`` maps a dotted name (or a ``*`` pattern) to a scalar or an
    array of length ``n``; ``base`` is a raw row to start from (default: the
    paper scenario).
    """
    if n <= 0:
        raise ParameterError("n", f"must be a positive whole number; got {n}")
    row = default_row() if base is None else np.asarray(base, dtype=np.float64)
    table = np.tile(row, (n, 1))
    for key, value in (overrides or {}).items():
        for name in expand_name(key):
            if isinstance(value, (str, int, float, np.number)):
                table[:, column(name)] = parse_value(name, value)
                continue
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ParameterError(name, "values must be numbers") from None
            if arr.ndim == 0 or arr.shape == (n,):
                table[:, column(name)] = arr
            else:
                raise ParameterError(name, f"needs a scalar or {n} values; got shape {arr.shape}")
    resolve(table)
    validate_table(table)
    return table


@dataclass(frozen=True)
class Scenario:
    """One scenario: the paper's defaults plus named overrides.

    Its row holds one float per named parameter (``N_PARAMS`` of them; the
    number is computed, never written down, so it cannot go stale):

    >>> s = Scenario({"dist.roll.amplitude": 2.0, "control.switching": "tanh"})
    >>> s.row.shape == (N_PARAMS,) == (len(SPECS),)
    True
    >>> s["control.switching"], s.overrides["dist.roll.amplitude"]
    (2.0, 2.0)
    """

    overrides: Mapping[str, float | str] = field(default_factory=dict)

    def __post_init__(self):
        parsed = {}
        for key, value in self.overrides.items():
            for name in expand_name(key):
                parsed[name] = parse_value(name, value)
        object.__setattr__(self, "overrides", parsed)
        object.__setattr__(self, "_row", make_table(1, parsed)[0])

    @classmethod
    def from_assignments(cls, assignments: Iterable[str]) -> Scenario:
        """From ``--set``-style strings ``"name=value"``."""
        return cls(parse_assignments(assignments))

    @property
    def row(self) -> np.ndarray:
        """The resolved, validated parameter row (a copy)."""
        return self._row.copy()

    @property
    def raw_row(self) -> np.ndarray:
        """The row before derived columns are filled (for building sweeps)."""
        row = default_row()
        for name, value in self.overrides.items():
            row[column(name)] = value
        return row

    def __getitem__(self, name: str) -> float:
        return float(self._row[column(name)])
