"""The closed loop, equation by equation: each written once, as a function of
plain floats that returns floats or tuples.

No function here indexes a work array, allocates, or calls anything but
:mod:`math` and :mod:`.fmath`; modes are selects (:func:`fmath.where`), not
branches. The drivers in :mod:`.blocked` load a sample's numbers, call these
and store the results: the lane-blocked sweep driver for 16 samples at a time
(LLVM vectorises the loops, since everything here is inlined and
branch-free), the trace driver for one. They are written under the rules of
a ``numba.cuda`` device function (no allocation, no arrays, no Python objects,
only :mod:`math` and the select and bit-cast primitives of :mod:`.fmath`);
those primitives are numba intrinsics registered for the CPU target today, so a
GPU driver would register the same three for CUDA and reuse this module.

Section numbers refer to docs/SPEC.md.
"""
import math

from .fmath import atan, clamp, powr, sign, sincos, tanh, update, where
from .jit import ijit, jit
from .layout import (
    DER_LEVANT,
    DER_MODEL,
    DIV_ALT,
    DIV_NONE,
    DIV_NONFINITE,
    DIV_PHI,
    DIV_THETA,
    K_LINEAR_SMC,
    K_NTSMC_NO_DO,
    K_PID,
    M_CH,
    M_CH_STRIDE,
    M_DIV_BY,
    M_DIV_CH,
    M_DIVERGED,
    M_FEASIBLE,
    M_FINAL_E,
    M_MAX_E,
    M_MAX_E_LATE,
    M_MAX_OMEGA,
    M_MAX_POS,
    M_MAX_POS_LATE,
    M_MAX_TW,
    M_MAX_U,
    M_RMS_DT_LATE,
    M_RMS_E,
    M_RMS_E_LATE,
    M_RMS_POS,
    M_RMS_POS_LATE,
    M_RMS_U,
    M_SAT,
    M_SETTLE,
    M_T_DIV,
    M_T_END,
    M_TV_U,
    PATH_CIRCLE,
    PATH_FIGURE8,
    PATH_HELIX,
    PATH_WAYPOINTS,
    RK_CONSTANT,
    RK_QUINTIC,
    RK_RAMP,
    RK_SINE,
    RK_STEP,
    SW_SAT,
    SW_SIGN,
)

_NAN = math.nan


# --------------------------------------------------------------------------
# §2, §10: disturbances
# --------------------------------------------------------------------------
@ijit
def harmonic_stages(amp, s0, c0, ch, sh, cdt, sdt):
    """amp·sin(ω t + φ) at the RK4 stage times t_n, t_n + dt/2 and t_n + dt,
    from s0, c0 = sin, cos(ω t_n + φ) and the rotations ch, sh = cos, sin(ω dt/2)
    and cdt, sdt = cos, sin(ω dt) (exact angle addition)."""
    return amp * s0, amp * (s0 * ch + c0 * sh), amp * (s0 * cdt + c0 * sdt)


@ijit
def with_step(d, t, step, t_step):
    """d plus the step disturbance once t reaches t_step (§10)."""
    return update((step != 0.0) & (t >= t_step), d + step, d)


# --------------------------------------------------------------------------
# §1: plant (paper eq. 7)
# --------------------------------------------------------------------------
@ijit
def attitude_rhs(phid, thetad, psid, omr, a1, a2, a3, a4, a5, b1, b2, b3,
                 u2, u3, u4, d1, d2, d3, m1, m2, m3):
    """φ̇, φ̈, θ̇, θ̈, ψ̇, ψ̈: the rotational rows of eq. 7 with the mismatched
    disturbances d on the kinematic rows and the matched m on the input rows."""
    return (phid + d1,
            a1 * thetad * psid - a2 * thetad * omr + b1 * u2 + m1,
            thetad + d2,
            a3 * phid * psid + a4 * phid * omr + b2 * u3 + m2,
            psid + d3,
            a5 * phid * thetad + b3 * u4 + m3)


