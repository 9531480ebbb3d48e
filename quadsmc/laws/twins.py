"""The other three built-in laws written through the law interface (SPEC
§13), in the built-in's order of operations, with sign switching and the
paper's p/q = 5/3: tests/test_laws.py holds each to its ``control.kind``
bit for bit, so that the interface can say everything the built-in laws
say (the fourth, do_ntsmc, is ``quadsmc.laws.examples.ntsmc``). Not
imported by ``quadsmc.laws``; load them as ``quadsmc.laws.twins:NAME``.
"""
from ..core.fmath import cbrt, clamp, sign, where
from ..scenario.specs import SPECS
from .declare import law

ALT = 3


def _per_channel(name: str) -> dict:
    return {ch: SPECS[f"gain.{ch}.{name}"].default for ch in ("roll", "pitch", "yaw", "alt")}


@law("ntsmc_no_observer_twin", observer=False, params=[
    ("tw_beta", 2.0, "-", "pos", "as gain.<ch>.beta"), ("tw_L", 2.0, "-", "pos", "as gain.<ch>.L")])
def ntsmc_no_observer_twin(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """control.kind = ntsmc_no_observer: §5's law with d̂ = dd̂/dt = 0."""
    beta, gain = p
    v = x2 + 0.0 - rd
    c = cbrt(v)
    c2 = c * c
    s = (x1 - r) + (1.0 / beta) * (c2 * c2 * c)
    bracket = a + beta * (3.0 / 5.0) * c + (0.0 - rdd) + gain * sign(s)
    return where(ch == ALT, -bracket / b, -bracket * (1.0 / b)), s, ()


@law("linear_smc_twin", params=[
    ("tw_c", _per_channel("lsmc_c"), "1/s", "pos", "as gain.<ch>.lsmc_c"),
    ("tw_L2", 2.0, "-", "pos", "as gain.<ch>.L")])
def linear_smc_twin(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """control.kind = linear_smc (SPEC §10): s = c e1 + v,
    u = −[a + c v + (dd̂/dt − r̈) + L sign(s)] / b."""
    c, gain = p
    v = x2 + dhat - rd
    s = c * (x1 - r) + v
    bracket = a + c * v + (ddhat - rdd) + gain * sign(s)
    return where(ch == ALT, -bracket / b, -bracket * (1.0 / b)), s, ()


@law("pid_twin", state=1, observer=False, params=[
    ("tw_kp", _per_channel("pid_kp"), "1/s^2", "nonneg", "as gain.<ch>.pid_kp"),
    ("tw_ki", _per_channel("pid_ki"), "1/s^3", "nonneg", "as gain.<ch>.pid_ki"),
    ("tw_kd", _per_channel("pid_kd"), "1/s", "nonneg", "as gain.<ch>.pid_kd"),
    ("tw_imax", _per_channel("pid_imax"), "-", "pos", "as gain.<ch>.pid_imax")])
def pid_twin(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """control.kind = pid (SPEC §10): u = −(a0 + kp e1 + ki I + kd e2 − r̈)/b
    with a0 = −g for altitude and 0 for the angles; I advanced e1·T after the
    law, frozen while the previous command clipped a rotor, clamped to ±imax."""
    kp, ki, kd, imax = p
    integral = z[0]
    e1 = x1 - r
    e2 = x2 - rd
    a0 = where(ch == ALT, a, 0.0)
    bracket = a0 + kp * e1 + ki * integral + kd * e2 - rdd
    u = where(ch == ALT, -bracket / b, -bracket * (1.0 / b))
    return u, e1, (where(sat, integral, clamp(integral + e1 * period, -imax, imax)),)
