"""Counter-based random numbers for the kernel: deterministic per (seed,
stream, counter), independent of batch composition, chunking and threads.

SplitMix64 (Steele, Lea & Flood 2014) finalises a 64-bit key built from the
three integers; uniforms take its top 53 bits, Gaussians come from the
Box–Muller transform of two uniforms (SPEC.md §10). Everything is integer
arithmetic, :func:`fmath.log` and :func:`fmath.sincos`, so that a lane loop
drawing noise for 16 samples at once vectorises.
"""
import math

import numpy as np

from . import fmath
from .jit import ijit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0


@ijit
def mix64(z):
    """SplitMix64's finaliser (uint64 -> uint64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@ijit
def stream_key(seed, stream):
    """The key ``mix((seed + 1)·γ + stream)`` of one stream (see :func:`uniform`):
    a lane loop drawing from fixed streams may compute it once."""
    return mix64((np.uint64(seed) + np.uint64(1)) * _GOLDEN + np.uint64(stream))


_EXP52 = np.int64(0x4330000000000000)      # the bits of 2^52
_EXP84 = np.int64(0x4530000000000000)      # the bits of 2^84
_LOW32 = np.int64(0xFFFFFFFF)
_S32 = np.int64(32)
_P84P52 = 2.0 ** 84 + 2.0 ** 52


@ijit
def exact_float(m):
    """``float(m)`` of a whole number 0 <= m <= 2^53 (a uint64), the same
    value, from its bits: the high and low 32 bits placed in the mantissas of
    2^84 and 2^52, whose sum less 2^84 + 2^52 is m (the first subtraction is
    exact, and so is the sum, m being representable). AVX2 has no packed
    int64-to-double conversion: LLVM converts such a vector one lane at a
    time, the costliest step of a noise draw; these are packed integer ops."""
    i = np.int64(m)
    return ((fmath.i2f(_EXP84 | (i >> _S32)) - _P84P52)
            + fmath.i2f(_EXP52 | (i & _LOW32)))


@ijit
def uniform_keyed(key, counter):
    """The uniform number of a stream's ``key`` at ``counter`` (see :func:`uniform`)."""
    k = mix64(key ^ ((np.uint64(counter) + np.uint64(1)) * _GOLDEN))
    return exact_float((k >> _S11) + np.uint64(1)) * _TWO53 * (1.0 - _TWO53)


@ijit
def uniform(seed, stream, counter):
    """A uniform number in (0, 1) from three whole numbers (floats allowed).

    The key is ``mix((seed + 1)·γ + stream)`` and the number
    ``mix(key ⊕ (counter + 1)·γ)``: the ``+ 1`` keeps both arguments of the
    finaliser away from 0, its fixed point (without them, seed = stream =
    counter = 0 gave u = 2⁻⁵³ and a first Gaussian draw of −8.6 σ)."""
    return uniform_keyed(stream_key(seed, stream), counter)


@ijit
def gaussian_keyed(key1, key2, counter):
    """The Box–Muller pair of the streams whose keys are ``key1`` (the radius's
    uniform) and ``key2`` (the angle's): r cos θ, r sin θ (SPEC §10)."""
    u1 = uniform_keyed(key1, counter)
    u2 = uniform_keyed(key2, counter)
    r = math.sqrt(-2.0 * fmath.log(u1))
    sn, cs = fmath.sincos(2.0 * math.pi * u2)
    return r * cs, r * sn


@ijit
def gaussian_pair(seed, pair, counter):
    """Standard normal numbers of streams 2·pair and 2·pair + 1: the two
    halves, r cos θ and r sin θ, of one Box–Muller transform of
    U(seed, 2·pair, counter) and U(seed, 2·pair + 1, counter) (SPEC §10)."""
    return gaussian_keyed(stream_key(seed, 2 * pair), stream_key(seed, 2 * pair + 1), counter)
