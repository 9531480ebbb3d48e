"""Per-sample derived constants (SPEC.md §1, §3, §5), computed once before the
time loop so that the step never divides by an inertia or takes p/q again."""
import math

from .jit import jit
from .noise import uniform
from .layout import (
    D_AX, D_AY, D_AZ, D_DELAY, D_DRAG, D_EVERY, D_KD_PLANT, D_KIND, D_KT_PLANT,
    D_LAG, D_MEAS, D_NOISE_ALT, D_NOISE_ANGLE, D_NOISE_RATE, D_NOISE_SEED, D_NOISE_VZ,
    DC_LSMC_C, DC_NOISE_AMP, DC_OMEGA2, DC_PHASE2, DC_PID_IMAX, DC_PID_KD, DC_PID_KI,
    DC_PID_KP, DC_STEP, DC_STEP_T, DC_TAU2, DC_TONE_P, DC_TONE_W, F_AMP2, F_FREQ2,
    F_LSMC_C, F_NOISE_BW, F_NOISE_STD, F_PHASE2, F_PID_IMAX, F_PID_KD, F_PID_KI,
    F_PID_KP, F_STEP, F_STEP_T, N_NOISE_TONES, P_AX, P_AY, P_AZ, P_DELAY, P_DRAG,
    P_EVERY, P_IXX_SCALE, P_IYY_SCALE, P_IZZ_SCALE, P_KD_SCALE, P_KIND, P_KT_SCALE,
    P_MASS_SCALE, P_NOISE_ALT, P_NOISE_ANGLE, P_NOISE_RATE, P_NOISE_SEED, P_NOISE_VZ,
    P_TAU_M,
    D_A1, D_CA1, D_CH, D_CH_STRIDE, D_CM, D_DERIVATIVE, D_DT, D_G,
    D_KD, D_KT, D_M, D_MAX_ALT_ERR, D_MAX_ANGLE, D_NSTEPS, D_SWITCHING, D_WMAX2,
    D_WMIN2, DC_2MPQ, DC_BAND, DC_BETA, DC_INV_BETA, DC_INV_BL, DC_IS53, DC_K1,
    DC_K2, DC_L, DC_LAM0, DC_LAM1, DC_MAMP, DC_MOMEGA, DC_MPHASE, DC_OMEGA,
    DC_OOMEGA, DC_PHASE, DC_PQ, DC_QP, DC_REF, DC_TAU, F_AMP, F_BAND, F_BETA,
    F_BL, F_FREQ, F_K1, F_K2, F_L, F_LAM0, F_LAM1, F_MAMP, F_MFREQ, F_MPHASE,
    F_OBS_FREQ, F_P, F_PHASE, F_Q, F_REF, N_CH, P_ARM, P_CH, P_CH_STRIDE,
    P_DERIVATIVE, P_DT, P_G, P_HORIZON, P_IXX, P_IYY, P_IZZ, P_JR, P_KD, P_KT,
    P_MASS, P_MAX_ALT_ERR, P_MAX_ANGLE, P_SWITCHING, P_WMAX, P_WMIN,
)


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
def derive(row, c):
    """Fill ``c`` (length ``N_DERIVED``) from one parameter row.

    The row must be resolved (``observer_frequency``, ``k1``, ``k2`` explicit)
    and validated; ``quadsmc.params`` does both. ``c[D_MEAS:D_MEAS + 8]`` is
    the one mutable part: the measurement noise held over the current step.
    """
    dt = row[P_DT]
    c[D_DT] = dt
    c[D_NSTEPS] = n_steps(dt, row[P_HORIZON])
    c[D_MAX_ANGLE] = row[P_MAX_ANGLE]
    c[D_MAX_ALT_ERR] = row[P_MAX_ALT_ERR]
    c[D_SWITCHING] = row[P_SWITCHING]
    c[D_DERIVATIVE] = row[P_DERIVATIVE]
    c[D_G] = row[P_G]

    # SPEC §1: a1..a5, b1..b3. The controller uses the nominal vehicle; the
    # plant may differ from it by the plant.*_scale factors (model error).
    m = row[P_MASS]
    ixx = row[P_IXX]
    iyy = row[P_IYY]
    izz = row[P_IZZ]
    c[D_CM] = m
    inertia_constants(ixx, iyy, izz, row[P_ARM], row[P_JR], c, D_CA1)
    mp = m * row[P_MASS_SCALE]
    c[D_M] = mp
    inertia_constants(ixx * row[P_IXX_SCALE], iyy * row[P_IYY_SCALE], izz * row[P_IZZ_SCALE],
                      row[P_ARM], row[P_JR], c, D_A1)

    c[D_KT] = row[P_KT]
    c[D_KD] = row[P_KD]
    c[D_WMIN2] = row[P_WMIN] * row[P_WMIN]
    c[D_WMAX2] = row[P_WMAX] * row[P_WMAX]
    c[D_KT_PLANT] = row[P_KT] * row[P_KT_SCALE]
    c[D_KD_PLANT] = row[P_KD] * row[P_KD_SCALE]

    c[D_KIND] = row[P_KIND]
    c[D_EVERY] = row[P_EVERY]
    c[D_DELAY] = row[P_DELAY]
    tau_m = row[P_TAU_M]
    # discrete first-order lag of the rotor speeds over one step (0: no lag)
    c[D_LAG] = math.exp(-dt / tau_m) if tau_m > 0.0 else 0.0
    c[D_DRAG] = row[P_DRAG]
    c[D_AX] = row[P_AX] / mp
    c[D_AY] = row[P_AY] / mp
    c[D_AZ] = row[P_AZ] / mp
    seed = row[P_NOISE_SEED]
    c[D_NOISE_SEED] = seed
    c[D_NOISE_ANGLE] = row[P_NOISE_ANGLE]
    c[D_NOISE_RATE] = row[P_NOISE_RATE]
    c[D_NOISE_ALT] = row[P_NOISE_ALT]
    c[D_NOISE_VZ] = row[P_NOISE_VZ]
    for k in range(2 * N_CH):
        c[D_MEAS + k] = 0.0

    for j in range(N_CH):
        r = P_CH + j * P_CH_STRIDE
        o = D_CH + j * D_CH_STRIDE
        c[o + DC_TAU] = row[r + F_AMP]
        c[o + DC_OMEGA] = row[r + F_FREQ]
        c[o + DC_PHASE] = row[r + F_PHASE]
        c[o + DC_MAMP] = row[r + F_MAMP]
        c[o + DC_MOMEGA] = row[r + F_MFREQ]
        c[o + DC_MPHASE] = row[r + F_MPHASE]
        c[o + DC_OOMEGA] = row[r + F_OBS_FREQ]
        c[o + DC_K1] = row[r + F_K1]
        c[o + DC_K2] = row[r + F_K2]
        beta = row[r + F_BETA]
        p = row[r + F_P]
        q = row[r + F_Q]
        c[o + DC_BETA] = beta
        c[o + DC_INV_BETA] = 1.0 / beta
        c[o + DC_PQ] = p / q
        c[o + DC_QP] = q / p
        c[o + DC_2MPQ] = 2.0 - p / q
        c[o + DC_IS53] = 1.0 if (p == 5.0 and q == 3.0) else 0.0
        c[o + DC_L] = row[r + F_L]
        c[o + DC_LAM0] = row[r + F_LAM0]
        c[o + DC_LAM1] = row[r + F_LAM1]
        c[o + DC_INV_BL] = 1.0 / row[r + F_BL]
        c[o + DC_REF] = row[r + F_REF]
        c[o + DC_BAND] = row[r + F_BAND]
        c[o + DC_TAU2] = row[r + F_AMP2]
        c[o + DC_OMEGA2] = row[r + F_FREQ2]
        c[o + DC_PHASE2] = row[r + F_PHASE2]
        c[o + DC_STEP] = row[r + F_STEP]
        c[o + DC_STEP_T] = row[r + F_STEP_T]
        # band-limited noise: N tones of random frequency in (0, bandwidth) and
        # phase, each of amplitude std·sqrt(2/N) so that the sum has that std
        c[o + DC_NOISE_AMP] = row[r + F_NOISE_STD] * math.sqrt(2.0 / N_NOISE_TONES)
        for k in range(N_NOISE_TONES):
            c[o + DC_TONE_W + k] = row[r + F_NOISE_BW] * uniform(seed, 1000 + 16 * j + k, 0)
            c[o + DC_TONE_P + k] = 2.0 * math.pi * uniform(seed, 1000 + 16 * j + k, 1)
        c[o + DC_LSMC_C] = row[r + F_LSMC_C]
        c[o + DC_PID_KP] = row[r + F_PID_KP]
        c[o + DC_PID_KI] = row[r + F_PID_KI]
        c[o + DC_PID_KD] = row[r + F_PID_KD]
        c[o + DC_PID_IMAX] = row[r + F_PID_IMAX]