@ijit
def translational_rhs(xd, yd, zd, sphi, cphi, sth, cth, spsi, cpsi, u1m, u1mg, g,
                      d4, m4, drag, ax, ay, az, wx=0.0, wy=0.0, wz=0.0):
    """ż, z̈, ẋ, ẍ, ẏ, ÿ of eq. 7 (U1/m = ``u1m``, U1/(m g) = ``u1mg``), with the
    optional translational drag on the air-relative velocity, −A·(v − v_wind)/m
    (§10, §14; ``ax`` = Ax/m ..., ``wx`` .. ``wz`` the air's velocity; with no
    wind v − 0 is v exactly, so the drag of §10 bit for bit).

    z̈ is written g (cφ cθ U1/(m g) − 1): exactly −g with no thrust and within
    an ulp of g of 0 at hover (U1 = m g, level; U1/(m g) is U1 times the
    reciprocal 1/(m g), itself rounded), which −g + cφ cθ U1/m does not
    guarantee."""
    zdd = g * (cphi * cth * u1mg - 1.0) + m4
    xdd = (cphi * sth * cpsi + sphi * spsi) * u1m
    ydd = (cphi * sth * spsi - sphi * cpsi) * u1m
    return (zd + d4, where(drag, zdd - az * (zd - wz), zdd),
            xd, where(drag, xdd - ax * (xd - wx), xdd),
            yd, where(drag, ydd - ay * (yd - wy), ydd))


# --------------------------------------------------------------------------
# §3: disturbance observer (Chen 2004); §4: Levant differentiator
# --------------------------------------------------------------------------
@ijit
def observer_rhs(x1, x2, z0, z1, w, k1, k2):
    """ż = (A − K C) z + A K x1 − K (C K x1 + x2) with A = [[0, ω], [−ω, 0]],
    C = [1, 0], K = [k1, k2]ᵀ, which gives ė = (A − KC) e for e = ξ − ξ̂
    whatever the plant does."""
    ckx = k1 * x1 + x2          # C K x1 + x2
    return (-k1 * z0 + w * z1 + w * k2 * x1 - k1 * ckx,
            -(w + k2) * z0 - w * k1 * x1 - k2 * ckx)


@ijit
def dhat_of(z0, x1, k1):
    """d̂ = C ξ̂ = z0 + k1 x1 (§3)."""
    return z0 + k1 * x1


@ijit
def levant_v0(r0, r1, f, lam0):
    """v0 = −λ0 |r0 − f|^(1/2) sign(r0 − f) + r1, the derivative estimate (§4)."""
    e = r0 - f
    return -lam0 * math.sqrt(abs(e)) * sign(e) + r1


@ijit
def levant_rhs(r0, r1, f, lam0, lam1):
    """ṙ0 = v0, ṙ1 = −λ1 sign(r0 − f): Levant's first-order differentiator on f."""
    return levant_v0(r0, r1, f, lam0), -lam1 * sign(r0 - f)


@ijit
def dhat_rate(mode, levant, z1, x1, w, k2):
    """The law's estimate of dd̂/dt (control.derivative): Levant's v0, the
    exogenous model's C A ξ̂ = ω (z1 + k2 x1), or 0 (§4)."""
    return where(mode == DER_LEVANT, levant, where(mode == DER_MODEL, w * (z1 + k2 * x1), 0.0))


# --------------------------------------------------------------------------
# §5, §10: the control laws
# --------------------------------------------------------------------------
@ijit
def sig_powers_53(r):
    """sig^(5/3)(v) = r^5 and sig^(1/3)(v) = r from r = cbrt(v) (p/q = 5/3;
    the caller takes the cube root, see blocked._loop_law1)."""
    r2 = r * r
    return r2 * r2 * r, r


@ijit
def sig_powers(v, pq, two_m_pq):
    """sig^(p/q)(v) and sig^(2 − p/q)(v) for any p/q, sig^a(y) = sign(y)|y|^a."""
    av = abs(v)
    sv = sign(v)
    return sv * powr(av, pq), sv * powr(av, two_m_pq)


