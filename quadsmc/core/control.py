"""DO-based nonsingular terminal sliding-mode law (SPEC.md §5; paper eqs. 23–28,
51–68) and the baselines it is compared with, evaluated at each control update
and held until the next (ZOH).

Per channel, with e1 = x1 − x1_ref, v = x2 + d̂ and sig^a(y) = sign(y)|y|^a::

    s = e1 + (1/β) sig^(p/q)(v)
    u = −(1/b) [ a + β (q/p) sig^(2−p/q)(v) + ḋ̂ + L·sw(s) ]

which makes ṡ = (d − d̂) − ρ L sw(s) + ρ(ḋ̂_true − ḋ̂), ρ = (p/(βq))|v|^(p/q−1).
"""
import math

import numpy as np

from .dynamics import dhat_of, levant_v0, measured, sign
from .jit import jit
from .layout import (
    D_CA1, D_CA2, D_CA3, D_CA4, D_CA5, D_CB1, D_CB2, D_CB3, D_CH, D_CH_STRIDE,
    D_CM, D_DERIVATIVE, D_G, D_KIND, D_SWITCHING, DC_LSMC_C, DC_PID_IMAX, DC_PID_KD,
    DC_PID_KI, DC_PID_KP, K_LINEAR_SMC, K_NTSMC_NO_DO, K_PID, DC_2MPQ, DC_BETA, DC_INV_BETA,
    DC_INV_BL, DC_IS53, DC_K2, DC_L, DC_LAM0, DC_OOMEGA, DC_PQ, DC_QP, DC_REF,
    DER_LEVANT, DER_MODEL, DIF, N_CH, O_DHAT, O_S, O_U, OBS, SW_SAT, SW_SIGN, X_PHI, X_PHID, X_PSID,
    X_THETA, X_THETAD,
)


@jit
def switching(s, mode, inv_bl):
    """sw(s): sign(s), sat(s/Φ) or tanh(s/Φ) (mode numbers in core/layout.py)."""
    if mode == SW_SIGN:
        return sign(s)
    x = s * inv_bl
    if mode == SW_SAT:
        if x > 1.0:
            return 1.0
        if x < -1.0:
            return -1.0
        return x
    return math.tanh(x)


@jit
def dhat_derivative(y, c, j, dhat):
    """The law's estimate of dd̂/dt: Levant's v0, the model's C A ξ̂, or 0."""
    mode = c[D_DERIVATIVE]
    o = D_CH + j * D_CH_STRIDE
    if mode == DER_LEVANT:
        return levant_v0(y[DIF + 2 * j], y[DIF + 2 * j + 1], dhat, c[o + DC_LAM0])
    if mode == DER_MODEL:
        # C A ξ̂ = ω ξ̂_2 with ξ̂_2 = z1 + k2 x1
        return c[o + DC_OOMEGA] * (y[OBS + 2 * j + 1] + c[o + DC_K2] * measured(y, c, 2 * j))
    return 0.0


@jit
def _sig_powers(v, c, o):
    """sig^(p/q)(v) and sig^(2 − p/q)(v) (cube roots when p/q = 5/3)."""
    if c[o + DC_IS53] != 0.0:
        # p/q = 5/3: sig^(5/3)(v) = cbrt(v)^5, sig^(1/3)(v) = cbrt(v)
        r = np.cbrt(v)
        r2 = r * r
        return r2 * r2 * r, r
    av = abs(v)
    sv = sign(v)
    return sv * av ** c[o + DC_PQ], sv * av ** c[o + DC_2MPQ]


