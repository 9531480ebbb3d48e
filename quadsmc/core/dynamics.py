"""Right-hand sides of the augmented 28-state system (SPEC.md §1–4).

* :func:`plant_rhs` — eq. 7 of the paper (Bouabdallah & Siegwart model) with the
  mismatched disturbances d_j on the kinematic rows and the optional matched
  ones m_j on the input rows.
* :func:`observer_rhs` — Chen (2004) harmonic disturbance observer, SPEC §3.
* :func:`differentiator_rhs` — Levant (1998) first-order differentiator, §4.

All take the derived-constant vector ``c`` (core/derive.py) and write ``dy``.
"""
import math

from .jit import jit
from .layout import (
    D_AX, D_AY, D_AZ, D_DRAG, D_MEAS, DC_NOISE_AMP, DC_OMEGA2, DC_PHASE2, DC_STEP,
    DC_STEP_T, DC_TAU2, DC_TONE_P, DC_TONE_W, N_NOISE_TONES,
    D_A1, D_A2, D_A3, D_A4, D_A5, D_B1, D_B2, D_B3, D_CH, D_CH_STRIDE, D_G, D_M,
    DC_K1, DC_K2, DC_LAM0, DC_LAM1, DC_MAMP, DC_MOMEGA, DC_MPHASE, DC_OMEGA,
    DC_OOMEGA, DC_PHASE, DC_TAU, DIF, N_CH, OBS, X_PHI, X_PHID, X_PSI, X_PSID,
    X_THETA, X_THETAD, X_X, X_XD, X_Y, X_YD, X_Z, X_ZD,
)


@jit
def disturbance(t, c, j):
    """True mismatched disturbance d_j(t) (SPEC §2): τ sin(ω t + φ), plus the
    optional second harmonic, step and band-limited noise (each 0 by default,
    and then not evaluated)."""
    o = D_CH + j * D_CH_STRIDE
    d = c[o + DC_TAU] * math.sin(c[o + DC_OMEGA] * t + c[o + DC_PHASE])
    if c[o + DC_TAU2] != 0.0:
        d += c[o + DC_TAU2] * math.sin(c[o + DC_OMEGA2] * t + c[o + DC_PHASE2])
    if c[o + DC_STEP] != 0.0 and t >= c[o + DC_STEP_T]:
        d += c[o + DC_STEP]
    amp = c[o + DC_NOISE_AMP]
    if amp != 0.0:
        for k in range(N_NOISE_TONES):
            d += amp * math.sin(c[o + DC_TONE_W + k] * t + c[o + DC_TONE_P + k])
    return d


@jit
def matched_disturbance(t, c, j):
    """Optional matched disturbance on the input row (0 unless switched on)."""
    o = D_CH + j * D_CH_STRIDE
    amp = c[o + DC_MAMP]
    if amp == 0.0:
        return 0.0
    return amp * math.sin(c[o + DC_MOMEGA] * t + c[o + DC_MPHASE])


