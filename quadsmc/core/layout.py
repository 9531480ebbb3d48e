"""Where everything lives: the augmented state, the parameter row, the derived
constants, the metric row and the trace signals.

Every index used by a kernel comes from this module, and
every index here comes from a declarative table: a tuple of names, or of
``(name, width)`` fields, whose running offsets :func:`declare` turns into the
module's constants. No count is written by hand; a table and the names unpacked
from it that disagree fail at import. The module holds plain Python ints and
tuples only, so numba freezes them as compile-time constants.

Channel order everywhere is ``roll, pitch, yaw, alt`` (j = 0..3). Channel j's
plant output is state ``2j`` and its rate ``2j + 1`` (SPEC.md §1).
"""

CHANNELS = ("roll", "pitch", "yaw", "alt")
N_CH = len(CHANNELS)


def declare(prefix, fields, start=0, scope=None):
    """Give each field of ``fields`` — a name (width 1) or ``(name, width)`` —
    a constant ``prefix + name`` holding its first index, counted from
    ``start``, in the module dict ``scope`` (default: this module's); return
    the index after the last field."""
    k = start
    scope = globals() if scope is None else scope
    for f in fields:
        name, width = (f, 1) if isinstance(f, str) else f
        if prefix + name in scope:
            raise RuntimeError(f"layout: {prefix + name} declared twice")
        scope[prefix + name] = k
        k += width
    return k


# --------------------------------------------------------------------------
# Augmented state (SPEC.md §1, §3, §4): 12 plant + 8 observer + 8 differentiator
# --------------------------------------------------------------------------
STATE_NAMES = (
    "phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot",
    "z", "z_dot", "x", "x_dot", "y", "y_dot",
)
N_PLANT = declare("X_", ("PHI", "PHID", "THETA", "THETAD", "PSI", "PSID",
                          "Z", "ZD", "X", "XD", "Y", "YD"))
# observer z0, z1 of channel j at OBS + 2j, OBS + 2j + 1; differentiator r0, r1 at DIF + 2j (+1)
N_STATE = declare("", (("OBS", 2 * N_CH), ("DIF", 2 * N_CH)), N_PLANT)
N_OBS = N_DIF = 2 * N_CH

# --------------------------------------------------------------------------
# Modes: numbers in the parameter row, so one compiled kernel serves all.
# --------------------------------------------------------------------------
SWITCHING = ("sign", "sat", "tanh")
declare("SW_", tuple(s.upper() for s in SWITCHING))   # SW_SIGN, SW_SAT, SW_TANH
DERIVATIVE = ("levant", "model", "zero")
declare("DER_", tuple(s.upper() for s in DERIVATIVE))   # DER_LEVANT, DER_MODEL, DER_ZERO
#: controller.kind: the paper's DO-based NTSMC; the same without its observer
#: (d̂ = 0, dd̂/dt = 0); a linear sliding surface s = c e1 + (x2 + d̂) with the
#: same observer; a PID per channel with anti-windup.
CONTROLLERS = ("do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid")
#: ref.<ch>.kind: the shape of a channel's reference r(t) (SPEC §11)
REF_KINDS = ("constant", "step", "ramp", "sine", "quintic")
declare("RK_", tuple(s.upper() for s in REF_KINDS))   # RK_CONSTANT, ..., RK_QUINTIC
#: ref.path: the x–y path the position loop flies (SPEC §12)
PATHS = ("hover", "circle", "helix", "figure8", "waypoints")
declare("PATH_", tuple(s.upper() for s in PATHS))     # PATH_HOVER, ..., PATH_WAYPOINTS
declare("K_", ("DO_NTSMC", "NTSMC_NO_DO", "LINEAR_SMC", "PID"))
OFF_ON = ("off", "on")
#: components of the band-limited disturbance noise (sum of random-phase sines)
N_NOISE_TONES = 8
#: coefficients of the Dryden u filter (φ, q, s0) and of each v, w filter
#: (Φ 4, chol Q 3, output 2, stationary stds 2): core/wind.py
N_TURB_U = 3
N_TURB_VW = 11

