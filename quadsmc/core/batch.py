"""The batch driver: an (N, P) parameter table in, an (N, M) metric table out.

One sample per ``prange`` iteration; every sample's arithmetic is independent
of the others', so a row gives the same metrics bit for bit in any batch and on
any number of threads. Metrics (SPEC.md §7) accumulate online; a trajectory is
recorded only for the samples given a trace slot.
"""
import math

import numpy as np

from .control import control_law, pid_integrate
from .derive import derive
from .dynamics import dhat_of, disturbance
from .noise import gaussian
from .integrate import rk4_scratch, rk4_step
from .jit import jit, pjit, prange
from .layout import (
    D_DELAY, D_EVERY, D_KD_PLANT, D_KIND, D_KT_PLANT, D_LAG, D_MEAS, D_NOISE_ALT,
    D_NOISE_ANGLE, D_NOISE_RATE, D_NOISE_SEED, D_NOISE_VZ, K_PID,
    D_CH, D_CH_STRIDE, D_DT, D_KD, D_KT, D_MAX_ALT_ERR, D_MAX_ANGLE, D_NSTEPS,
    D_WMAX2, D_WMIN2, DC_BAND, DC_K1, DC_K2, DC_REF, DIF, M_CH, M_CH_STRIDE, M_DIVERGED,
    M_FINAL_E, M_MAX_E, M_MAX_U, M_RMS_DT_LATE, M_RMS_U, M_RMS_E, M_RMS_E_LATE, M_SAT,
    M_SETTLE, M_T_DIV, M_T_END, M_TV_U, N_CH, N_DERIVED, N_OUT, N_PLANT, N_STATE, O_DHAT,
    O_S, OBS,
    P_INIT, T_D, T_DHAT, T_S, T_STATE, T_T, T_U, X_PHI, X_THETA, X_Z,
)
from .rotor import command_speeds, omega_r, rotor_inputs

_NAN = math.nan


@jit
def init_state(row, c, y):
    """Plant from ``init.*``; observer z(0) = −K x1(0) (so ξ̂(0) = 0); the
    differentiator at r0(0) = d̂(0), r1(0) = 0 (SPEC §3, §4)."""
    for k in range(N_PLANT):
        y[k] = row[P_INIT + k]
    for j in range(N_CH):
        o = D_CH + j * D_CH_STRIDE
        x1 = y[2 * j]
        y[OBS + 2 * j] = -c[o + DC_K1] * x1
        y[OBS + 2 * j + 1] = -c[o + DC_K2] * x1
        y[DIF + 2 * j] = dhat_of(y, c, j)
        y[DIF + 2 * j + 1] = 0.0


@jit
def sample_measurement_noise(c, update):
    """Draw the measurement noise of control update ``update`` into c[D_MEAS:]
    (angles/height, then rates/vertical speed); nothing when every std is 0."""
    sa = c[D_NOISE_ANGLE]
    sr = c[D_NOISE_RATE]
    sz = c[D_NOISE_ALT]
    sv = c[D_NOISE_VZ]
    if sa == 0.0 and sr == 0.0 and sz == 0.0 and sv == 0.0:
        return
    seed = c[D_NOISE_SEED]
    for j in range(N_CH):
        s_pos = sz if j == 3 else sa
        s_vel = sv if j == 3 else sr
        c[D_MEAS + 2 * j] = s_pos * gaussian(seed, 2 * j, update) if s_pos > 0.0 else 0.0
        c[D_MEAS + 2 * j + 1] = s_vel * gaussian(seed, 2 * j + 1, update) if s_vel > 0.0 else 0.0