@ijit
def switch_sign_sat(s, mode, inv_bl):
    """sw(s) for sign(s) and sat(s/Φ); 0 for tanh (see :func:`switch_tanh`)."""
    x = s * inv_bl
    return where(mode == SW_SIGN, sign(s), where(mode == SW_SAT, clamp(x, -1.0, 1.0), 0.0))


@ijit
def switch_tanh(s, inv_bl):
    """sw(s) = tanh(s/Φ)."""
    return tanh(s * inv_bl)


@ijit
def ntsmc_surface(e1, inv_beta, sig_pq):
    """The nonsingular terminal sliding variable s = e1 + (1/β) sig^(p/q)(v) (§5)."""
    return e1 + inv_beta * sig_pq


@ijit
def baseline_surface(kind, e1, v, lsmc_c):
    """The sliding variable of the baselines (§10): c·e1 + v for the linear
    SMC, e1 (reported) for PID."""
    return where(kind == K_PID, e1, lsmc_c * e1 + v)


@ijit
def ntsmc_bracket(a, sig_2m, ddhat, rdd, sw, beta, qp, gain_l):
    """B of the DO-based NTSMC (and of it without observer), u = −B/b (§5, §11):
    a + β (q/p) sig^(2−p/q)(v) + (dd̂/dt − r̈) + L sw(s). With a constant
    reference r̈ = 0 and dd̂/dt − 0 is dd̂/dt exactly: §5's law, bit for bit."""
    return a + beta * qp * sig_2m + (ddhat - rdd) + gain_l * sw


@ijit
def baseline_bracket(kind, a, a0, v, e1, e2, ddhat, rdd, sw, gain_l, lsmc_c, kp, ki, kd, integral):
    """B of the baselines (§10, §11), u = −B/b, with e1 = x1 − r, e2 = x2 − ṙ
    and v = x2 + d̂ − ṙ:

    * linear_smc: a + c v + (dd̂/dt − r̈) + L sw(s), which gives
      ṡ = c (d − d̂) − L sw(s) + (dd̂/dt error);
    * pid: a0 + kp e1 + ki ∫e1 + kd e2 − r̈, i.e. u = (ν − a0)/b with
      ν = r̈ − (kp e1 + ki ∫e1 + kd e2) and a0 = −g for altitude, 0 for the angles.

    With a constant reference (ṙ = r̈ = 0) both are §10's laws bit for bit.
    """
    return where(kind == K_PID, a0 + kp * e1 + ki * integral + kd * e2 - rdd,
                 a + lsmc_c * v + (ddhat - rdd) + gain_l * sw)


@ijit
def is_baseline(kind):
    """Whether a controller kind is one of the baselines (linear SMC, PID)."""
    return kind >= K_LINEAR_SMC


@ijit
def without_observer(kind, dhat, ddhat):
    """d̂ and dd̂/dt as the law sees them: 0 for ntsmc_no_observer."""
    off = kind == K_NTSMC_NO_DO
    return where(off, 0.0, dhat), where(off, 0.0, ddhat)


@ijit
def reported_dhat(kind, dhat):
    """The d̂ a controller reports (and the d − d̂ metric uses): 0 for PID."""
    return where(kind == K_PID, 0.0, dhat)


@ijit
def pid_integral(integral, e1, period, saturated, imax):
    """∫e1 advanced by one control period, frozen while a rotor is clipped and
    clamped to ±imax (conditional integration, §10)."""
    return where(saturated, integral, clamp(integral + e1 * period, -imax, imax))


@ijit
def roll_pitch_yaw_a(phid, thetad, psid, omr, a1, a2, a3, a4, a5):
    """a(x) of the roll, pitch and yaw channels (§5)."""
    return (a1 * thetad * psid - a2 * thetad * omr,
            a3 * phid * psid + a4 * phid * omr,
            a5 * phid * thetad)


