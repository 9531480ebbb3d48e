"""Per-sample derived constants (SPEC.md §1–5, §10), computed once before the
time loop so that the step never divides by an inertia, takes p/q again or
evaluates a sine of a constant."""
import math

from . import layout as L
from .jit import jit
from .noise import uniform
from .wind import derive_wind


@jit
def n_steps(dt, horizon):
    """Number of fixed steps of size ``dt`` in ``horizon`` (validated whole)."""
    return int(round(horizon / dt))


@jit
def inertia_constants(ixx, iyy, izz, arm, jr, c, at):
    """a1..a5, b1..b3 of SPEC §1 into c[at:at + 8] (the D_A1..D_B3 order)."""
    c[at] = (iyy - izz) / ixx          # a1
    c[at + 1] = jr / ixx               # a2
    c[at + 2] = (izz - ixx) / iyy      # a3
    c[at + 3] = jr / iyy               # a4
    c[at + 4] = (ixx - iyy) / izz      # a5
    c[at + 5] = arm / ixx              # b1
    c[at + 6] = arm / iyy              # b2
    c[at + 7] = 1.0 / izz              # b3


@jit
def rotations(omega, dt, c, at):
    """cos, sin of ω·dt/2 and of ω·dt into c[at:at + 4]: they carry
    sin(ω t + φ) from t_n to the RK4 stage times by exact angle addition."""
    c[at] = math.cos(omega * 0.5 * dt)
    c[at + 1] = math.sin(omega * 0.5 * dt)
    c[at + 2] = math.cos(omega * dt)
    c[at + 3] = math.sin(omega * dt)