@jit
def simulate_sample(row, c, y, k1, k2, k3, k4, tmp, out, m, trace, every, record):
    """Run one sample to its horizon (or divergence), writing metrics into ``m``.

    Per step n (t_n = n·dt): on a control update (every ``control.every``
    steps) sample the measurement noise, evaluate the law on the measured
    state and allocate it to rotor speeds (clipped); with ``control.delay`` the
    speeds of the previous update are applied instead; with a motor lag the
    applied speeds follow the commanded ones through exp(−dt/τ). Then one RK4
    step with the applied U and Ωr held. ``trace`` (R, N_TRACE) receives a
    record every ``every`` steps when ``record`` is true. Returns the number
    of records written.
    """
    derive(row, c)
    init_state(row, c, y)
    n_total = int(c[D_NSTEPS])
    dt = c[D_DT]
    half = n_total // 2
    kt = c[D_KT]
    kd = c[D_KD]
    ktp = c[D_KT_PLANT]
    kdp = c[D_KD_PLANT]
    wmin2 = c[D_WMIN2]
    wmax2 = c[D_WMAX2]
    max_angle = c[D_MAX_ANGLE]
    max_alt_err = c[D_MAX_ALT_ERR]
    z_ref = c[D_CH + 3 * D_CH_STRIDE + DC_REF]
    k_every = int(c[D_EVERY])
    delay = c[D_DELAY] != 0.0
    lag = c[D_LAG]
    is_pid = c[D_KIND] == K_PID

    max_e = np.zeros(N_CH)
    sum_e2 = np.zeros(N_CH)
    late_e2 = np.zeros(N_CH)
    late_dt2 = np.zeros(N_CH)
    last_out = np.full(N_CH, -1)
    max_u = np.zeros(N_CH)
    sum_u2 = np.zeros(N_CH)
    tv_u = np.zeros(N_CH)
    u_prev = np.zeros(N_CH)
    e_last = np.zeros(N_CH)
    ua = np.zeros(4)
    w_cmd = np.zeros(4)       # squared speeds of the current command
    w_next = np.zeros(4)      # with a delay: the command waiting for the next update
    om = np.zeros(4)          # applied rotor speeds (with a motor lag)
    mem = np.zeros(N_CH)      # PID integrals

    omr_prev = 0.0        # rotors equal at the start: Ωr = 0
    sat = False
    n_eval = 0
    n_late = 0
    n_sat = 0
    n_rec = 0
    diverged = False
    n = 0
    while True:
        t = n * dt
        if n % k_every == 0:
            update = n // k_every
            sample_measurement_noise(c, update)
            control_law(y, c, omr_prev, mem, out)
            if is_pid:
                pid_integrate(y, c, mem, k_every * dt, sat)
            w1, w2, w3, w4, sat = command_speeds(out[0], out[1], out[2], out[3], kt, kd,
                                                 wmin2, wmax2)
            if delay and n > 0:
                w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3] = w_next[0], w_next[1], w_next[2], w_next[3]
            else:
                w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3] = w1, w2, w3, w4
            w_next[0], w_next[1], w_next[2], w_next[3] = w1, w2, w3, w4
        if lag > 0.0:
            for i in range(4):
                target = math.sqrt(w_cmd[i])
                om[i] = target if n == 0 else target + lag * (om[i] - target)
            wa1, wa2, wa3, wa4 = om[0] * om[0], om[1] * om[1], om[2] * om[2], om[3] * om[3]
        else:
            wa1, wa2, wa3, wa4 = w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3]
        ua[0], ua[1], ua[2], ua[3] = rotor_inputs(wa1, wa2, wa3, wa4, ktp, kdp)
        omr = omega_r(wa1, wa2, wa3, wa4)
        # ---- online metrics at t_n (true state, applied inputs) ----
        # channel j is driven by input U[(j + 1) % 4]: roll→U2, pitch→U3, yaw→U4, alt→U1
        late = n >= half
        for j in range(N_CH):
            o = D_CH + j * D_CH_STRIDE
            e = y[2 * j] - c[o + DC_REF]
            ae = abs(e)
            e_last[j] = ae
            if ae > max_e[j]:
                max_e[j] = ae
            sum_e2[j] += e * e
            if ae >= c[o + DC_BAND]:
                last_out[j] = n
            u = ua[(j + 1) % 4]
            if abs(u) > max_u[j]:
                max_u[j] = abs(u)
            sum_u2[j] += u * u
            if n > 0:
                tv_u[j] += abs(u - u_prev[j])
            u_prev[j] = u
            if late:
                late_e2[j] += e * e
                dtl = disturbance(t, c, j) - out[O_DHAT + j]
                late_dt2[j] += dtl * dtl
        if late:
            n_late += 1
        if sat:
            n_sat += 1
        n_eval += 1
        if record and n % every == 0:
            rec = trace[n_rec]
            rec[T_T] = t
            for k in range(N_PLANT):
                rec[T_STATE + k] = y[k]
            for k in range(4):
                rec[T_U + k] = ua[k]
            for j in range(N_CH):
                rec[T_D + j] = disturbance(t, c, j)
                rec[T_DHAT + j] = out[O_DHAT + j]
                rec[T_S + j] = out[O_S + j]
            n_rec += 1
        if n == n_total:
            break
        # ---- one RK4 step with U and Ωr held ----
        rk4_step(t, y, c, ua[0], ua[1], ua[2], ua[3], omr, dt, k1, k2, k3, k4, tmp)
        omr_prev = omr
        n += 1
        acc = 0.0
        for k in range(N_STATE):
            acc += y[k]
        if (not math.isfinite(acc) or abs(y[X_PHI]) >= max_angle
                or abs(y[X_THETA]) >= max_angle or abs(y[X_Z] - z_ref) > max_alt_err):
            diverged = True     # evaluated at t_0 .. t_{n-1}: n_eval == n
            break

    # ---- finish the metric row ----
    t_last = finish_global(m, diverged, n_eval, n_sat, dt)
    for j in range(N_CH):
        finish_channel(m, j, diverged, n_eval, n_late, t_last, n_total, dt, max_e[j],
                       sum_e2[j], late_e2[j], late_dt2[j], max_u[j], sum_u2[j], tv_u[j],
                       e_last[j], last_out[j])
    return n_rec


