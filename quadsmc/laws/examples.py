"""Channel laws shipped with quadsmc, written through the law interface
(SPEC §13) as a user would write them.

* :data:`ntsmc` — the built-in DO-based NTSMC (SPEC §5, sign switching),
  computed exactly as the built-in computes it: bit for bit the metrics of
  ``control.kind = do_ntsmc`` (tests/test_laws.py holds it there), so that it
  is the template to copy for a variant of the paper's law.
* :data:`super_twisting` — the super-twisting algorithm on the same
  nonsingular terminal surface, with the disturbance observer.
* :data:`integral_smc` — an integral sliding mode with a boundary layer, a
  law of another family (the surface integrates the error).

Each uses the disturbance observer's d̂ and the estimate of its rate the
sample's ``control.derivative`` names, as the built-in laws do.
"""
import math

from ..core.fmath import cbrt, clamp, sign, where
from .declare import law

ALT = 3     # the altitude channel: b = cos φ cos θ / m varies; the angles' b are constants


@law("ntsmc", params=[
    ("nt_beta", 2.0, "-", "pos", "sliding-surface gain beta (as gain.<ch>.beta)"),
    ("nt_L", 2.0, "-", "pos", "switching gain L (as gain.<ch>.L)")])
def ntsmc(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """The DO-based NTSMC of SPEC §5 and §11 with the paper's exponent
    p/q = 5/3 and sign switching: s = e1 + (1/β) sig^(5/3)(v), v = x2 + d̂ − ṙ,
    u = −[a + β (3/5) sig^(1/3)(v) + (dd̂/dt − r̈) + L sign(s)] / b.

    Written in the built-in's order of operations: both powers from one cube
    root, 1/b for the angles (a product, as the built-in's precomputed
    reciprocal) and a division for altitude. (The built-in takes other p/q
    through exp and log in a loop of its own that only blocks needing it
    run; a law computes every lane alike, so this one keeps the paper's.)"""
    beta, gain = p
    v = x2 + dhat - rd
    c = cbrt(v)
    c2 = c * c
    s = (x1 - r) + (1.0 / beta) * (c2 * c2 * c)
    bracket = a + beta * (3.0 / 5.0) * c + (ddhat - rdd) + gain * sign(s)
    u = where(ch == ALT, -bracket / b, -bracket * (1.0 / b))
    return u, s, ()


@law("super_twisting", state=1, params=[
    ("st_beta", 2.0, "-", "pos", "sliding-surface gain beta of s = e1 + (1/beta) sig^(5/3)(v)"),
    ("st_k1", 2.1213203435596424, "-", "pos",
     "gain k1 of -k1 |s|^(1/2) sign(s) (default 1.5 sqrt(C), C = 2: Levant's choice)"),
    ("st_k2", 2.2, "1/s", "pos",
     "gain k2 of the integral term, zeta' = -k2 sign(s) (default 1.1 C, C = 2)")])
def super_twisting(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """The super-twisting algorithm on the NTSMC's surface (SPEC §13.4), the
    paper's p/q = 5/3, v = x2 + d̂ − ṙ, s = e1 + (1/β) sig^(5/3)(v):
    u = −[a + β (3/5) sig^(1/3)(v) + (dd̂/dt − r̈) + k1 |s|^(1/2) sign(s) − ζ] / b,
    ζ ← ζ − k2 T sign(s) at each update (T the control period; ζ(0) = 0).

    The continuous term replaces the NTSMC's L sign(s) and ζ integrates the
    discontinuity, so u itself is continuous (Levant 1993). For a residual
    perturbation of the s-loop with |ρ̇| ≤ C, k2 > C and
    k1² ≥ 4 C (k2 + C)/(k2 − C) suffice (Levant 1993); Moreno & Osorio (2012)
    give a strict Lyapunov function for the same family of conditions."""
    beta, k1, k2 = p
    zeta = z[0]
    v = x2 + dhat - rd
    c = cbrt(v)
    c2 = c * c
    s = (x1 - r) + (1.0 / beta) * (c2 * c2 * c)
    ss = sign(s)
    w = k1 * math.sqrt(abs(s)) * ss - zeta
    bracket = a + beta * (3.0 / 5.0) * c + (ddhat - rdd) + w
    return -bracket / b, s, (zeta - k2 * period * ss,)


@law("integral_smc", state=1, params=[
    ("is_c1", 4.0, "1/s", "pos", "surface weight c1 of e1 in s = v + c1 e1 + c0 int(e1)"),
    ("is_c0", 4.0, "1/s^2", "pos", "surface weight c0 of the integral (c1 = 4, c0 = 4: a "
     "double pole at -2 on the surface)"),
    ("is_L", 2.0, "-", "pos", "switching gain L"),
    ("is_phi", 0.05, "-", "pos", "boundary layer Phi of sat(s/Phi)")])
def integral_smc(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """An integral sliding mode (SPEC §13.4): with v = x2 + d̂ − ṙ ≈ ė1 and
    σ = ∫e1 (z[0], advanced e1·T at each update, frozen while the last
    command clipped a rotor),
    s = v + c1 e1 + c0 σ,
    u = −[a + (dd̂/dt − r̈) + c1 v + c0 e1 + L sat(s/Φ)] / b,
    so that ṡ = −L sat(s/Φ) + (estimation errors): on s = 0 the error obeys
    ë1 + c1 ė1 + c0 e1 = 0."""
    c1, c0, gain, phi = p
    sigma = z[0]
    e1 = x1 - r
    v = x2 + dhat - rd
    s = v + c1 * e1 + c0 * sigma
    bracket = a + (ddhat - rdd) + c1 * v + c0 * e1 + gain * clamp(s / phi, -1.0, 1.0)
    return -bracket / b, s, (where(sat, sigma, sigma + e1 * period),)