# --------------------------------------------------------------------------
# §11: references
# --------------------------------------------------------------------------
@ijit
def quintic(x, inv_dur):
    """σ(x) = 10x³ − 15x⁴ + 6x⁵ of the rest-to-rest move at x = τ/T clamped to
    [0, 1], and its time derivatives σ′/T, σ″/T² (zero at and past both ends)."""
    x = clamp(x, 0.0, 1.0)
    x2 = x * x
    om = 1.0 - x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)), 30.0 * x2 * om * om * inv_dur,
            60.0 * x * om * (1.0 - 2.0 * x) * inv_dur * inv_dur)


@ijit
def reference(kind, t, r0, amp, rate, omega, t0, inv_dur):
    """(r, ṙ, r̈) of one channel's reference at time t (§11), τ = t − start:

    * constant: r0;
    * step: r0 + A·[τ >= 0] (ṙ = r̈ = 0: the step has no feed-forward);
    * ramp: r0 + rate·max(τ, 0);
    * sine: r0 + A sin(ω τ);
    * quintic: r0 + A σ(x), x = clamp(τ/T, 0, 1), σ = 10x³ − 15x⁴ + 6x⁵,
      whose first and second derivatives vanish at both ends.
    """
    tau = t - t0
    on = tau >= 0.0
    sn, cs = sincos(omega * tau)
    sig, dsig, ddsig = quintic(tau * inv_dur, inv_dur)
    r = where(kind == RK_STEP, r0 + where(on, amp, 0.0),
              where(kind == RK_RAMP, r0 + rate * where(on, tau, 0.0),
                    where(kind == RK_SINE, r0 + amp * sn,
                          where(kind == RK_QUINTIC, r0 + amp * sig, r0))))
    rd = where(kind == RK_RAMP, where(on, rate, 0.0),
               where(kind == RK_SINE, amp * omega * cs,
                     where(kind == RK_QUINTIC, amp * dsig, 0.0)))
    rdd = where(kind == RK_SINE, -amp * omega * omega * sn,
                where(kind == RK_QUINTIC, amp * ddsig, 0.0))
    return where(kind == RK_CONSTANT, r0, r), rd, rdd


# --------------------------------------------------------------------------
# §12: the outer position loop
# --------------------------------------------------------------------------
@ijit
def path_reference(path, t, x0, y0, radius, omega, leg):
    """(x_r, ẋ_r, ẍ_r, y_r, ẏ_r, ÿ_r) of the x–y path at time t (§12), from the
    origin (x0, y0): hover; circle and helix x0 + R(cos ωt − 1), y0 + R sin ωt;
    figure-eight x0 + R sin ωt, y0 + (R/2) sin 2ωt; waypoints: the square
    (0,0) → (R,0) → (R,R) → (0,R) → (0,0), one quintic leg per quarter period."""
    sn, cs = sincos(omega * t)
    s2 = 2.0 * sn * cs                  # sin 2ωt, cos 2ωt
    c2 = cs * cs - sn * sn
    rw = radius * omega
    rw2 = rw * omega
    u = t / leg
    k = float(int(u))                   # legs completed (t >= 0)
    side = k - 4.0 * float(int(0.25 * k))
    q0, q1, q2 = quintic(u - k, 1.0 / leg)
    l0, l1, l2, l3 = side == 0.0, side == 1.0, side == 2.0, side == 3.0
    circ = (path == PATH_CIRCLE) | (path == PATH_HELIX)
    fig = path == PATH_FIGURE8
    wp = path == PATH_WAYPOINTS
    wx = where(l0, q0, where(l1, 1.0, where(l2, 1.0 - q0, 0.0)))
    wy = where(l0, 0.0, where(l1, q0, where(l2, 1.0, 1.0 - q0)))
    wxd = where(l0, q1, where(l2, -q1, 0.0))
    wyd = where(l1, q1, where(l3, -q1, 0.0))
    wxdd = where(l0, q2, where(l2, -q2, 0.0))
    wydd = where(l1, q2, where(l3, -q2, 0.0))
    xr = where(circ, radius * (cs - 1.0), where(fig, radius * sn, where(wp, radius * wx, 0.0)))
    xd = where(circ, -rw * sn, where(fig, rw * cs, where(wp, radius * wxd, 0.0)))
    xdd = where(circ, -rw2 * cs, where(fig, -rw2 * sn, where(wp, radius * wxdd, 0.0)))
    yr = where(circ, radius * sn, where(fig, 0.5 * radius * s2, where(wp, radius * wy, 0.0)))
    yd = where(circ, rw * cs, where(fig, rw * c2, where(wp, radius * wyd, 0.0)))
    ydd = where(circ, -rw2 * sn, where(fig, -2.0 * rw2 * s2, where(wp, radius * wydd, 0.0)))
    return x0 + xr, xd, xdd, y0 + yr, yd, ydd


