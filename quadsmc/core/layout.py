"""Where everything lives: the augmented state, the parameter row, the derived
constants, the metric row and the trace signals.

Every index used by a kernel comes from this module (STYLE.md habit 4): no bare
``12``, ``20`` or ``28`` anywhere else. The module holds plain Python ints and
tuples only, so numba freezes them as compile-time constants.

Channel order everywhere is ``roll, pitch, yaw, alt`` (j = 0..3). Channel j's
plant output is state ``2j`` and its rate ``2j + 1`` (SPEC.md §1).
"""

CHANNELS = ("roll", "pitch", "yaw", "alt")
N_CH = 4

# --------------------------------------------------------------------------
# Augmented state (SPEC.md §1, §3, §4): 12 plant + 8 observer + 8 differentiator
# --------------------------------------------------------------------------
STATE_NAMES = (
    "phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot",
    "z", "z_dot", "x", "x_dot", "y", "y_dot",
)
N_PLANT = len(STATE_NAMES)  # 12
X_PHI, X_PHID, X_THETA, X_THETAD, X_PSI, X_PSID, X_Z, X_ZD, X_X, X_XD, X_Y, X_YD = range(N_PLANT)
OBS = N_PLANT            # observer state z of channel j at OBS + 2j, OBS + 2j + 1
N_OBS = 2 * N_CH
DIF = OBS + N_OBS        # differentiator r0, r1 of channel j at DIF + 2j, DIF + 2j + 1
N_DIF = 2 * N_CH
N_STATE = DIF + N_DIF    # 28

# --------------------------------------------------------------------------
# Modes: numbers in the parameter row, so one compiled kernel serves all.
# --------------------------------------------------------------------------
SWITCHING = ("sign", "sat", "tanh")
SW_SIGN, SW_SAT, SW_TANH = range(3)
DERIVATIVE = ("levant", "model", "zero")
DER_LEVANT, DER_MODEL, DER_ZERO = range(3)
#: controller.kind: the paper's DO-based NTSMC; the same without its observer
#: (d̂ = 0, dd̂/dt = 0); a linear sliding surface s = c e1 + (x2 + d̂) with the
#: same observer; a PID per channel with anti-windup.
CONTROLLERS = ("do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid")
K_DO_NTSMC, K_NTSMC_NO_DO, K_LINEAR_SMC, K_PID = range(4)
#: the control law's output vector (control.control_law): U1..U4 commanded,
#: then s and d̂ per channel
O_U, O_S, O_DHAT, N_OUT = 0, 4, 8, 12
OFF_ON = ("off", "on")
#: components of the band-limited disturbance noise (sum of random-phase sines)
N_NOISE_TONES = 8

# --------------------------------------------------------------------------
# Parameter row. Global names first, then one block of CH_FIELDS per channel.
# params.py attaches defaults, units and rules to these names.
# --------------------------------------------------------------------------
GLOBAL_PARAMS = (
    "sim.dt", "sim.horizon", "sim.max_angle", "sim.max_alt_error",
    "vehicle.gravity", "vehicle.mass", "vehicle.arm_length",
    "vehicle.thrust_coeff", "vehicle.drag_coeff", "vehicle.rotor_inertia",
    "vehicle.ixx", "vehicle.iyy", "vehicle.izz",
    "vehicle.drag_x", "vehicle.drag_y", "vehicle.drag_z",
    "rotor.omega_min", "rotor.omega_max",
    "control.switching", "control.derivative",
) + tuple("init." + s for s in STATE_NAMES) + (
    # robustness extensions (neutral by default: the paper scenario)
    "control.kind", "control.every", "control.delay",
    "rotor.time_constant", "plant.drag",
    "plant.mass_scale", "plant.ixx_scale", "plant.iyy_scale", "plant.izz_scale",
    "plant.thrust_scale", "plant.torque_scale",
    "noise.seed", "noise.angle_std", "noise.rate_std", "noise.alt_std", "noise.vz_std",
)

(P_DT, P_HORIZON, P_MAX_ANGLE, P_MAX_ALT_ERR,
 P_G, P_MASS, P_ARM, P_KT, P_KD, P_JR, P_IXX, P_IYY, P_IZZ,
 P_AX, P_AY, P_AZ, P_WMIN, P_WMAX, P_SWITCHING, P_DERIVATIVE) = range(20)
P_INIT = 20  # init.<state k> at P_INIT + k
(P_KIND, P_EVERY, P_DELAY, P_TAU_M, P_DRAG,
 P_MASS_SCALE, P_IXX_SCALE, P_IYY_SCALE, P_IZZ_SCALE, P_KT_SCALE, P_KD_SCALE,
 P_NOISE_SEED, P_NOISE_ANGLE, P_NOISE_RATE, P_NOISE_ALT, P_NOISE_VZ) = range(
    P_INIT + 12, P_INIT + 12 + 16)