# --------------------------------------------------------------------------
# Parameter row. Global names first, then one block of CH_FIELDS per channel.
# params.py attaches defaults, units, rules and drivers to these names.
# --------------------------------------------------------------------------
_GLOBAL_FIELDS = (
    ("sim.dt", "DT"), ("sim.horizon", "HORIZON"), ("sim.max_angle", "MAX_ANGLE"),
    ("sim.max_alt_error", "MAX_ALT_ERR"),
    ("vehicle.gravity", "G"), ("vehicle.mass", "MASS"), ("vehicle.arm_length", "ARM"),
    ("vehicle.thrust_coeff", "KT"), ("vehicle.drag_coeff", "KD"),
    ("vehicle.rotor_inertia", "JR"),
    ("vehicle.ixx", "IXX"), ("vehicle.iyy", "IYY"), ("vehicle.izz", "IZZ"),
    ("vehicle.drag_x", "AX"), ("vehicle.drag_y", "AY"), ("vehicle.drag_z", "AZ"),
    ("rotor.omega_min", "WMIN"), ("rotor.omega_max", "WMAX"),
    ("control.switching", "SWITCHING"), ("control.derivative", "DERIVATIVE"),
) + tuple(("init." + s, "INIT_" + s.upper()) for s in STATE_NAMES) + (
    # robustness extensions (neutral by default: the paper scenario; SPEC §10)
    ("control.kind", "KIND"), ("control.every", "EVERY"), ("control.delay", "DELAY"),
    ("rotor.time_constant", "TAU_M"), ("plant.drag", "DRAG"),
    ("plant.mass_scale", "MASS_SCALE"), ("plant.ixx_scale", "IXX_SCALE"),
    ("plant.iyy_scale", "IYY_SCALE"), ("plant.izz_scale", "IZZ_SCALE"),
    ("plant.thrust_scale", "KT_SCALE"), ("plant.torque_scale", "KD_SCALE"),
    ("noise.seed", "NOISE_SEED"), ("noise.angle_std", "NOISE_ANGLE"),
    ("noise.rate_std", "NOISE_RATE"), ("noise.alt_std", "NOISE_ALT"),
    ("noise.vz_std", "NOISE_VZ"),
    ("metric.thrust_weight_limit", "TW_LIMIT"),
    # the outer position loop and its paths (SPEC §12)
    ("control.position", "POSITION"), ("control.position_kp", "POS_KP"),
    ("control.position_kd", "POS_KD"), ("control.max_tilt", "MAX_TILT"),
    ("control.filter_bandwidth", "FILTER_BW"),
    ("ref.x", "REF_X"), ("ref.y", "REF_Y"), ("ref.path", "PATH"),
    ("ref.path.radius", "PATH_R"), ("ref.path.period", "PATH_T"),
    ("ref.path.climb_rate", "PATH_CLIMB"),
    # the vehicle preset (Python-side: it fills vehicle.*, rotor.* of its row)
    ("vehicle.preset", "PRESET"),
    # wind (SPEC §14): mean, Dryden turbulence, 1-cosine gust
    ("wind.speed", "WIND_SPEED"), ("wind.direction", "WIND_DIR"), ("wind.vertical", "WIND_W"),
    ("wind.w20", "WIND_W20"), ("wind.altitude", "WIND_ALT"),
    ("wind.sigma_u", "WIND_SIG_U"), ("wind.sigma_v", "WIND_SIG_V"), ("wind.sigma_w", "WIND_SIG_W"),
    ("wind.length_u", "WIND_LEN_U"), ("wind.length_v", "WIND_LEN_V"),
    ("wind.length_w", "WIND_LEN_W"), ("wind.airspeed", "WIND_AIRSPEED"),
    ("wind.gust.amplitude", "GUST_AMP"), ("wind.gust.direction", "GUST_DIR"),
    ("wind.gust.vertical", "GUST_W"), ("wind.gust.start", "GUST_T0"),
    ("wind.gust.duration", "GUST_DUR"), ("wind.gust.length", "GUST_LEN"),
)
GLOBAL_PARAMS = tuple(name for name, _ in _GLOBAL_FIELDS)
P_CH = declare("P_", tuple(key for _, key in _GLOBAL_FIELDS))   # first per-channel column
P_INIT = GLOBAL_PARAMS.index("init.phi")   # init.<state k> at P_INIT + k

