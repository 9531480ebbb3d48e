"""Laws the tests load by MODULE:NAME and PATH.py:NAME (tests/test_laws.py)."""
import math

from quadsmc.laws import law


@law("blows_up", params=[("t_bad", 1e9, "s", "pos", "time from which roll's u is inf")])
def blows_up(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """A PD law whose roll u turns inf at t_bad (the non-finite rule)."""
    u = -(a + 4.0 * (x2 - rd) + 4.0 * (x1 - r)) / b
    bad = (ch == 0) & (t >= p[0])
    return (math.inf if bad else u), x1 - r, ()
