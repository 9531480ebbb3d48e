"""Counter-based random numbers for the kernel: deterministic per (seed,
stream, counter), independent of batch composition, chunking and threads.

SplitMix64 (Steele, Lea & Flood 2014) finalises a 64-bit key built from the
three integers; uniforms take its top 53 bits, Gaussians come from the
Box–Muller transform of two uniforms.
"""
import math

import numpy as np

from .jit import jit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0


@jit
def mix64(z):
    """SplitMix64's finaliser (uint64 -> uint64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@jit
def uniform(seed, stream, counter):
    """A uniform number in (0, 1) from three whole numbers (floats allowed)."""
    k = mix64(np.uint64(seed) * _GOLDEN + np.uint64(stream))
    k = mix64(k ^ (np.uint64(counter) * _GOLDEN))
    return ((k >> _S11) + np.uint64(1)) * _TWO53 * (1.0 - _TWO53)


@jit
def gaussian(seed, stream, counter):
    """A standard normal number (Box–Muller on two counter-based uniforms)."""
    u1 = uniform(seed, 2 * stream, counter)
    u2 = uniform(seed, 2 * stream + 1, counter)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