# The metric row from the online sums (SPEC §7), shared with core/blocked.py.
@jit
def finish_global(m, diverged, n_eval, n_sat, dt):
    """Divergence flag and time, rotor-saturation fraction and the last
    evaluated time, from the ``n_eval`` steps evaluated (t_0 .. t_{n_eval−1};
    a sample that diverged at step n was evaluated n times). Returns that
    last time."""
    m[M_DIVERGED] = 1.0 if diverged else 0.0
    m[M_T_DIV] = n_eval * dt if diverged else _NAN
    m[M_SAT] = n_sat / n_eval
    t_last = (n_eval - 1) * dt
    m[M_T_END] = t_last
    return t_last


@jit
def finish_channel(m, j, diverged, n_eval, n_late, t_last, n_total, dt, max_e, sum_e2,
                   late_e2, late_dt2, max_u, sum_u2, tv_u, e_last, last_out):
    """Channel j's metrics from its sums over the evaluated steps (``n_late``
    of them in the second half); ``last_out`` is the last step outside the
    settling band (−1: never), so the channel settled unless that is the last
    step or the sample diverged."""
    b = M_CH + j * M_CH_STRIDE
    m[b + M_MAX_E] = max_e
    m[b + M_RMS_E] = math.sqrt(sum_e2 / n_eval)
    m[b + M_RMS_E_LATE] = math.sqrt(late_e2 / n_late) if n_late > 0 else _NAN
    m[b + M_RMS_DT_LATE] = math.sqrt(late_dt2 / n_late) if n_late > 0 else _NAN
    m[b + M_MAX_U] = max_u
    m[b + M_RMS_U] = math.sqrt(sum_u2 / n_eval)
    m[b + M_TV_U] = tv_u / t_last if t_last > 0.0 else 0.0
    if diverged:
        m[b + M_FINAL_E] = _NAN
        m[b + M_SETTLE] = _NAN
    else:
        m[b + M_FINAL_E] = e_last
        m[b + M_SETTLE] = _NAN if last_out == n_total else (last_out + 1) * dt


@pjit
def run_batch(table, metrics, trace_slot, every, traces, n_records):
    """Simulate every row of ``table`` (N, P) into ``metrics`` (N, M).

    ``trace_slot[i] >= 0`` records sample i into ``traces[trace_slot[i]]``
    (R, N_TRACE) every ``every`` steps; ``n_records[slot]`` gets the count.
    """
    n = table.shape[0]
    for i in prange(n):
        c = np.empty(N_DERIVED)
        y, k1, k2, k3, k4, tmp = rk4_scratch()
        out = np.empty(N_OUT)
        slot = trace_slot[i]
        if slot >= 0:
            n_records[slot] = simulate_sample(
                table[i], c, y, k1, k2, k3, k4, tmp, out, metrics[i],
                traces[slot], every, True)
        else:
            simulate_sample(table[i], c, y, k1, k2, k3, k4, tmp, out, metrics[i],
                            traces[0], every, False)