@jit
def derive(row, c):
    """Fill ``c`` (length ``N_DERIVED``) from one parameter row.

    The row must be resolved (``observer_frequency``, ``k1``, ``k2`` explicit)
    and validated; ``quadsmc.scenario.params`` does both.
    """
    dt = row[L.P_DT]
    c[L.D_DT] = dt
    c[L.D_NSTEPS] = n_steps(dt, row[L.P_HORIZON])
    c[L.D_MAX_ANGLE] = row[L.P_MAX_ANGLE]
    c[L.D_MAX_ALT_ERR] = row[L.P_MAX_ALT_ERR]
    c[L.D_SWITCHING] = row[L.P_SWITCHING]
    c[L.D_DERIVATIVE] = row[L.P_DERIVATIVE]
    g = row[L.P_G]
    c[L.D_G] = g

    # SPEC §1: a1..a5, b1..b3. The controller uses the nominal vehicle; the
    # plant may differ from it by the plant.*_scale factors (model error).
    m = row[L.P_MASS]
    ixx = row[L.P_IXX]
    iyy = row[L.P_IYY]
    izz = row[L.P_IZZ]
    c[L.D_CM] = m
    inertia_constants(ixx, iyy, izz, row[L.P_ARM], row[L.P_JR], c, L.D_CA1)
    mp = m * row[L.P_MASS_SCALE]
    c[L.D_M] = mp
    inertia_constants(ixx * row[L.P_IXX_SCALE], iyy * row[L.P_IYY_SCALE],
                      izz * row[L.P_IZZ_SCALE], row[L.P_ARM], row[L.P_JR], c, L.D_A1)
    # divisions by per-sample constants become products with these
    c[L.D_INV_M] = 1.0 / mp
    c[L.D_INV_MG] = 1.0 / (mp * g)
    for k in range(3):
        c[L.D_INV_CB + k] = 1.0 / c[L.D_CB1 + k]
    c[L.D_INV_CM] = 1.0 / m

    kt = row[L.P_KT]
    kd = row[L.P_KD]
    c[L.D_KT] = kt
    c[L.D_KD] = kd
    c[L.D_INV_KT] = 1.0 / kt
    c[L.D_INV_KD] = 1.0 / kd
    wmin2 = row[L.P_WMIN] * row[L.P_WMIN]
    c[L.D_WLO2] = wmin2 if wmin2 > 0.0 else 0.0
    c[L.D_WMAX2] = row[L.P_WMAX] * row[L.P_WMAX]
    c[L.D_KT_PLANT] = kt * row[L.P_KT_SCALE]
    c[L.D_KD_PLANT] = kd * row[L.P_KD_SCALE]

    c[L.D_KIND] = row[L.P_KIND]
    c[L.D_EVERY] = row[L.P_EVERY]
    c[L.D_DELAY] = row[L.P_DELAY]
    tau_m = row[L.P_TAU_M]
    # discrete first-order lag of the rotor speeds over one step (0: no lag)
    c[L.D_LAG] = math.exp(-dt / tau_m) if tau_m > 0.0 else 0.0
    c[L.D_DRAG] = row[L.P_DRAG]
    c[L.D_AX] = row[L.P_AX] / mp
    c[L.D_AY] = row[L.P_AY] / mp
    c[L.D_AZ] = row[L.P_AZ] / mp
    seed = row[L.P_NOISE_SEED]
    c[L.D_NOISE_SEED] = seed
    # measurement noise std of channel j's output (2j) and rate (2j + 1)
    on = 0.0
    for j in range(L.N_CH):
        s_pos = row[L.P_NOISE_ALT] if j == 3 else row[L.P_NOISE_ANGLE]
        s_vel = row[L.P_NOISE_VZ] if j == 3 else row[L.P_NOISE_RATE]
        c[L.D_NOISE_STD + 2 * j] = s_pos
        c[L.D_NOISE_STD + 2 * j + 1] = s_vel
        if s_pos != 0.0 or s_vel != 0.0:
            on = 1.0
    c[L.D_NOISE_ON] = on

    any_pow = 0.0
    any_matched = 0.0
    any_harm2 = 0.0
    any_dnoise = 0.0
    any_step = 0.0
    any_ref = 0.0
    for j in range(L.N_CH):
        r = L.P_CH + j * L.P_CH_STRIDE
        o = L.D_CH + j * L.D_CH_STRIDE
        c[o + L.DC_TAU] = row[r + L.F_AMP]
        c[o + L.DC_OMEGA] = row[r + L.F_FREQ]
        c[o + L.DC_PHASE] = row[r + L.F_PHASE]
        rotations(row[r + L.F_FREQ], dt, c, o + L.DC_ROT)
        c[o + L.DC_MAMP] = row[r + L.F_MAMP]
        c[o + L.DC_MOMEGA] = row[r + L.F_MFREQ]
        c[o + L.DC_MPHASE] = row[r + L.F_MPHASE]
        rotations(row[r + L.F_MFREQ], dt, c, o + L.DC_MROT)
        c[o + L.DC_TAU2] = row[r + L.F_AMP2]
        c[o + L.DC_OMEGA2] = row[r + L.F_FREQ2]
        c[o + L.DC_PHASE2] = row[r + L.F_PHASE2]
        rotations(row[r + L.F_FREQ2], dt, c, o + L.DC_ROT2)
        c[o + L.DC_STEP] = row[r + L.F_STEP]
        c[o + L.DC_STEP_T] = row[r + L.F_STEP_T]
        # band-limited noise: N tones of random frequency in (0, bandwidth) and
        # phase, each of amplitude std·sqrt(2/N) so that the sum has that std
        c[o + L.DC_NOISE_AMP] = row[r + L.F_NOISE_STD] * math.sqrt(2.0 / L.N_NOISE_TONES)
        noisy = row[r + L.F_NOISE_STD] != 0.0    # else no tone is ever read: skip the draws
        for k in range(L.N_NOISE_TONES):
            wk = row[r + L.F_NOISE_BW] * uniform(seed, 1000 + 16 * j + k, 0) if noisy else 0.0
            c[o + L.DC_TONE_W + k] = wk
            c[o + L.DC_TONE_P + k] = (2.0 * math.pi * uniform(seed, 1000 + 16 * j + k, 1)
                                      if noisy else 0.0)
            rotations(wk, dt, c, o + L.DC_TONE_ROT + 4 * k)
        c[o + L.DC_OOMEGA] = row[r + L.F_OBS_FREQ]
        c[o + L.DC_K1] = row[r + L.F_K1]
        c[o + L.DC_K2] = row[r + L.F_K2]
        beta = row[r + L.F_BETA]
        p = row[r + L.F_P]
        q = row[r + L.F_Q]
        c[o + L.DC_BETA] = beta
        c[o + L.DC_INV_BETA] = 1.0 / beta
        c[o + L.DC_PQ] = p / q
        c[o + L.DC_QP] = q / p
        c[o + L.DC_2MPQ] = 2.0 - p / q
        is53 = p == 5.0 and q == 3.0
        c[o + L.DC_IS53] = 1.0 if is53 else 0.0
        c[o + L.DC_L] = row[r + L.F_L]
        c[o + L.DC_LAM0] = row[r + L.F_LAM0]
        c[o + L.DC_LAM1] = row[r + L.F_LAM1]
        c[o + L.DC_INV_BL] = 1.0 / row[r + L.F_BL]
        c[o + L.DC_REF] = row[r + L.F_REF]
        c[o + L.DC_BAND] = row[r + L.F_BAND]
        c[o + L.DC_LSMC_C] = row[r + L.F_LSMC_C]
        c[o + L.DC_PID_KP] = row[r + L.F_PID_KP]
        c[o + L.DC_PID_KI] = row[r + L.F_PID_KI]
        c[o + L.DC_PID_KD] = row[r + L.F_PID_KD]
        c[o + L.DC_PID_IMAX] = row[r + L.F_PID_IMAX]
        c[o + L.DC_RKIND] = row[r + L.F_RKIND]
        c[o + L.DC_RAMP] = row[r + L.F_RAMP]
        c[o + L.DC_RRATE] = row[r + L.F_RRATE]
        c[o + L.DC_ROMEGA] = row[r + L.F_RFREQ]
        c[o + L.DC_RT0] = row[r + L.F_RT0]
        c[o + L.DC_RINV_DUR] = 1.0 / row[r + L.F_RDUR]
        if row[r + L.F_RKIND] != L.RK_CONSTANT:
            any_ref = 1.0
        if not is53:
            any_pow = 1.0
        if row[r + L.F_MAMP] != 0.0:
            any_matched = 1.0
        if row[r + L.F_AMP2] != 0.0:
            any_harm2 = 1.0
        if row[r + L.F_NOISE_STD] != 0.0:
            any_dnoise = 1.0
        if row[r + L.F_STEP] != 0.0:
            any_step = 1.0
    c[L.D_ANY_POW] = any_pow
    c[L.D_ANY_MATCHED] = any_matched
    c[L.D_ANY_HARM2] = any_harm2
    c[L.D_ANY_DNOISE] = any_dnoise
    c[L.D_ANY_STEP] = any_step
    c[L.D_TW_LIMIT] = row[L.P_TW_LIMIT]
    pos_on = row[L.P_POSITION] == 1.0
    c[L.D_POS_ON] = 1.0 if pos_on else 0.0
    c[L.D_ANY_REF] = 1.0 if pos_on else any_ref   # the helix climbs through the alt reference
    c[L.D_POS_KP] = row[L.P_POS_KP]
    c[L.D_POS_KD] = row[L.P_POS_KD]
    c[L.D_MAX_TILT] = row[L.P_MAX_TILT]
    wf = row[L.P_FILTER_BW]
    c[L.D_FW] = wf
    c[L.D_FE] = math.exp(-wf * row[L.P_DT])
    c[L.D_PATH] = row[L.P_PATH]
    c[L.D_PX0] = row[L.P_REF_X]
    c[L.D_PY0] = row[L.P_REF_Y]
    c[L.D_PR] = row[L.P_PATH_R]
    c[L.D_POMEGA] = 2.0 * math.pi / row[L.P_PATH_T]
    c[L.D_PLEG] = 0.25 * row[L.P_PATH_T]
    c[L.D_PCLIMB] = row[L.P_PATH_CLIMB]
    derive_wind(row, c)