@jit
def plant_rhs(t, y, c, u1, u2, u3, u4, omr, dy):
    """Paper eq. 7 with disturbances: writes dy[0:12]."""
    phi = y[X_PHI]
    phid = y[X_PHID]
    theta = y[X_THETA]
    thetad = y[X_THETAD]
    psi = y[X_PSI]
    psid = y[X_PSID]
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    u1m = u1 / c[D_M]
    dy[X_PHI] = phid + disturbance(t, c, 0)
    dy[X_PHID] = (c[D_A1] * thetad * psid - c[D_A2] * thetad * omr + c[D_B1] * u2
                  + matched_disturbance(t, c, 0))
    dy[X_THETA] = thetad + disturbance(t, c, 1)
    dy[X_THETAD] = (c[D_A3] * phid * psid + c[D_A4] * phid * omr + c[D_B2] * u3
                    + matched_disturbance(t, c, 1))
    dy[X_PSI] = psid + disturbance(t, c, 2)
    dy[X_PSID] = c[D_A5] * phid * thetad + c[D_B3] * u4 + matched_disturbance(t, c, 2)
    dy[X_Z] = y[X_ZD] + disturbance(t, c, 3)
    # g (cφ cθ U1 / (m g) − 1): exactly 0 at hover (U1 = m·g, level) and exactly
    # −g with no thrust, which −g + cφ cθ U1/m does not guarantee in floating point.
    dy[X_ZD] = (c[D_G] * (cphi * cth * u1 / (c[D_M] * c[D_G]) - 1.0)
                + matched_disturbance(t, c, 3))
    dy[X_X] = y[X_XD]
    dy[X_XD] = (cphi * sth * cpsi + sphi * spsi) * u1m
    dy[X_Y] = y[X_YD]
    dy[X_YD] = (cphi * sth * spsi - sphi * cpsi) * u1m
    if c[D_DRAG] != 0.0:  # translational drag −A·v/m (Table 1's A_x, A_y, A_z)
        dy[X_XD] -= c[D_AX] * y[X_XD]
        dy[X_YD] -= c[D_AY] * y[X_YD]
        dy[X_ZD] -= c[D_AZ] * y[X_ZD]


@jit
def measured(y, c, k):
    """Plant state k as the controller and observers see it: the truth plus
    the measurement noise held over the step (0 unless noise.* is set)."""
    return y[k] + c[D_MEAS + k]


@jit
def dhat_of(y, c, j):
    """Disturbance estimate d̂_j = C ξ̂ = z0 + k1 x1 (SPEC §3), x1 measured."""
    o = D_CH + j * D_CH_STRIDE
    return y[OBS + 2 * j] + c[o + DC_K1] * measured(y, c, 2 * j)


@jit
def observer_rhs(y, c, j, dy):
    """ż = (A − K C) z + A K x1 − K (C K x1 + x2) for channel j (SPEC §3).

    With A = [[0, ω], [−ω, 0]], C = [1, 0] and K = [k1, k2]ᵀ this gives
    ė = (A − KC) e for e = ξ − ξ̂, whatever the plant does.
    """
    o = D_CH + j * D_CH_STRIDE
    w = c[o + DC_OOMEGA]
    k1 = c[o + DC_K1]
    k2 = c[o + DC_K2]
    x1 = measured(y, c, 2 * j)
    x2 = measured(y, c, 2 * j + 1)
    z0 = y[OBS + 2 * j]
    z1 = y[OBS + 2 * j + 1]
    ckx = k1 * x1 + x2          # C K x1 + x2
    dy[OBS + 2 * j] = -k1 * z0 + w * z1 + w * k2 * x1 - k1 * ckx
    dy[OBS + 2 * j + 1] = -(w + k2) * z0 - w * k1 * x1 - k2 * ckx


@jit
def sign(x):
    """sign with sign(0) = 0, as in the paper's sign function."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@jit
def levant_v0(r0, r1, f, lam0):
    """v0 = −λ0 |r0 − f|^(1/2) sign(r0 − f) + r1, the derivative estimate (§4)."""
    e = r0 - f
    return -lam0 * math.sqrt(abs(e)) * sign(e) + r1


@jit
def differentiator_rhs(y, c, j, dy):
    """Levant's first-order differentiator on f = d̂_j (SPEC §4)."""
    o = D_CH + j * D_CH_STRIDE
    f = dhat_of(y, c, j)
    r0 = y[DIF + 2 * j]
    r1 = y[DIF + 2 * j + 1]
    dy[DIF + 2 * j] = levant_v0(r0, r1, f, c[o + DC_LAM0])
    dy[DIF + 2 * j + 1] = -c[o + DC_LAM1] * sign(r0 - f)


@jit
def augmented_rhs(t, y, c, u1, u2, u3, u4, omr, dy):
    """The whole 28-state right-hand side with the inputs held (ZOH)."""
    plant_rhs(t, y, c, u1, u2, u3, u4, omr, dy)
    for j in range(N_CH):
        observer_rhs(y, c, j, dy)
        differentiator_rhs(y, c, j, dy)