_CH_FIELDS = (
    ("dist.{ch}.amplitude", "AMP"), ("dist.{ch}.frequency", "FREQ"),
    ("dist.{ch}.phase", "PHASE"), ("dist.{ch}.observer_frequency", "OBS_FREQ"),
    ("dist.{ch}.matched_amplitude", "MAMP"), ("dist.{ch}.matched_frequency", "MFREQ"),
    ("dist.{ch}.matched_phase", "MPHASE"),
    ("gain.{ch}.beta", "BETA"), ("gain.{ch}.p", "P"), ("gain.{ch}.q", "Q"),
    ("gain.{ch}.L", "L"), ("gain.{ch}.observer_pole", "POLE"), ("gain.{ch}.k1", "K1"),
    ("gain.{ch}.k2", "K2"), ("gain.{ch}.lambda0", "LAM0"), ("gain.{ch}.lambda1", "LAM1"),
    ("gain.{ch}.boundary_layer", "BL"),
    ("ref.{ch}", "REF"), ("metric.{ch}.band", "BAND"),
    ("dist.{ch}.amplitude2", "AMP2"), ("dist.{ch}.frequency2", "FREQ2"),
    ("dist.{ch}.phase2", "PHASE2"), ("dist.{ch}.step", "STEP"),
    ("dist.{ch}.step_time", "STEP_T"),
    ("dist.{ch}.noise_std", "NOISE_STD"), ("dist.{ch}.noise_bandwidth", "NOISE_BW"),
    ("gain.{ch}.lsmc_c", "LSMC_C"), ("gain.{ch}.pid_kp", "PID_KP"),
    ("gain.{ch}.pid_ki", "PID_KI"), ("gain.{ch}.pid_kd", "PID_KD"),
    ("gain.{ch}.pid_imax", "PID_IMAX"),
    ("ref.{ch}.kind", "RKIND"), ("ref.{ch}.amplitude", "RAMP"), ("ref.{ch}.rate", "RRATE"),
    ("ref.{ch}.frequency", "RFREQ"), ("ref.{ch}.start", "RT0"), ("ref.{ch}.duration", "RDUR"),
)
CH_FIELDS = tuple(name for name, _ in _CH_FIELDS)
P_CH_STRIDE = declare("F_", tuple(key for _, key in _CH_FIELDS))  # columns per channel

PARAM_NAMES = GLOBAL_PARAMS + tuple(
    f.format(ch=ch) for ch in CHANNELS for f in CH_FIELDS
)
N_PARAMS = len(PARAM_NAMES)


def ch_col(j, field):
    """Column of per-channel ``field`` (an ``F_*`` constant) for channel ``j``."""
    return P_CH + j * P_CH_STRIDE + field


