"""Elementary functions that LLVM can vectorise: no call, no branch.

The lane loops of core/blocked.py run the same arithmetic for 16 samples at a
time; a call to libm (``math.sin``, ``math.log`` ...) inside such a loop keeps
it scalar. Here are the functions the closed loop needs, written with selects
(:func:`where`) and bit casts so that the loop vectoriser turns them into
``<N x double>`` code:

* :func:`sincos` — FreeBSD msun's kernels after a Cody–Waite reduction,
  within 2 ulp of libm for ``|x| <= TRIG_LIMIT`` (callers redo larger
  arguments with libm);
* :func:`cbrt` — within 1 ulp of libm (the p/q = 5/3 powers of SPEC §5);
* :func:`log`, :func:`exp` — FreeBSD ``e_log.c``/``e_exp.c`` without their
  branches, within 1 ulp of libm;
* :func:`powr` — ``|v|**a`` as ``exp(a·log|v|)`` (relative error about
  ``|a·log|v||`` ulp: 20 ulp for |v| ~ 1e-6 and a = 7/5);
* :func:`tanh` — from ``expm1`` by Kahan's ``(u − 1)·y/log u`` (a few ulp);
* :func:`atan` — Cephes ``atan.c`` with its branches as selects (about 1 ulp;
  the tilt commands of the position loop, SPEC §12).

:func:`where` is a select without a branch; :func:`update` the same for a
value stored back where its third operand was loaded from (see its docstring).

Every function gives the same bits in the vector loop and in scalar code
(fastmath stays off and fused multiply-adds are explicit, :func:`fma`), so a
sample's numbers do not depend on which lane, or which path, computes it.
"""
import math

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .jit import DISABLED, ijit

#: |x| up to which :func:`sincos` reduces exactly (fn * PIO2_1 exact for |fn| < 2**20).
TRIG_LIMIT = 1.0e6

if DISABLED:  # pragma: no cover - plain-Python debugging mode
    def f2i(x):
        return int(np.float64(x).view(np.int64))

    def i2f(i):
        return float(np.int64(i).view(np.float64))

    def where(cond, a, b):
        return a if cond else b

    update = where

    def fma(a, b, c):   # not fused: debugging only
        return a * b + c

    to_int = int
    to_float = float
else:
    def _bitcast(src, dst):
        """An intrinsic reinterpreting the bits of a ``src`` as a ``dst`` (an
        LLVM bitcast: free, vectorises)."""
        @intrinsic
        def cast(typingctx, x):
            if x != src:
                return None

            def codegen(context, builder, signature, args):
                return builder.bitcast(args[0], context.get_value_type(dst))
            return dst(src), codegen
        return cast

    f2i = _bitcast(types.float64, types.int64)   # the bits of a float64 as an int64
    i2f = _bitcast(types.int64, types.float64)   # the float64 whose bits are an int64

    def _select(typingctx, cond, a, b, freeze):
        """The typing and code of :func:`where` and :func:`update`: one LLVM
        ``select``, its third operand passed through ``freeze`` if asked."""
        ty = typingctx.unify_types(a, b)
        if ty is None or not isinstance(cond, types.Boolean):
            return None

        def codegen(context, builder, signature, args):
            c = context.is_true(builder, cond, args[0])
            x = context.cast(builder, args[1], a, ty)
            y = context.cast(builder, args[2], b, ty)
            if freeze:      # llvmlite's builder has no freeze; its generic instruction prints as one
                y = cgutils.ir.Instruction(builder.block, y.type, "freeze", [y])
                builder._insert(y)
            return builder.select(c, x, y)
        return ty(cond, a, b), codegen

    @intrinsic
    def where(typingctx, cond, a, b):
        """``a if cond else b`` as one LLVM ``select``: no branch for the loop
        vectoriser to if-convert (numba lowers a conditional expression, ``and``
        and ``or`` to branches, which it does not always flatten)."""
        return _select(typingctx, cond, a, b, False)

    @intrinsic
    def update(typingctx, cond, a, b):
        """``where(cond, a, b)`` for a value ``b`` loaded from the place the
        result is stored to: ``b`` passes through an LLVM ``freeze`` (the same
        value, never poison here) so that the code generator does not turn
        the store of ``select(cond, a, load p)`` to ``p`` into a masked store
        (``vmaskmovpd``, several cycles each on AMD Zen)."""
        return _select(typingctx, cond, a, b, True)

    @intrinsic
    def to_int(typingctx, x):
        """``int(x)`` of a float64 as one LLVM ``fptosi`` (truncation toward 0).
        numba's own ``int()`` and ``float()`` are calls to helpers, which LLVM
        inlines too late to vectorise a loop where they sit a few inlined
        functions deep (a channel law of quadsmc.laws that takes a cube root)."""
        if x != types.float64:
            return None

        def codegen(context, builder, signature, args):
            return builder.fptosi(args[0], context.get_value_type(types.int64))
        return types.int64(x), codegen

    @intrinsic
    def to_float(typingctx, i):
        """``float(i)`` of an int64 as one LLVM ``sitofp`` (see :func:`to_int`)."""
        if i != types.int64:
            return None

        def codegen(context, builder, signature, args):
            return builder.sitofp(args[0], context.get_value_type(types.float64))
        return types.float64(i), codegen

    @intrinsic
    def fma(typingctx, a, b, c):
        """a·b + c rounded once (llvm.fma): the same bits in vector and scalar
        code, unlike the contraction that fastmath would allow anywhere."""
        if not all(isinstance(x, types.Float) for x in (a, b, c)):
            return None

        def codegen(context, builder, signature, args):
            return builder.fma(*[context.cast(builder, v, t, types.float64)
                                 for v, t in zip(args, (a, b, c))])
        return types.float64(a, b, c), codegen