@ijit
def tilt_command(ax, ay, spsi, cpsi, g, max_tilt):
    """Roll and pitch that point the thrust at the desired horizontal
    acceleration (ax, ay) at yaw ψ (§12; from ẍ, ÿ of §1 with the altitude law
    holding U1 cos φ cos θ = m g): θ_d = atan((ax cψ + ay sψ)/g),
    φ_d = atan(cos θ_d (ax sψ − ay cψ)/g), each clamped to ±max_tilt."""
    tt = (ax * cpsi + ay * spsi) / g
    theta = atan(tt)
    cth = 1.0 / math.sqrt(abs(1.0 + tt * tt))   # abs: LLVM then uses the vector sqrt
    phi = atan(cth * (ax * spsi - ay * cpsi) / g)
    return clamp(phi, -max_tilt, max_tilt), clamp(theta, -max_tilt, max_tilt)


@ijit
def command_filter(x, v, u, wf, e, h):
    """One step h of the critically damped filter ẍ = ω_f² (u − x) − 2 ω_f ẋ
    with u held (§12), exactly: with ε = x − u and E = exp(−ω_f h),
    ε ← (ε + (v + ω_f ε) h) E, v ← (v − ω_f (v + ω_f ε) h) E."""
    eps = x - u
    k = v + wf * eps
    return u + (eps + k * h) * e, (v - wf * k * h) * e


@ijit
def filter_acceleration(x, v, u, wf):
    """ẍ of the command filter: ω_f² (u − x) − 2 ω_f ẋ."""
    return wf * wf * (u - x) - 2.0 * wf * v


# --------------------------------------------------------------------------
# §1, §10: rotors
# --------------------------------------------------------------------------
@ijit
def clip_w(w, lo, hi):
    """One squared speed clipped to [lo, hi]; 1 if it was clipped."""
    return where(w < lo, lo, where(w > hi, hi, w)), where((w < lo) | (w > hi), 1, 0)


@ijit
def allocate(u1, u2, u3, u4, inv_k, inv_b, lo, hi):
    """Commanded U → squared rotor speeds through the exact inverse of
    :func:`rotor_inputs` (nominal k, b), clipped to [lo, hi]. Returns
    ``(w1, w2, w3, w4, saturated)``."""
    s = u1 * inv_k          # w1 + w2 + w3 + w4
    dd = u4 * inv_b         # (w2 + w4) − (w1 + w3)
    even = 0.5 * (s + dd)   # w2 + w4
    odd = 0.5 * (s - dd)    # w1 + w3
    w4, c4 = clip_w(0.5 * (even + u2 * inv_k), lo, hi)
    w2, c2 = clip_w(0.5 * (even - u2 * inv_k), lo, hi)
    w3, c3 = clip_w(0.5 * (odd + u3 * inv_k), lo, hi)
    w1, c1 = clip_w(0.5 * (odd - u3 * inv_k), lo, hi)
    return w1, w2, w3, w4, (c1 + c2 + c3 + c4) > 0