# --------------------------------------------------------------------------
# Derived constants, computed once per sample from its row (core/derive.py).
# --------------------------------------------------------------------------
D_CH = declare("D_", (
    "DT", "NSTEPS", "MAX_ANGLE", "MAX_ALT_ERR", "SWITCHING", "DERIVATIVE", "G",
    # plant-side constants (SPEC §1): m, a1..a5, b1..b3, and reciprocals
    "M", "A1", "A2", "A3", "A4", "A5", "B1", "B2", "B3", "INV_M", "INV_MG",
    # controller-side (nominal) constants; equal to the plant's until model error
    "CM", "CA1", "CA2", "CA3", "CA4", "CA5", "CB1", "CB2", "CB3",
    ("INV_CB", 3), "INV_CM", "INV_KT", "INV_KD",
    "KT", "KD", "WLO2", "WMAX2",
    # robustness extensions (SPEC §10)
    "KIND", "EVERY", "DELAY", "LAG", "DRAG", "AX", "AY", "AZ", "KT_PLANT", "KD_PLANT",
    "NOISE_SEED", ("NOISE_STD", 2 * N_CH), "NOISE_ON",
    # flags of the block-level paths a sample needs (0/1)
    "ANY_POW", "ANY_MATCHED", "ANY_HARM2", "ANY_DNOISE", "ANY_STEP",
    "TW_LIMIT",            # metric.thrust_weight_limit (the `feasible` metric)
    "ANY_REF",             # some channel's reference varies in time
    # position loop (SPEC §12): on, gains, tilt limit, filter ω_f and exp(−ω_f dt),
    # path kind, origin, radius, 2π/period, period/4, climb rate
    "POS_ON", "POS_KP", "POS_KD", "MAX_TILT", "FW", "FE",
    "PATH", "PX0", "PY0", "PR", "POMEGA", "PLEG", "PCLIMB",
    # wind (SPEC §14; core/wind.py): the option loop's flag; the mean wind's
    # direction cos, sin, speed, vertical and world components; turbulence on,
    # the u filter (φ, q, s0), the v and w filters (Φ, chol Q, C, stationary
    # stds); the gust vector, start, duration and 2π/duration
    "WIND_ON", "WIND_CDIR", "WIND_SDIR", "WIND_U", "WIND_W", "WIND_MX", "WIND_MY", "WIND_MZ",
    "TURB_ON", ("TURB_U", N_TURB_U), ("TURB_V", N_TURB_VW), ("TURB_W", N_TURB_VW),
    "GUST_X", "GUST_Y", "GUST_Z", "GUST_T0", "GUST_DUR", "GUST_OMEGA", "GUST_ON",
    ("GUST_ROT", 4),       # cos, sin of ω_g dt/2 and of ω_g dt (the gust at the stage times)
    ("TURB_KEY", 6),       # the generator keys of the turbulence's six streams, as float bits
))
#: per channel; each ROT block: cos, sin of ω·dt/2 and of ω·dt (RK4 stage times)
D_CH_STRIDE = declare("DC_", (
    "TAU", "OMEGA", "PHASE", ("ROT", 4),
    "MAMP", "MOMEGA", "MPHASE", ("MROT", 4),
    "TAU2", "OMEGA2", "PHASE2", ("ROT2", 4),
    "STEP", "STEP_T",
    "NOISE_AMP", ("TONE_W", N_NOISE_TONES), ("TONE_P", N_NOISE_TONES),
    ("TONE_ROT", 4 * N_NOISE_TONES),
    "OOMEGA", "K1", "K2", "BETA", "INV_BETA", "PQ", "QP", "2MPQ", "IS53",
    "L", "LAM0", "LAM1", "INV_BL", "REF", "BAND",
    "LSMC_C", "PID_KP", "PID_KI", "PID_KD", "PID_IMAX",
    # the reference r(t) (SPEC §11): kind, amplitude, rate, ω, start, 1/duration
    "RKIND", "RAMP", "RRATE", "ROMEGA", "RT0", "RINV_DUR",
))
N_DERIVED = D_CH + N_CH * D_CH_STRIDE

# --------------------------------------------------------------------------
# Metrics (SPEC.md §7), one row per sample.
# --------------------------------------------------------------------------
CH_METRICS = (
    "max_abs_e", "rms_e", "rms_e_late", "final_abs_e", "settle_time",
    "max_abs_u", "tv_u", "rms_dtilde_late", "rms_u", "max_abs_e_late",
)
M_CH_STRIDE = declare("M_", ("MAX_E", "RMS_E", "RMS_E_LATE", "FINAL_E", "SETTLE",
                              "MAX_U", "TV_U", "RMS_DT_LATE", "RMS_U", "MAX_E_LATE"))
