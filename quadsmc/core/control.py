"""DO-based nonsingular terminal sliding-mode law (SPEC.md §5; paper eqs. 23–28,
51–68), evaluated once per step at the step's start and held over it (ZOH).

Per channel, with e1 = x1 − x1_ref, v = x2 + d̂ and sig^a(y) = sign(y)|y|^a::

    s = e1 + (1/β) sig^(p/q)(v)
    u = −(1/b) [ a + β (q/p) sig^(2−p/q)(v) + ḋ̂ + L·sw(s) ]

which makes ṡ = (d − d̂) − ρ L sw(s) + ρ(ḋ̂_true − ḋ̂), ρ = (p/(βq))|v|^(p/q−1).
"""
import math

import numpy as np

from .dynamics import dhat_of, levant_v0, sign
from .jit import jit
from .layout import (
    D_CA1, D_CA2, D_CA3, D_CA4, D_CA5, D_CB1, D_CB2, D_CB3, D_CH, D_CH_STRIDE,
    D_CM, D_DERIVATIVE, D_G, D_SWITCHING, DC_2MPQ, DC_BETA, DC_INV_BETA,
    DC_INV_BL, DC_IS53, DC_K2, DC_L, DC_LAM0, DC_OOMEGA, DC_PQ, DC_QP, DC_REF,
    DER_LEVANT, DER_MODEL, DIF, OBS, SW_SAT, SW_SIGN, X_PHI, X_PHID, X_PSID,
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
        return c[o + DC_OOMEGA] * (y[OBS + 2 * j + 1] + c[o + DC_K2] * y[2 * j])
    return 0.0


@jit
def channel_law(y, c, j, a, b):
    """Sliding variable s and input u for channel j given its a(x) and b(x)."""
    o = D_CH + j * D_CH_STRIDE
    x1 = y[2 * j]
    x2 = y[2 * j + 1]
    dhat = dhat_of(y, c, j)
    ddhat = dhat_derivative(y, c, j, dhat)
    v = x2 + dhat
    if c[o + DC_IS53] != 0.0:
        # p/q = 5/3: sig^(5/3)(v) = cbrt(v)^5, sig^(1/3)(v) = cbrt(v)
        r = np.cbrt(v)
        r2 = r * r
        sig_pq = r2 * r2 * r
        sig_2m = r
    else:
        av = abs(v)
        sv = sign(v)
        sig_pq = sv * av ** c[o + DC_PQ]
        sig_2m = sv * av ** c[o + DC_2MPQ]
    s = (x1 - c[o + DC_REF]) + c[o + DC_INV_BETA] * sig_pq
    sw = switching(s, c[D_SWITCHING], c[o + DC_INV_BL])
    u = -(a + c[o + DC_BETA] * c[o + DC_QP] * sig_2m + ddhat + c[o + DC_L] * sw) / b
    return s, u, dhat


@jit
def control_law(y, c, omr_prev, out):
    """All four channels. Writes out[0:4] = U1..U4 (commanded), out[4:8] = s,
    out[8:12] = d̂. ``omr_prev`` is the Ωr of the speeds applied until now."""
    phid = y[X_PHID]
    thetad = y[X_THETAD]
    psid = y[X_PSID]
    # roll → U2
    s, u, dh = channel_law(
        y, c, 0, c[D_CA1] * thetad * psid - c[D_CA2] * thetad * omr_prev, c[D_CB1])
    out[1] = u
    out[4] = s
    out[8] = dh
    # pitch → U3
    s, u, dh = channel_law(
        y, c, 1, c[D_CA3] * phid * psid + c[D_CA4] * phid * omr_prev, c[D_CB2])
    out[2] = u
    out[5] = s
    out[9] = dh
    # yaw → U4
    s, u, dh = channel_law(y, c, 2, c[D_CA5] * phid * thetad, c[D_CB3])
    out[3] = u
    out[6] = s
    out[10] = dh
    # altitude → U1, b = cos φ cos θ / m (Assumption 2 keeps it > 0)
    s, u, dh = channel_law(
        y, c, 3, -c[D_G], math.cos(y[X_PHI]) * math.cos(y[X_THETA]) / c[D_CM])
    out[0] = u
    out[7] = s
    out[11] = dh