@ijit
def sign(x):
    """sign with sign(0) = sign(NaN) = 0, as the paper's sign function."""
    return where(x > 0.0, 1.0, where(x < 0.0, -1.0, 0.0))


@ijit
def clamp(x, lo, hi):
    """min(hi, max(lo, x)) as selects."""
    return where(x < lo, lo, where(x > hi, hi, x))


# FreeBSD msun k_sin.c / k_cos.c minimax coefficients on [-pi/4, pi/4]
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
# e_rem_pio2.c: 2/pi and pi/2 in three 33-bit pieces
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_RNDMAGIC = 6755399441055744.0  # 1.5 * 2**52: x + M - M rounds x to an integer


@ijit
def sincos(x):
    """(sin x, cos x) within 2 ulp of libm for |x| <= TRIG_LIMIT; NaN for ±inf, NaN.

    Cody–Waite reduction by the nearest multiple fn of pi/2 (whose low bits, the
    quadrant, are read from the rounding constant's mantissa), then FreeBSD's
    ``__kernel_sin``/``__kernel_cos`` and a quadrant swap by selects.
    """
    t = fma(x, _INVPIO2, _RNDMAGIC)
    fn = t - _RNDMAGIC
    q = f2i(t) & 3
    r = fma(-fn, _PIO2_3, fma(-fn, _PIO2_2, fma(-fn, _PIO2_1, x)))
    z = r * r
    w = z * z
    rs = fma(z * w, fma(z, _S6, _S5), fma(z, fma(z, _S4, _S3), _S2))
    s = fma(z * r, fma(z, rs, _S1), r)
    rc = fma(z, fma(z, fma(z, _C3, _C2), _C1), (w * w) * fma(z, fma(z, _C6, _C5), _C4))
    hz = 0.5 * z
    w1 = 1.0 - hz
    c = w1 + fma(z, rc, (1.0 - w1) - hz)
    odd = (q & 1) != 0
    sn = where(odd, c, s)
    cs = where(odd, s, c)
    return where((q & 2) != 0, -sn, sn), where(((q + 1) & 2) != 0, -cs, cs)


_RCBRT_MAGIC = 0x553EF0FF289DD794   # bits of a first guess of a**(-1/3)
_TINY = 2.0 ** -1000
_UP = 2.0 ** 300                    # scales a tiny argument into the normal range...
_DOWN = 2.0 ** -100                 # ...and its cube root back


@ijit
def cbrt(v):
    """Real cube root within 1 ulp of libm ``cbrt``, without division or call.

    y ≈ a^(-1/3) from the exponent bits (3.5 % off), three Newton steps
    y ← y (4 − a y³)/3 (quadratic: 3.5e-2 → 2.7e-10), then c = a y² and one
    Newton step on c using y² for 1/(3c²). ±0, ±inf and NaN are returned as is.
    """
    a = abs(v)
    tiny = a < _TINY
    a_s = where(tiny, a * _UP, a)
    y = i2f(_RCBRT_MAGIC - to_int(to_float(f2i(a_s)) * (1.0 / 3.0)))
    y = y * fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y = y * fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y = y * fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y2 = y * y
    c = a_s * y2
    c = fma(-fma(c * c, c, -a_s) * (1.0 / 3.0), y2, c)
    c = where(tiny, c * _DOWN, c)
    return where((a > 0.0) & (a < math.inf), math.copysign(c, v), v)


# FreeBSD msun e_log.c
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_TWO54 = 2.0 ** 54
_MIN_NORMAL = 2.2250738585072014e-308
_MANT = 0x000FFFFFFFFFFFFF
_SQRT2_ROUND = 0x95F64 << 32      # carries into bit 52 when the mantissa is >= sqrt(2)
_BIT52 = 1 << 52
_EXP_ONE = 0x3FF << 52