@jit
def channel_law(y, c, j, a, b, mem):
    """Sliding variable s (the error, for PID), input u and d̂ for channel j,
    given its a(x) and b(x) from the measured state.

    ``control.kind`` (layout.CONTROLLERS):

    * do_ntsmc — SPEC §5: s = e1 + (1/β) sig^(p/q)(v), v = x2 + d̂,
      u = −[a + β(q/p) sig^(2−p/q)(v) + dd̂/dt + L sw(s)] / b.
    * ntsmc_no_observer — the same law with d̂ = 0 and dd̂/dt = 0.
    * linear_smc — s = c e1 + v, u = −[a + c v + dd̂/dt + L sw(s)] / b, which
      gives ṡ = c (d − d̂) − L sw(s) + (dd̂/dt error): the same observer with
      the conventional linear surface.
    * pid — ν = −(kp e1 + ki ∫e1 + kd x2), u = (ν − a₀)/b with a₀ = −g for
      altitude (gravity and tilt compensation) and 0 for the angles; the
      integral (``mem[j]``) is frozen while the rotors are clipped and
      clamped to ±pid_imax (anti-windup).
    """
    o = D_CH + j * D_CH_STRIDE
    kind = c[D_KIND]
    x1 = measured(y, c, 2 * j)
    x2 = measured(y, c, 2 * j + 1)
    e1 = x1 - c[o + DC_REF]
    if kind == K_PID:
        nu = -(c[o + DC_PID_KP] * e1 + c[o + DC_PID_KI] * mem[j] + c[o + DC_PID_KD] * x2)
        a0 = -c[D_G] if j == 3 else 0.0
        return e1, (nu - a0) / b, 0.0
    if kind == K_NTSMC_NO_DO:
        dhat = 0.0
        ddhat = 0.0
    else:
        dhat = dhat_of(y, c, j)
        ddhat = dhat_derivative(y, c, j, dhat)
    v = x2 + dhat
    if kind == K_LINEAR_SMC:
        cl = c[o + DC_LSMC_C]
        s = cl * e1 + v
        sw = switching(s, c[D_SWITCHING], c[o + DC_INV_BL])
        return s, -(a + cl * v + ddhat + c[o + DC_L] * sw) / b, dhat
    sig_pq, sig_2m = _sig_powers(v, c, o)
    s = e1 + c[o + DC_INV_BETA] * sig_pq
    sw = switching(s, c[D_SWITCHING], c[o + DC_INV_BL])
    u = -(a + c[o + DC_BETA] * c[o + DC_QP] * sig_2m + ddhat + c[o + DC_L] * sw) / b
    return s, u, dhat


@jit
def pid_integrate(y, c, mem, period, saturated):
    """Advance the PID integrals by one control period (conditional
    integration: frozen while the rotors are clipped; clamped to ±pid_imax)."""
    if saturated:
        return
    for j in range(N_CH):
        o = D_CH + j * D_CH_STRIDE
        acc = mem[j] + (measured(y, c, 2 * j) - c[o + DC_REF]) * period
        lim = c[o + DC_PID_IMAX]
        mem[j] = min(lim, max(-lim, acc))


@jit
def control_law(y, c, omr_prev, mem, out):
    """All four channels. Writes out[O_U:O_U + 4] = U1..U4 (commanded),
    out[O_S + j] = s and out[O_DHAT + j] = d̂ of channel j. ``omr_prev`` is the Ωr of the speeds applied until now;
    ``mem`` holds the PID integrals. Angles and rates are the measured ones."""
    phid = measured(y, c, X_PHID)
    thetad = measured(y, c, X_THETAD)
    psid = measured(y, c, X_PSID)
    # roll → U2
    s, u, dh = channel_law(
        y, c, 0, c[D_CA1] * thetad * psid - c[D_CA2] * thetad * omr_prev, c[D_CB1], mem)
    out[O_U + 1] = u
    out[O_S + 0] = s
    out[O_DHAT + 0] = dh
    # pitch → U3
    s, u, dh = channel_law(
        y, c, 1, c[D_CA3] * phid * psid + c[D_CA4] * phid * omr_prev, c[D_CB2], mem)
    out[O_U + 2] = u
    out[O_S + 1] = s
    out[O_DHAT + 1] = dh
    # yaw → U4
    s, u, dh = channel_law(y, c, 2, c[D_CA5] * phid * thetad, c[D_CB3], mem)
    out[O_U + 3] = u
    out[O_S + 2] = s
    out[O_DHAT + 2] = dh
    # altitude → U1, b = cos φ cos θ / m (Assumption 2 keeps it > 0)
    b_alt = math.cos(measured(y, c, X_PHI)) * math.cos(measured(y, c, X_THETA)) / c[D_CM]
    s, u, dh = channel_law(y, c, 3, -c[D_G], b_alt, mem)
    out[O_U + 0] = u
    out[O_S + 3] = s
    out[O_DHAT + 3] = dh