CH_FIELDS = (
    "dist.{ch}.amplitude", "dist.{ch}.frequency", "dist.{ch}.phase",
    "dist.{ch}.observer_frequency",
    "dist.{ch}.matched_amplitude", "dist.{ch}.matched_frequency",
    "dist.{ch}.matched_phase",
    "gain.{ch}.beta", "gain.{ch}.p", "gain.{ch}.q", "gain.{ch}.L",
    "gain.{ch}.observer_pole", "gain.{ch}.k1", "gain.{ch}.k2",
    "gain.{ch}.lambda0", "gain.{ch}.lambda1", "gain.{ch}.boundary_layer",
    "ref.{ch}", "metric.{ch}.band",
    "dist.{ch}.amplitude2", "dist.{ch}.frequency2", "dist.{ch}.phase2",
    "dist.{ch}.step", "dist.{ch}.step_time",
    "dist.{ch}.noise_std", "dist.{ch}.noise_bandwidth",
    "gain.{ch}.lsmc_c", "gain.{ch}.pid_kp", "gain.{ch}.pid_ki", "gain.{ch}.pid_kd",
    "gain.{ch}.pid_imax",
)
(F_AMP, F_FREQ, F_PHASE, F_OBS_FREQ, F_MAMP, F_MFREQ, F_MPHASE,
 F_BETA, F_P, F_Q, F_L, F_POLE, F_K1, F_K2, F_LAM0, F_LAM1, F_BL,
 F_REF, F_BAND,
 F_AMP2, F_FREQ2, F_PHASE2, F_STEP, F_STEP_T, F_NOISE_STD, F_NOISE_BW,
 F_LSMC_C, F_PID_KP, F_PID_KI, F_PID_KD, F_PID_IMAX) = range(len(CH_FIELDS))
P_CH = len(GLOBAL_PARAMS)        # first per-channel column
P_CH_STRIDE = len(CH_FIELDS)     # columns per channel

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
(D_DT, D_NSTEPS, D_MAX_ANGLE, D_MAX_ALT_ERR, D_SWITCHING, D_DERIVATIVE,
 D_G,
 # plant-side constants (SPEC §1)
 D_M, D_A1, D_A2, D_A3, D_A4, D_A5, D_B1, D_B2, D_B3,
 # controller-side (nominal) constants; equal to the plant's until model error
 D_CM, D_CA1, D_CA2, D_CA3, D_CA4, D_CA5, D_CB1, D_CB2, D_CB3,
 D_KT, D_KD, D_WMIN2, D_WMAX2) = range(29)
# robustness extensions
(D_KIND, D_EVERY, D_DELAY, D_LAG, D_DRAG, D_AX, D_AY, D_AZ, D_KT_PLANT, D_KD_PLANT,
 D_NOISE_SEED, D_NOISE_ANGLE, D_NOISE_RATE, D_NOISE_ALT, D_NOISE_VZ) = range(29, 44)
D_MEAS = 44      # measurement noise held over the step: channel j at D_MEAS + 2j (+1)
D_CH = D_MEAS + 2 * N_CH
(DC_TAU, DC_OMEGA, DC_PHASE, DC_MAMP, DC_MOMEGA, DC_MPHASE, DC_OOMEGA,
 DC_K1, DC_K2, DC_BETA, DC_INV_BETA, DC_PQ, DC_QP, DC_2MPQ, DC_IS53,
 DC_L, DC_LAM0, DC_LAM1, DC_INV_BL, DC_REF, DC_BAND,
 DC_TAU2, DC_OMEGA2, DC_PHASE2, DC_STEP, DC_STEP_T, DC_NOISE_AMP,
 DC_LSMC_C, DC_PID_KP, DC_PID_KI, DC_PID_KD, DC_PID_IMAX) = range(32)
DC_TONE_W = 32                      # noise tone frequencies, N_NOISE_TONES of them
DC_TONE_P = DC_TONE_W + N_NOISE_TONES   # and their phases
D_CH_STRIDE = DC_TONE_P + N_NOISE_TONES
N_DERIVED = D_CH + N_CH * D_CH_STRIDE

# --------------------------------------------------------------------------
# Metrics (SPEC.md §7), one row per sample.
# --------------------------------------------------------------------------
CH_METRICS = (
    "max_abs_e", "rms_e", "rms_e_late", "final_abs_e", "settle_time",
    "max_abs_u", "tv_u", "rms_dtilde_late", "rms_u",
)
(M_MAX_E, M_RMS_E, M_RMS_E_LATE, M_FINAL_E, M_SETTLE, M_MAX_U, M_TV_U,
 M_RMS_DT_LATE, M_RMS_U) = range(len(CH_METRICS))
GLOBAL_METRICS = ("diverged", "t_diverged", "sat_fraction", "t_end")
M_DIVERGED, M_T_DIV, M_SAT, M_T_END = range(len(GLOBAL_METRICS))
M_CH = len(GLOBAL_METRICS)
M_CH_STRIDE = len(CH_METRICS)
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
)
T_T = 0
T_STATE = 1
T_U = T_STATE + N_PLANT
T_D = T_U + 4
T_DHAT = T_D + N_CH
T_S = T_DHAT + N_CH
N_TRACE = T_S + N_CH
