"""The unit and the one-line meaning of every column a result or a
trajectory holds (parameters, metrics, recorded signals)."""
from __future__ import annotations

from quadsmc.core import layout as L
from quadsmc.scenario.specs import OUTPUT_UNIT, RATE_UNIT, SPECS, STATE_UNIT

# ---------------------------------------------------------------------------
# units
# ---------------------------------------------------------------------------
_U_UNIT = {"roll": "N·m", "pitch": "N·m", "yaw": "N·m", "alt": "N"}


_METRIC_UNIT = {
    "max_abs_e": OUTPUT_UNIT, "max_abs_e_late": OUTPUT_UNIT, "rms_e": OUTPUT_UNIT, "rms_e_late": OUTPUT_UNIT, "final_abs_e": OUTPUT_UNIT,
    "settle_time": dict.fromkeys(L.CHANNELS, "s"), "max_abs_u": _U_UNIT, "rms_u": _U_UNIT,
    "tv_u": {ch: u + "/s" for ch, u in _U_UNIT.items()}, "rms_dtilde_late": RATE_UNIT,
}


_METRIC_HELP = {
    "max_abs_e": "largest |x - ref| over the run",
    "max_abs_e_late": "largest |x - ref| over the second half",
    "rms_e": "RMS of x - ref over the run",
    "rms_e_late": "RMS of x - ref over the second half (steady state)",
    "final_abs_e": "|x - ref| at the horizon (NaN if diverged)",
    "settle_time": "time after which |x - ref| stays below metric.<ch>.band (NaN: never)",
    "max_abs_u": "largest |applied input|",
    "rms_u": "RMS of the applied input (control effort)",
    "tv_u": "total variation of the applied input per second (chattering index)",
    "rms_dtilde_late": "RMS of d - d-hat over the second half",
    "diverged": "1 if the sample diverged",
    "t_diverged": "time of divergence (NaN if it did not)",
    "diverged_by": "the divergence test that fired: 0 none, 1 non-finite state, 2 |phi| >= "
                   "sim.max_angle, 3 |theta| >= sim.max_angle, 4 |z - r_alt| > sim.max_alt_error",
    "diverged_channel": "the channel it fired on: 0 roll, 1 pitch, 2 yaw, 3 alt (NaN: did not "
                        "diverge, or a non-finite x, y or sum)",
    "sat_fraction": "fraction of control updates with a rotor clipped",
    "max_rotor_speed": "largest rotor speed commanded (after the rotor limits, before the motor lag)",
    "max_thrust_weight": "largest applied thrust over the weight, max U1/(m g)",
    "feasible": "1 if max_thrust_weight <= metric.thrust_weight_limit (a plausible vehicle)",
    "max_pos_e": "largest 3-D position error |p - p_ref| over the run",
    "rms_pos_e": "RMS 3-D position error over the run",
    "max_pos_e_late": "largest 3-D position error over the second half",
    "rms_pos_e_late": "RMS 3-D position error over the second half",
    "t_end": "last simulated time",
    "success": "not diverged and every channel settled into its band",
    "controller": "the law the sample ran: control.kind's label, or a user law's name (quadsmc.laws)",
    "t_law_nonfinite": "time of the first control update at which a user law's u was not "
                       "finite, the reason the sample diverged (NaN: never; docs/laws.md)",
    "hover_throttle": "hover rotor speed over rotor.omega_max, of the plant (0: unbounded rotors)",
    "thrust_to_weight": "full thrust 4 k omega_max^2 over the weight m g, of the plant (inf: unbounded)",
}


#: units of the metrics that have no channel
_GLOBAL_METRIC_UNIT = {"max_rotor_speed": "rad/s", "max_thrust_weight": "-", "feasible": "-",
                       "diverged_by": "-", "diverged_channel": "-",
                       "sat_fraction": "-", "max_pos_e": "m", "rms_pos_e": "m",
                       "max_pos_e_late": "m", "rms_pos_e_late": "m", "r_x": "m", "r_y": "m",
                       "wind_x": "m/s", "wind_y": "m/s", "wind_z": "m/s",
                       "hover_throttle": "-", "thrust_to_weight": "-"}


def unit_of(column: str) -> str:
    """The unit of any column quadsmc writes ("-" for dimensionless)."""
    if column in SPECS:
        return SPECS[column].unit
    if column in STATE_UNIT:
        return STATE_UNIT[column]
    if column in _GLOBAL_METRIC_UNIT:
        return _GLOBAL_METRIC_UNIT[column]
    if column in ("t", "t_diverged", "t_end", "t_law_nonfinite"):
        return "s"
    if column in ("U1",):
        return "N"
    if column in ("U2", "U3", "U4"):
        return "N·m"
    for prefix, units in (("dhat_", RATE_UNIT), ("d_", RATE_UNIT), ("s_", OUTPUT_UNIT),
                          ("r_", OUTPUT_UNIT)):
        if column.startswith(prefix) and column[len(prefix):] in units:
            return units[column[len(prefix):]]
    for m, units in _METRIC_UNIT.items():
        if column.startswith(m + "_") and column[len(m) + 1:] in units:
            return units[column[len(m) + 1:]]
    return "-"


def metric_help(column: str) -> str:
    for m, text in _METRIC_HELP.items():
        if column == m or column in (f"{m}_{ch}" for ch in L.CHANNELS):
            return text
    return ""
