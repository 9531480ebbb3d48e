"""fmath's select helpers: :func:`update` is :func:`where` with a frozen third
operand, so it must give the same bits for every input, in scalar code and in
a vectorised lane loop that stores its result back over that operand (the
pattern it exists for: a running metric kept unless a condition holds)."""
import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quadsmc.core.fmath import update, where
from quadsmc.core.noise import exact_float, uniform_keyed

#: float64 values including the ones a select must carry unchanged: signed
#: zeros, infinities and NaNs with their payloads
_SPECIAL = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-310, -5.0, 3.25,
                     np.frombuffer(np.uint64(0x7FF8_0000_0000_BEEF).tobytes())[0],
                     np.frombuffer(np.uint64(0xFFF8_0000_0000_0001).tobytes())[0]])


@numba.njit(cache=False)
def _lane_loop(w, x, c, use_update):
    """w[i] = update/where(c[i], x[i], w[i]) over 16 lanes and 4 rows, as the
    drivers' lane loops store a kept value."""
    for r in range(4):
        for l in range(16):
            i = r * 16 + l
            if use_update:
                w[i] = update(c[i] > 0.5, x[i], w[i])
            else:
                w[i] = where(c[i] > 0.5, x[i], w[i])


@numba.njit(cache=False)
def _scalar(c, a, b):
    return update(c, a, b), where(c, a, b)


def _bits(a):
    return np.asarray(a, dtype=np.float64).view(np.uint64)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(range(len(_SPECIAL))) | st.floats(allow_nan=True), min_size=64,
                max_size=64),
       st.lists(st.floats(allow_nan=True), min_size=64, max_size=64),
       st.lists(st.booleans(), min_size=64, max_size=64))
def test_update_keeps_the_bits_of_where_in_a_lane_loop(old, new, cond):
    old = np.array([_SPECIAL[v] if isinstance(v, int) else v for v in old])
    new = np.array(new, dtype=np.float64)
    c = np.array(cond, dtype=np.float64)
    expect = np.where(c > 0.5, new, old)          # the reference: NumPy's select
    w1, w2 = old.copy(), old.copy()
    _lane_loop(w1, new, c, True)
    _lane_loop(w2, new, c, False)
    np.testing.assert_array_equal(_bits(w1), _bits(expect))
    np.testing.assert_array_equal(_bits(w2), _bits(expect))


def test_update_in_scalar_code_carries_signed_zeros_and_nan_payloads():
    for a in _SPECIAL:
        for b in _SPECIAL:
            for c in (True, False):
                got_update, got_where = _scalar(c, a, b)
                want = a if c else b
                assert _bits(got_update) == _bits(want) == _bits(got_where)


@numba.njit(cache=False)
def _exact_floats(m, out):
    """exact_float over a lane loop (vectorised) of whole numbers."""
    for i in range(m.size):
        out[i] = exact_float(m[i])


@numba.njit(cache=False)
def _uniforms(keys, counters, out):
    for c in range(counters.size):
        for l in range(keys.size):
            out[c, l] = uniform_keyed(keys[l], counters[c])


def test_exact_float_is_numpys_conversion_up_to_2_to_the_53():
    edges = [0, 1, 2, 2**32 - 1, 2**32, 2**32 + 1, 2**52 - 1, 2**52, 2**52 + 1, 2**53 - 1, 2**53]
    m = np.concatenate([np.array(edges, dtype=np.uint64),
                        np.random.default_rng(3).integers(0, 2**53 + 1, 4096, dtype=np.uint64)])
    out = np.empty(m.size)
    _exact_floats(m, out)
    np.testing.assert_array_equal(_bits(out), _bits(m.astype(np.float64)))


def test_uniform_draws_are_splitmix64s_top_53_bits():
    """uniform_keyed against the same formula in NumPy's uint64 arithmetic:
    (mix64(key ^ (counter + 1) * golden) >> 11) + 1, times 2^-53 (1 - 2^-53)."""
    keys = np.random.default_rng(4).integers(0, 2**64 - 1, 16, dtype=np.uint64, endpoint=True)
    counters = np.arange(0, 2000, dtype=np.int64)
    out = np.empty((counters.size, keys.size))
    _uniforms(keys, counters, out)
    with np.errstate(over="ignore"):
        g = np.uint64(0x9E3779B97F4A7C15)
        z = keys[None, :] ^ ((counters[:, None].astype(np.uint64) + np.uint64(1)) * g)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    two53 = 1.0 / 2.0**53
    want = ((z >> np.uint64(11)) + np.uint64(1)).astype(np.float64) * two53 * (1.0 - two53)
    np.testing.assert_array_equal(_bits(out), _bits(want))
    assert out.min() > 0.0 and out.max() < 1.0