@ijit
def rotor_inputs(w1, w2, w3, w4, k, b):
    """U1 [N], U2, U3, U4 [N·m] from squared rotor speeds (§1)."""
    return (k * (w1 + w2 + w3 + w4), k * (w4 - w2), k * (w3 - w1),
            b * (w2 + w4 - w1 - w3))


@ijit
def speed(w):
    """Ω from Ω² (>= 0). Written sqrt(|w|), the same number, so that LLVM sees
    no negative argument and may use the vector square root instead of libm's."""
    return math.sqrt(abs(w))


@ijit
def omega_r(w1, w2, w3, w4):
    """Ωr = Ω2 + Ω4 − Ω1 − Ω3 from squared speeds."""
    return speed(w2) + speed(w4) - speed(w1) - speed(w3)


@ijit
def lagged(omega, target, lag, first):
    """A rotor speed after one step of the first-order motor lag,
    Ω ← Ω_cmd + λ (Ω − Ω_cmd), λ = exp(−dt/τ); Ω_cmd itself at the first step."""
    return where(first, target, target + lag * (omega - target))


# --------------------------------------------------------------------------
# §7: online metrics and the end-of-run rules
# --------------------------------------------------------------------------
@ijit
def metric_step(e, u, dtl, n, live, late, first, band,
                max_e, e_last, sum_e2, last_out, max_u, sum_u2, tv_u, u_prev, late_e2, late_dt2,
                max_e_late):
    """One channel's running sums after step n (error e on the true state, the
    applied input u, dtl = d − d̂); nothing changes for a sample no longer live.
    Returns the eleven sums in the order they are passed."""
    ae = abs(e)
    au = abs(u)
    return (update(live & (ae > max_e), ae, max_e),
            update(live, ae, e_last),
            update(live, sum_e2 + e * e, sum_e2),
            update(live & (ae >= band), float(n), last_out),
            update(live & (au > max_u), au, max_u),
            update(live, sum_u2 + u * u, sum_u2),
            update(live & (not first), tv_u + abs(u - u_prev), tv_u),
            update(live, u, u_prev),
            update(live & late, late_e2 + e * e, late_e2),
            update(live & late, late_dt2 + dtl * dtl, late_dt2),
            update(live & late & (ae > max_e_late), ae, max_e_late))


@ijit
def position_metric_step(live, late, ex, ey, ez, psum, psum_late, pmax, pmax_late):
    """The 3-D position error |p − p_r| after a step (§12): its running sum of
    squares, over the second half too, and its maxima."""
    e2 = ex * ex + ey * ey + ez * ez
    e = math.sqrt(abs(e2))
    return (update(live, psum + e2, psum), update(live & late, psum_late + e2, psum_late),
            update(live & (e > pmax), e, pmax), update(live & late & (e > pmax_late), e, pmax_late))


@ijit
def diverged(acc, phi, theta, z, z_ref, max_angle, max_alt_err):
    """The divergence test on y_{n+1} (§7): a non-finite state (acc, the sum of
    its entries), |φ| or |θ| at sim.max_angle, or |z − ref| past sim.max_alt_error."""
    return ((not math.isfinite(acc)) | (abs(phi) >= max_angle) | (abs(theta) >= max_angle)
            | (abs(z - z_ref) > max_alt_err))


@jit
def divergence_code(acc, phi, theta, z, z_ref, max_angle, max_alt_err):
    """Which test of :func:`diverged` fired on y_{n+1}, as a ``layout.DIV_*``
    code: a non-finite state (acc) first, else, of the limits passed, the one
    passed by the largest ratio |value| / limit (ties: φ, θ, altitude), the
    test ``simulate`` names (SPEC §7). Evaluated once, at divergence."""
    if not math.isfinite(acc):
        return DIV_NONFINITE
    code = DIV_NONE
    best = -1.0
    r = abs(phi) / max_angle
    if abs(phi) >= max_angle and r > best:
        code, best = DIV_PHI, r
    r = abs(theta) / max_angle
    if abs(theta) >= max_angle and r > best:
        code, best = DIV_THETA, r
    r = abs(z - z_ref) / max_alt_err
    if abs(z - z_ref) > max_alt_err and r > best:
        code, best = DIV_ALT, r
    return code