GLOBAL_METRICS = ("diverged", "t_diverged", "sat_fraction", "t_end",
                  "max_rotor_speed", "max_thrust_weight", "feasible",
                  "max_pos_e", "rms_pos_e", "max_pos_e_late", "rms_pos_e_late",
                  "diverged_by", "diverged_channel")
M_CH = declare("M_", ("DIVERGED", "T_DIV", "SAT", "T_END", "MAX_OMEGA", "MAX_TW", "FEASIBLE",
                      "MAX_POS", "RMS_POS", "MAX_POS_LATE", "RMS_POS_LATE",
                      "DIV_BY", "DIV_CH"))
#: the divergence tests of SPEC §7 (core.model.diverged), by the code the
#: ``diverged_by`` metric holds (0: the sample did not diverge); the text is
#: the criterion ``simulate`` names. ``diverged_channel`` holds the index in
#: CHANNELS of the channel it fired on (NaN: none, or not known)
DIVERGENCE = ("none", "non-finite state", "|phi| >= sim.max_angle",
              "|theta| >= sim.max_angle", "|z - r_alt| > sim.max_alt_error")
declare("DIV_", ("NONE", "NONFINITE", "PHI", "THETA", "ALT"))
METRIC_NAMES = GLOBAL_METRICS + tuple(
    f"{m}_{ch}" for ch in CHANNELS for m in CH_METRICS
)
N_METRICS = len(METRIC_NAMES)

# --------------------------------------------------------------------------
# Trace signals (one record every `every` steps for the traced samples).
# --------------------------------------------------------------------------
TRACE_NAMES = (
    ("t",) + STATE_NAMES + ("U1", "U2", "U3", "U4")
    + tuple(f"d_{ch}" for ch in CHANNELS)
    + tuple(f"dhat_{ch}" for ch in CHANNELS)
    + tuple(f"s_{ch}" for ch in CHANNELS)
    + tuple(f"r_{ch}" for ch in CHANNELS)
    + ("r_x", "r_y")
    + ("wind_x", "wind_y", "wind_z")
)
N_TRACE = declare("T_", ("T", ("STATE", N_PLANT), ("U", 4), ("D", N_CH),
                          ("DHAT", N_CH), ("S", N_CH), ("REF", N_CH), ("PREF", 2),
                          ("WIND", 3)))


# --------------------------------------------------------------------------
# The drivers' work array (core/blocked.py): samples run in blocks of LANES;
# a block's numbers are one flat array w, row r of lane l at w[r * LANES + l].
# --------------------------------------------------------------------------
#: Samples per block (8 and 32 were slower; see benchmarks/blocked_notes.md).
LANES = 16
#: the most parameters and state numbers per channel a user law may declare
#: (quadsmc.laws; the widths of the rows LAWP and LAWZ below)
MAX_LAW_PARAMS = 8
MAX_LAW_STATE = 4

