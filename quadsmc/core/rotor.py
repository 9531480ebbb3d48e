"""Rotor map of Bouabdallah & Siegwart (SPEC.md §1) and its inverse.

``w_i = Ω_i²`` (rad²/s²). Forward: ``U1 = k Σw``, ``U2 = k(w4 − w2)``,
``U3 = k(w3 − w1)``, ``U4 = b(w2 + w4 − w1 − w3)``.
"""
import math

from .jit import jit


@jit
def rotor_inputs(w1, w2, w3, w4, k, b):
    """U1 [N], U2, U3, U4 [N·m] from squared rotor speeds."""
    return (k * (w1 + w2 + w3 + w4), k * (w4 - w2), k * (w3 - w1),
            b * (w2 + w4 - w1 - w3))


@jit
def rotor_speeds_squared(u1, u2, u3, u4, k, b):
    """Exact inverse of :func:`rotor_inputs` (no clipping)."""
    s = u1 / k          # w1 + w2 + w3 + w4
    dd = u4 / b         # (w2 + w4) − (w1 + w3)
    even = 0.5 * (s + dd)   # w2 + w4
    odd = 0.5 * (s - dd)    # w1 + w3
    w4 = 0.5 * (even + u2 / k)
    w2 = 0.5 * (even - u2 / k)
    w3 = 0.5 * (odd + u3 / k)
    w1 = 0.5 * (odd - u3 / k)
    return w1, w2, w3, w4


@jit
def clip_w(w, wmin2, wmax2):
    """Clip one squared speed to [max(0, Ω_min²), Ω_max²]; flag if clipped."""
    lo = wmin2 if wmin2 > 0.0 else 0.0
    if w < lo:
        return lo, True
    if w > wmax2:
        return wmax2, True
    return w, False


@jit
def command_speeds(u1, u2, u3, u4, k, b, wmin2, wmax2):
    """Commanded U → squared rotor speeds through the controller's (nominal)
    allocation, clipped to the limits. Returns ``(w1, w2, w3, w4, saturated)``."""
    w1, w2, w3, w4 = rotor_speeds_squared(u1, u2, u3, u4, k, b)
    w1, s1 = clip_w(w1, wmin2, wmax2)
    w2, s2 = clip_w(w2, wmin2, wmax2)
    w3, s3 = clip_w(w3, wmin2, wmax2)
    w4, s4 = clip_w(w4, wmin2, wmax2)
    return w1, w2, w3, w4, (s1 or s2 or s3 or s4)


@jit
def omega_r(w1, w2, w3, w4):
    """Ωr = Ω2 + Ω4 − Ω1 − Ω3 from squared speeds."""
    return math.sqrt(w2) + math.sqrt(w4) - math.sqrt(w1) - math.sqrt(w3)


@jit
def apply_rotors(u1, u2, u3, u4, k, b, wmin2, wmax2):
    """Commanded U → clipped rotor speeds → applied U and Ωr = Ω2+Ω4−Ω1−Ω3,
    with the same k, b for allocation and plant (no model error).

    Returns ``(U1, U2, U3, U4, omega_r, saturated)``.
    """
    w1, w2, w3, w4, sat = command_speeds(u1, u2, u3, u4, k, b, wmin2, wmax2)
    a1, a2, a3, a4 = rotor_inputs(w1, w2, w3, w4, k, b)
    return a1, a2, a3, a4, omega_r(w1, w2, w3, w4), sat