@ijit
def log(x):
    """Natural logarithm within 1 ulp of libm (e_log.c's reduction to
    [√2/2, √2) and its polynomial, without branches); log 0 = −inf,
    log of a negative number or NaN = NaN, log inf = inf."""
    sub = x < _MIN_NORMAL
    xs = where(sub, x * _TWO54, x)
    ix = f2i(xs)
    k = (ix >> 52) - 1023 - where(sub, 54, 0)
    m = ix & _MANT
    i = (m + _SQRT2_ROUND) & _BIT52
    xr = i2f(m | (i ^ _EXP_ONE))      # x or x/2 in [√2/2, √2)
    k = k + (i >> 52)
    f = xr - 1.0
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    dk = to_float(k)
    y = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    y = where(x == math.inf, x, y)
    y = where(x == 0.0, -math.inf, y)
    return where((x < 0.0) | (x != x), math.nan, y)


# FreeBSD msun e_exp.c
_INVLN2 = 1.44269504088896338700e+00
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_EXP_HI = 7.09782712893383973096e+02    # exp overflows above
_EXP_LO = -7.45133219101941108420e+02   # and is 0 below
_TWOM1000 = 2.0 ** -1000


@ijit
def exp(x):
    """e**x within 1 ulp of libm (e_exp.c's reduction x = k ln2 + r and its
    rational approximation, without branches; subnormal results by a second
    scaling); overflow gives inf, underflow 0, NaN stays NaN."""
    xc = where(x > _EXP_HI, 0.0, where(x < _EXP_LO, 0.0, x))
    xc = where(xc != xc, 0.0, xc)
    t = fma(xc, _INVLN2, _RNDMAGIC)
    kf = t - _RNDMAGIC
    k = f2i(t) - f2i(_RNDMAGIC)
    hi = xc - kf * _LN2_HI
    lo = kf * _LN2_LO
    r = hi - lo
    tt = r * r
    c = r - tt * (_P1 + tt * (_P2 + tt * (_P3 + tt * (_P4 + tt * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    low = k < -1021
    big = k > 1023
    ks = where(low, k + 1000, where(big, k - 1, k))
    y = i2f(f2i(y) + (ks << 52))
    y = where(low, y * _TWOM1000, where(big, y * 2.0, y))
    y = where(x > _EXP_HI, math.inf, where(x < _EXP_LO, 0.0, y))
    return where(x != x, x, y)


@ijit
def powr(a, b):
    """a**b for a >= 0 as exp(b·log a) (0**b = 0 for b > 0); see the module
    docstring for its accuracy."""
    return where(a == 0.0, 0.0, exp(b * log(a)))


@ijit
def tanh(x):
    """tanh x from expm1(−2|x|) (Kahan: (u − 1)·y / log u with u = e**y, exact
    where u rounds to 1 or u − 1 to −1); ±1 beyond |x| = 22, NaN stays NaN."""
    y = -2.0 * abs(x)
    u = exp(y)
    um1 = u - 1.0
    lu = log(u)
    em1 = where(u == 1.0, y, where(um1 == -1.0, -1.0, (um1 * y) / where(lu == 0.0, 1.0, lu)))
    th = -em1 / (2.0 + em1)
    return where(x != x, x, math.copysign(th, x))


# Cephes atan.c (S. L. Moshier): reduction by tan(3π/8) and 0.66, then a
# rational approximation P(z)/Q(z) of degree 4/5 in z = x².
_T3P8 = 2.41421356237309504880
_MOREBITS = 6.123233995736765886130e-17
_AP0, _AP1, _AP2, _AP3, _AP4 = (-8.750608600031904122785e-01, -1.615753718733365076637e+01,
                                -7.500855792314704667340e+01, -1.228866684490136173410e+02,
                                -6.485021904942025371773e+01)
_AQ0, _AQ1, _AQ2, _AQ3, _AQ4 = (2.485846490142306297962e+01, 1.650270098316988542046e+02,
                                4.328810604912902668951e+02, 4.853903996359136964868e+02,
                                1.945506571482613964425e+02)


@ijit
def atan(x):
    """arctan x, within about 1 ulp of libm; NaN for NaN, ±π/2 for ±inf."""
    a = abs(x)
    big = a > _T3P8
    mid = (a > 0.66) & (not big)
    safe = where(big, a, 1.0)
    r = where(big, -1.0 / safe, where(mid, (a - 1.0) / (a + 1.0), a))
    y0 = where(big, 0.5 * math.pi, where(mid, 0.25 * math.pi, 0.0))
    extra = where(big, _MOREBITS, where(mid, 0.5 * _MOREBITS, 0.0))
    z = r * r
    p = (((_AP0 * z + _AP1) * z + _AP2) * z + _AP3) * z + _AP4
    q = ((((z + _AQ0) * z + _AQ1) * z + _AQ2) * z + _AQ3) * z + _AQ4
    t = y0 + ((r * (z * p / q) + r) + extra)
    return where(x < 0.0, -t, t)