@ijit
def actuator_step(live, w1, w2, w3, w4, tw, max_w2, max_tw):
    """The running maxima of the actuator demand after a step (SPEC §7):
    the largest squared rotor speed of the command in force (after the rotor
    limits, before the motor lag) and the largest applied U1/(m g). A NaN
    (a diverging sample) never raises a maximum."""
    a = where(w1 > w2, w1, w2)
    b = where(w3 > w4, w3, w4)
    wm = where(a > b, a, b)
    return (update(live & (wm > max_w2), wm, max_w2),
            update(live & (tw > max_tw), tw, max_tw))


@jit
def finish_position(m, n_eval, n_late, psum, psum_late, pmax, pmax_late):
    """The 3-D position error metrics (§12) into the metric row ``m``."""
    m[M_MAX_POS] = pmax
    m[M_RMS_POS] = math.sqrt(psum / n_eval)
    m[M_MAX_POS_LATE] = pmax_late if n_late > 0 else _NAN
    m[M_RMS_POS_LATE] = math.sqrt(psum_late / n_late) if n_late > 0 else _NAN


@jit
def finish_global(m, diverged_, n_eval, n_sat, dt, max_w2, max_tw, tw_limit, div_by, div_ch):
    """Divergence flag, time, test (``div_by``, a DIV_* code) and channel
    (``div_ch``, −1: none), rotor-saturation fraction, the actuator
    demand and the last evaluated time into the metric row ``m``, from the
    ``n_eval`` steps evaluated (t_0 .. t_{n_eval−1}; a sample that diverged at
    step n was evaluated n times). Returns that last time."""
    m[M_DIVERGED] = 1.0 if diverged_ else 0.0
    m[M_T_DIV] = n_eval * dt if diverged_ else _NAN
    m[M_DIV_BY] = div_by if diverged_ else 0.0
    m[M_DIV_CH] = div_ch if diverged_ and div_ch >= 0.0 else _NAN
    m[M_SAT] = n_sat / n_eval
    m[M_MAX_OMEGA] = math.sqrt(max_w2)
    m[M_MAX_TW] = max_tw
    m[M_FEASIBLE] = 1.0 if max_tw <= tw_limit else 0.0
    t_last = (n_eval - 1) * dt
    m[M_T_END] = t_last
    return t_last


@jit
def finish_channel(m, j, diverged_, n_eval, n_late, t_last, n_total, dt, max_e, sum_e2,
                   late_e2, late_dt2, max_u, sum_u2, tv_u, e_last, last_out, max_e_late):
    """Channel j's metrics from its sums over the evaluated steps (``n_late``
    of them in the second half); ``last_out`` is the last step outside the
    settling band (−1: never), so the channel settled unless that is the last
    step or the sample diverged."""
    b = M_CH + j * M_CH_STRIDE
    m[b + M_MAX_E] = max_e
    m[b + M_RMS_E] = math.sqrt(sum_e2 / n_eval)
    m[b + M_RMS_E_LATE] = math.sqrt(late_e2 / n_late) if n_late > 0 else _NAN
    m[b + M_MAX_E_LATE] = max_e_late if n_late > 0 else _NAN
    m[b + M_RMS_DT_LATE] = math.sqrt(late_dt2 / n_late) if n_late > 0 else _NAN
    m[b + M_MAX_U] = max_u
    m[b + M_RMS_U] = math.sqrt(sum_u2 / n_eval)
    m[b + M_TV_U] = tv_u / t_last if t_last > 0.0 else 0.0
    if diverged_:
        m[b + M_FINAL_E] = _NAN
        m[b + M_SETTLE] = _NAN
    else:
        m[b + M_FINAL_E] = e_last
        m[b + M_SETTLE] = _NAN if last_out == n_total else (last_out + 1) * dt