N_ROWS = declare("R_", (
    ("Y", N_STATE),        # state y_n
    ("T", N_STATE),        # RK4 stage state (y_n at the start of a step)
    ("K", N_STATE),        # k1 + 2 k2 + 2 k3 accumulated stage by stage
    ("D", N_STATE),        # the current stage's derivative
    ("C", N_DERIVED),    # derived constants (core/derive.py), one column per lane
    ("DIST", N_CH),        # d_j(t_n), for the metrics
    ("DS", 2 * N_CH),      # d_j, m_j at the current RK4 stage's time (a copy of its dd slice)
    ("TRIG", 6),           # sin, cos of φ, θ, ψ at the stage state
    ("MTRIG", 2),          # cos φ, cos θ of the measured state (noise on)
    ("U", 4),              # applied U1..U4 over the step
    "U1M", "U1MG",         # U1/m and U1/(m g) over the step (plant's m)
    "OMR",                 # Ωr of the applied speeds
    ("DHAT", N_CH), ("DDHAT", N_CH), ("V", N_CH),     # control-law intermediates
    ("SIGPQ", N_CH), ("SIG2M", N_CH), ("S", N_CH), ("SW", N_CH),
    ("DHATH", N_CH), ("SH", N_CH),    # d̂ and s of the last control update (held)
    ("REF", N_CH), ("REFD", N_CH), ("REFDD", N_CH),   # r, ṙ, r̈ at t_n (SPEC §11)
    ("PREF", 2),           # x_r, y_r at t_n (the position loop's path, SPEC §12)
    ("PCMD", 2),           # φ, θ commands of the last update (the filter's inputs)
    ("PF", 4),             # command filter: φ_f, φ̇_f, θ_f, θ̇_f
    ("MEAS", 2 * N_CH),    # measurement noise of the last update: channel j at 2j, 2j + 1
    ("WAPP", 4),           # squared speeds commanded and applied since the last update
    ("WNEXT", 4),          # with control.delay: the command waiting for the next update
    ("OM", 4),             # lagged rotor speeds (rotor.time_constant > 0)
    ("PIDI", N_CH),        # PID integrals
    ("BR", N_CH),          # B of the baseline laws (blocks that have a baseline lane)
    ("TONE", 2 * N_CH * N_NOISE_TONES),   # sin, cos of w_k t_n + p_k of each noise tone
    "SATC",                # 1: the last command clipped a rotor
    "CNT",                 # steps to the next control update
    "NUPD",                # control updates so far (the noise counter)
    ("MAXE", N_CH), ("ELAST", N_CH), ("SUME2", N_CH), ("LASTOUT", N_CH),   # online metrics,
    ("MAXU", N_CH), ("SUMU2", N_CH), ("TVU", N_CH), ("UPREV", N_CH),       # in model.metric_step's
    ("LATEE2", N_CH), ("LATEDT2", N_CH),                                   # order
    ("MAXEL", N_CH),       # largest |e| over the second half
    "PSUM", "PSUML", "PMAX", "PMAXL",   # 3-D position error: Σ|p − p_r|², late Σ, max, late max
    "NSAT",                # steps with a rotor clipped
    "MAXW2", "MAXTW",      # largest squared rotor speed commanded, applied U1/(m g)
    "ALIVE",               # 1 until the lane diverges
    "NDIV",                # step count at divergence, -1 if none
    "DIVBY", "DIVCH",      # at divergence: the test that fired (DIV_*), its channel (-1: none)
    "ACC",                 # left-to-right sum of y_{n+1} (finiteness test)
    ("WIND", 9),           # the air's velocity x, y, z at t_n, t_n + h/2, t_n + h (SPEC §14)
    ("WS", 3),             # ... at the current RK4 stage (a copy, as R_DS)
    ("TURB", 6),           # Dryden filter states u, v1, v2, w1, w2 at t_n, and the w
                           # filter's second normal of the next odd counter (SPEC §14)
    # a user law's (quadsmc.laws; unused by the built-in laws): its parameters
    # and its state, channel j's k-th at LAWP + j·MAX_LAW_PARAMS + k (LAWZ ...),
    # the u it returned at t_n, and the step its u was first not finite (−1)
    ("LAWP", N_CH * MAX_LAW_PARAMS), ("LAWZ", N_CH * MAX_LAW_STATE), ("ULAW", N_CH), "LAWBAD",
))
#: the disturbance array dd: d_j then m_j for each stage time (t_n, + h/2, + h)
DD_AT = 2 * N_CH * LANES

#: the block-level option loops, and the derived constant each is read from
BLOCK_PATHS = ("POW", "TANH", "NOISE", "MATCHED", "HARM2", "DNOISE", "STEP", "BASELINE", "LAG",
               "REF", "POS", "WIND")
N_PATHS = declare("B_", BLOCK_PATHS)



def _check():
    """The name tuples and the declared tables must agree in length."""
    pairs = ((len(STATE_NAMES), N_PLANT), (len(CH_METRICS), M_CH_STRIDE),
             (len(GLOBAL_METRICS), M_CH), (len(TRACE_NAMES), N_TRACE))
    for a, b in pairs:
        if a != b:
            raise RuntimeError(f"layout: a name table and its declaration disagree ({a} != {b})")


_check()
