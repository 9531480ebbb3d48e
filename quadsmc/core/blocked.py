"""The lane-blocked batch driver: the metric row of ``batch.run_batch``, several
times faster (issue "Performance"). No traces: those keep the scalar kernel.

Samples run in blocks of ``LANES`` that share ``sim.dt`` and the horizon. A
block's working set is one flat array ``w``: structure of arrays, one row of
LANES values per quantity (state, RK4 sums, derived constants, metric sums),
indexed ``w[row * LANES + lane]``. Each part of a step is a loop over the lanes
whose body has no call, no allocation and no branch (selects through
:func:`_where`), so that LLVM vectorises it (``<4 x double>`` in ymm registers
on this machine; see benchmarks/blocked_notes.md). What that takes with numba:

* helpers used inside a lane loop are inlined at numba-IR level (``ijit``), and
  cube roots/sines are not nested below another such helper (the loop is then
  not vectorised);
* the lane count reaches the loops at run time (``nl``), else LLVM unrolls the
  16 iterations and, with numba's SLP vectoriser off, leaves them scalar;
* one flat array with constant row offsets, so that LLVM can prove that rows
  do not overlap (a 2-D view has run-time strides and too many checks).

The step is the scalar kernel's, equation for equation; it differs only in
rounding, from:

* ``sin``/``cos`` (:func:`_sincos`): FreeBSD's kernels after a Cody–Waite
  reduction, within 2 ulp of libm for ``|x| <= TRIG_LIMIT``. Beyond, libm: a
  fix-up loop for the disturbances, and for the attitude the lane's whole step
  is redone by the scalar ``rk4_step``.
* the disturbances at the RK4 stage times: sin and cos of ω t_n + φ once per
  step, then exact angle addition for t_n + h/2 and t_n + h (SPEC §2).
* ``cbrt`` (:func:`_cbrt`) for p/q = 5/3 (SPEC §5): a bit-level guess and
  division-free Newton steps, within 1 ulp of libm. Other p/q keep ``pow``.
* divisions by per-sample constants (b1..b3, k, b, m, m g) are products with
  reciprocals computed once; U1/m and U1/(m g) are formed once per step.

Modes are per-lane numbers as in the scalar kernel: sign/sat, the derivative
sources and the 5/3 test are selects; tanh and pow are fix-up loops that run
only in blocks having such a lane, and so are the matched and the step
disturbances. Rows
that use an extension this kernel lacks (see :func:`supported`) go to the
scalar kernel.

Phases: the blocks run ``PHASE`` steps at a time; between phases the lanes
still alive are packed into as few blocks as hold them (:func:`_compact`), so
that samples which diverged early stop costing time in blocks whose other
lanes live on, and a block whose lanes have all diverged stops.

Bit-reproducibility: a lane's arithmetic depends on its own row only (all of
its numbers are its column of the work array, which moves with it when lanes
are packed). The last block is padded with dead lanes (no scalar remainder
path), block-wide decisions (fix-ups, packing, the early exit once every lane
has diverged) never change a lane's numbers, and fastmath stays off (no FMA
contraction), so the vector and any scalar epilogue code give the same bits: a
row's metrics are the same alone, in any batch, at any position and on any
number of threads.
"""
import math

import numpy as np
from numba import types
from numba.extending import intrinsic

from .batch import finish_channel, finish_global, init_state, run_batch
from .derive import derive
from .integrate import rk4_scratch, rk4_step
from .jit import DISABLED, ijit, jit, pjit, prange
from .layout import (
    D_A1, D_A2, D_A3, D_A4, D_A5, D_B1, D_B2, D_B3, D_CA1, D_CA2, D_CA3, D_CA4,
    D_CA5, D_CB1, D_CB2, D_CB3, D_CH, D_CH_STRIDE, D_CM, D_DERIVATIVE, D_DT, D_G,
    D_AX, D_AY, D_AZ, D_DRAG, D_KD, D_KD_PLANT, D_KT, D_KT_PLANT, D_M,
    D_MAX_ALT_ERR, D_MAX_ANGLE, D_SWITCHING, D_WMAX2, D_WMIN2, DC_STEP, DC_STEP_T,
    DC_2MPQ, DC_BAND, DC_BETA, DC_INV_BETA, DC_INV_BL, DC_IS53, DC_K1, DC_K2,
    DC_L, DC_LAM0, DC_LAM1, DC_MAMP, DC_MOMEGA, DC_MPHASE, DC_OMEGA, DC_OOMEGA,
    DC_PHASE, DC_PQ, DC_QP, DC_REF, DC_TAU, DER_LEVANT, DER_MODEL, DIF, N_CH, N_DERIVED,
    N_METRICS, N_PARAMS, N_STATE, N_TRACE, OBS, P_DELAY, P_DT, P_EVERY, P_HORIZON,
    P_KIND, P_NOISE_ALT, P_NOISE_ANGLE, P_NOISE_RATE, P_NOISE_VZ, P_TAU_M, F_AMP2,
    F_NOISE_STD, K_DO_NTSMC, ch_col, SW_SAT, SW_SIGN, SW_TANH,
    X_PHI, X_PHID, X_PSI, X_PSID, X_THETA, X_THETAD, X_X, X_XD, X_Y, X_YD, X_Z,
    X_ZD,
)

#: Samples per block (8 and 32 were slower; see benchmarks/blocked_notes.md).
LANES = 16

#: |x| up to which :func:`_sincos` reduces exactly (fn * PIO2_1 exact for |fn| < 2**20).
TRIG_LIMIT = 1.0e6

# --------------------------------------------------------------------------
# Rows of a block's work array w (N_ROWS · LANES, flat); per channel j at row + j.
# --------------------------------------------------------------------------
R_Y = 0                        # state y_n
R_T = R_Y + N_STATE            # RK4 stage state
R_K = R_T + N_STATE            # k1 + 2 k2 + 2 k3 accumulated stage by stage
R_D = R_K + N_STATE            # the current stage's derivative
R_C = R_D + N_STATE            # derived constants (core/derive.py), one column per lane
R_ROT = R_C + N_DERIVED        # 4 j + (cos ωh/2, sin ωh/2, cos ωdt, sin ωdt)
R_MROT = R_ROT + 4 * N_CH      # the same for the matched disturbance
R_DIST = R_MROT + 4 * N_CH     # d_j(t_n)
R_TRIG = R_DIST + N_CH         # sin, cos of φ, θ, ψ at y_n
R_U = R_TRIG + 6               # applied U1..U4 over the step
R_OMR = R_U + 4                # Ωr of the applied speeds
R_DHAT = R_OMR + 1             # control-law intermediates
R_DDHAT = R_DHAT + N_CH
R_V = R_DDHAT + N_CH
R_SIGPQ = R_V + N_CH
R_SIG2M = R_SIGPQ + N_CH
R_S = R_SIG2M + N_CH
R_SW = R_S + N_CH
R_MAXE = R_SW + N_CH           # online metrics (as in batch.simulate_sample)
R_SUME2 = R_MAXE + N_CH
R_LATEE2 = R_SUME2 + N_CH
R_LATEDT2 = R_LATEE2 + N_CH
R_LASTOUT = R_LATEDT2 + N_CH
R_MAXU = R_LASTOUT + N_CH
R_SUMU2 = R_MAXU + N_CH
R_TVU = R_SUMU2 + N_CH
R_UPREV = R_TVU + N_CH
R_ELAST = R_UPREV + N_CH
R_NSAT = R_ELAST + N_CH        # steps with a rotor clipped
R_ALIVE = R_NSAT + 1           # 1 until the lane diverges
R_NDIV = R_ALIVE + 1           # step count at divergence, -1 if none
R_BAD = R_NDIV + 1             # 1: this step's attitude trig left TRIG_LIMIT
R_U1M = R_BAD + 1               # U1 / m over the step
R_U1MG = R_U1M + 1             # U1 / (m g) over the step
R_INV = R_U1MG + 1             # 1/b1, 1/b2, 1/b3, 1/m, 1/k, 1/b (controller's, nominal),
#                                1/m, 1/(m g) (plant's): divisions by constants become products
R_COMMIT = R_INV + 8           # 1: store y_{n+1} (live lane, trig in range)
R_ACC = R_COMMIT + 1           # left-to-right sum of y_{n+1} (finiteness test)
N_ROWS = R_ACC + 1
#: the disturbance array dd: d_j then m_j for each stage time (t_n, + h/2, + h)
DD_AT = 2 * N_CH * LANES


@ijit
def _ch(j):
    """Row of channel j's first derived constant."""
    return R_C + D_CH + j * D_CH_STRIDE


# --------------------------------------------------------------------------
# Vectorisable elementary functions.
# --------------------------------------------------------------------------
if DISABLED:  # pragma: no cover - plain-Python debugging mode
    def _f2i(x):
        return int(np.float64(x).view(np.int64))

    def _i2f(i):
        return float(np.int64(i).view(np.float64))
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

    _f2i = _bitcast(types.float64, types.int64)   # the bits of a float64 as an int64
    _i2f = _bitcast(types.int64, types.float64)   # the float64 whose bits are an int64

    @intrinsic
    def _where(typingctx, cond, a, b):
        """``a if cond else b`` as one LLVM ``select``: no branch for the loop
        vectoriser to if-convert (numba lowers a conditional expression, ``and``
        and ``or`` to branches, which it does not always flatten)."""
        ty = typingctx.unify_types(a, b)
        if ty is None or not isinstance(cond, types.Boolean):
            return None

        def codegen(context, builder, signature, args):
            c = context.is_true(builder, cond, args[0])
            return builder.select(c, context.cast(builder, args[1], a, ty),
                                  context.cast(builder, args[2], b, ty))
        return ty(cond, a, b), codegen

    @intrinsic
    def _fma(typingctx, a, b, c):
        """a·b + c rounded once (llvm.fma): the same bits in vector and scalar
        code, unlike the contraction that fastmath would allow anywhere."""
        if not all(isinstance(x, types.Float) for x in (a, b, c)):
            return None

        def codegen(context, builder, signature, args):
            return builder.fma(*[context.cast(builder, v, t, types.float64)
                                 for v, t in zip(args, (a, b, c))])
        return types.float64(a, b, c), codegen

if DISABLED:  # pragma: no cover
    def _where(cond, a, b):
        return a if cond else b

    def _fma(a, b, c):   # not fused: debugging only
        return a * b + c


@ijit
def _sign(x):
    """sign with sign(0) = sign(NaN) = 0, as dynamics.sign."""
    return _where(x > 0.0, 1.0, _where(x < 0.0, -1.0, 0.0))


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
def _sincos(x):
    """(sin x, cos x) within 2 ulp of libm for |x| <= TRIG_LIMIT; NaN for ±inf, NaN.

    Cody–Waite reduction by the nearest multiple fn of pi/2 (whose low bits, the
    quadrant, are read from the rounding constant's mantissa), then FreeBSD's
    ``__kernel_sin``/``__kernel_cos`` and a quadrant swap by selects.
    """
    t = _fma(x, _INVPIO2, _RNDMAGIC)
    fn = t - _RNDMAGIC
    q = _f2i(t) & 3
    r = _fma(-fn, _PIO2_3, _fma(-fn, _PIO2_2, _fma(-fn, _PIO2_1, x)))
    z = r * r
    w = z * z
    rs = _fma(z * w, _fma(z, _S6, _S5), _fma(z, _fma(z, _S4, _S3), _S2))
    s = _fma(z * r, _fma(z, rs, _S1), r)
    rc = _fma(z, _fma(z, _fma(z, _C3, _C2), _C1), (w * w) * _fma(z, _fma(z, _C6, _C5), _C4))
    hz = 0.5 * z
    w1 = 1.0 - hz
    c = w1 + _fma(z, rc, (1.0 - w1) - hz)
    odd = (q & 1) != 0
    sn = _where(odd, c, s)
    cs = _where(odd, s, c)
    return _where((q & 2) != 0, -sn, sn), _where(((q + 1) & 2) != 0, -cs, cs)


_RCBRT_MAGIC = 0x553EF0FF289DD794   # bits of 2**(1364/3 - ...) : guess of a**(-1/3)
_TINY = 2.0 ** -1000
_UP = 2.0 ** 300                    # scales a tiny argument into the normal range...
_DOWN = 2.0 ** -100                 # ...and its cube root back


@ijit
def _cbrt(v):
    """Real cube root within 1 ulp of libm ``cbrt``, without division or call.

    y ≈ a^(-1/3) from the exponent bits (3.5 % off), three Newton steps
    y ← y (4 − a y³)/3 (quadratic: 3.5e-2 → 2.7e-10), then c = a y² and one
    Newton step on c using y² for 1/(3c²). ±0, ±inf and NaN are returned as is.
    """
    a = abs(v)
    tiny = a < _TINY
    a_s = _where(tiny, a * _UP, a)
    y = _i2f(_RCBRT_MAGIC - int(float(_f2i(a_s)) * (1.0 / 3.0)))
    y = y * _fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y = y * _fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y = y * _fma(-a_s, y * y * y, 4.0) * (1.0 / 3.0)
    y2 = y * y
    c = a_s * y2
    c = _fma(-_fma(c * c, c, -a_s) * (1.0 / 3.0), y2, c)
    c = _where(tiny, c * _DOWN, c)
    return _where((a > 0.0) & (a < math.inf), math.copysign(c, v), v)


# --------------------------------------------------------------------------
# Block set-up and finish (scalar code, once per lane).
# --------------------------------------------------------------------------
@jit
def _init_lane(w, l, row, c, y):
    """Derive the lane's constants and initial state (as the scalar kernel)."""
    derive(row, c)
    init_state(row, c, y)
    for k in range(N_STATE):
        w[(R_Y + k) * LANES + l] = y[k]
        w[(R_T + k) * LANES + l] = y[k]     # the first stage state is y_n
    for k in range(N_DERIVED):
        w[(R_C + k) * LANES + l] = c[k]
    dt = c[D_DT]
    h2 = 0.5 * dt
    w[R_INV * LANES + l] = 1.0 / c[D_CB1]
    w[(R_INV + 1) * LANES + l] = 1.0 / c[D_CB2]
    w[(R_INV + 2) * LANES + l] = 1.0 / c[D_CB3]
    w[(R_INV + 3) * LANES + l] = 1.0 / c[D_CM]
    w[(R_INV + 4) * LANES + l] = 1.0 / c[D_KT]
    w[(R_INV + 5) * LANES + l] = 1.0 / c[D_KD]
    w[(R_INV + 6) * LANES + l] = 1.0 / c[D_M]
    w[(R_INV + 7) * LANES + l] = 1.0 / (c[D_M] * c[D_G])
    for j in range(N_CH):
        o = D_CH + j * D_CH_STRIDE
        for rot, om in ((R_ROT, c[o + DC_OMEGA]), (R_MROT, c[o + DC_MOMEGA])):
            w[(rot + 4 * j) * LANES + l] = math.cos(om * h2)
            w[(rot + 4 * j + 1) * LANES + l] = math.sin(om * h2)
            w[(rot + 4 * j + 2) * LANES + l] = math.cos(om * dt)
            w[(rot + 4 * j + 3) * LANES + l] = math.sin(om * dt)
        w[(R_LASTOUT + j) * LANES + l] = -1.0
    w[R_OMR * LANES + l] = 0.0       # rotors equal at the start: Ωr = 0
    w[R_ALIVE * LANES + l] = 1.0
    w[R_NDIV * LANES + l] = -1.0


@jit
def _finish_lane(w, l, n_total, m):
    """The metric row from the lane's sums, by the scalar kernel's rules
    (batch.finish_global, batch.finish_channel)."""
    half = n_total // 2
    dt = w[(R_C + D_DT) * LANES + l]
    diverged = w[R_NDIV * LANES + l] >= 0.0
    n_eval = int(w[R_NDIV * LANES + l]) if diverged else n_total + 1
    n_late = n_eval - half if n_eval > half else 0
    t_last = finish_global(m, diverged, n_eval, w[R_NSAT * LANES + l], dt)
    for j in range(N_CH):
        finish_channel(m, j, diverged, n_eval, n_late, t_last, n_total, dt,
                       w[(R_MAXE + j) * LANES + l], w[(R_SUME2 + j) * LANES + l],
                       w[(R_LATEE2 + j) * LANES + l], w[(R_LATEDT2 + j) * LANES + l],
                       w[(R_MAXU + j) * LANES + l], w[(R_SUMU2 + j) * LANES + l],
                       w[(R_TVU + j) * LANES + l], w[(R_ELAST + j) * LANES + l],
                       int(w[(R_LASTOUT + j) * LANES + l]))


# --------------------------------------------------------------------------
# Disturbances (SPEC §2): sin/cos of ω t_n + φ once per step, then the values
# at the three stage times t_n, t_n + h/2, t_n + h by exact angle addition,
# into their own array ``dd`` (3, 2 N_CH, LANES): a stage reads its slice,
# which LLVM can tell apart from ``w`` with one run-time check.
# --------------------------------------------------------------------------
@ijit
def _dist_values(w, dd, l, j, sd, cd, matched):
    """d_j (or the matched m_j) at the three stage times from sin, cos at t_n
    (the optional step is added by :func:`_fix_steps`)."""
    o = _ch(j)
    if matched:
        amp = w[(o + DC_MAMP) * LANES + l]
        rot = R_MROT + 4 * j
        row = N_CH + j
    else:
        amp = w[(o + DC_TAU) * LANES + l]
        rot = R_ROT + 4 * j
        row = j
    d0 = amp * sd
    d1 = amp * (sd * w[rot * LANES + l] + cd * w[(rot + 1) * LANES + l])
    d2 = amp * (sd * w[(rot + 2) * LANES + l] + cd * w[(rot + 3) * LANES + l])
    if matched:     # dynamics.matched_disturbance: 0 unless switched on
        off = amp == 0.0
        d0 = _where(off, 0.0, d0)
        d1 = _where(off, 0.0, d1)
        d2 = _where(off, 0.0, d2)
    dd[row * LANES + l] = d0
    if not matched:
        w[(R_DIST + j) * LANES + l] = d0     # for the metrics at t_n (law 3)
    dd[(2 * N_CH + row) * LANES + l] = d1
    dd[(4 * N_CH + row) * LANES + l] = d2


@ijit
def _dist_arg(w, l, t, j, matched):
    """ω t + φ of channel j's disturbance (or its matched one)."""
    o = _ch(j)
    if matched:
        return w[(o + DC_MOMEGA) * LANES + l] * t + w[(o + DC_MPHASE) * LANES + l]
    return w[(o + DC_OMEGA) * LANES + l] * t + w[(o + DC_PHASE) * LANES + l]


@ijit
def _dist_ch(w, dd, l, t, j, matched):
    arg = _dist_arg(w, l, t, j, matched)
    sd, cd = _sincos(arg)
    _dist_values(w, dd, l, j, sd, cd, matched)
    return _where(abs(arg) > TRIG_LIMIT, 1, 0)


@ijit
def _dist_body(w, dd, nl, n, matched):
    n_far = 0
    for l in range(nl):
        t = n * w[(R_C + D_DT) * LANES + l]
        n_far += (_dist_ch(w, dd, l, t, 0, matched) + _dist_ch(w, dd, l, t, 1, matched)
                  + _dist_ch(w, dd, l, t, 2, matched) + _dist_ch(w, dd, l, t, 3, matched))
    return n_far


@jit
def _loop_disturbance(w, dd, nl, n):
    """The disturbances at the stage times of step n for every lane; returns how
    many arguments ω t_n + φ left TRIG_LIMIT."""
    return _dist_body(w, dd, nl, n, False)


@jit
def _loop_matched(w, dd, nl, n):
    """The same for the matched disturbances (blocks that have one)."""
    return _dist_body(w, dd, nl, n, True)


@jit
def _fix_disturbance(w, dd, n, matched):
    """libm for the (rare) arguments beyond TRIG_LIMIT."""
    for l in range(LANES):
        t = n * w[(R_C + D_DT) * LANES + l]
        for j in range(N_CH):
            arg = _dist_arg(w, l, t, j, matched)
            if abs(arg) > TRIG_LIMIT:
                _dist_values(w, dd, l, j, math.sin(arg), math.cos(arg), matched)


@jit
def _fix_steps(w, dd, n):
    """dynamics.disturbance's optional step, added to d_j at each stage time
    once it reaches step_time (blocks having a step: a scalar loop, so that the
    vector loop needs no second compiled version)."""
    for l in range(LANES):
        dt = w[(R_C + D_DT) * LANES + l]
        t = n * dt
        for j in range(N_CH):
            o = _ch(j)
            step = w[(o + DC_STEP) * LANES + l]
            if step != 0.0:
                t_step = w[(o + DC_STEP_T) * LANES + l]
                if t >= t_step:
                    dd[j * LANES + l] = dd[j * LANES + l] + step
                    w[(R_DIST + j) * LANES + l] = dd[j * LANES + l]
                if t + 0.5 * dt >= t_step:
                    dd[(2 * N_CH + j) * LANES + l] = dd[(2 * N_CH + j) * LANES + l] + step
                if t + dt >= t_step:
                    dd[(4 * N_CH + j) * LANES + l] = dd[(4 * N_CH + j) * LANES + l] + step


# --------------------------------------------------------------------------
# Control law (SPEC §5; control.py), in three lane loops with the rare
# per-lane paths (pow, tanh) as fix-ups between them.
# --------------------------------------------------------------------------
@ijit
def _law1_ch(w, l, j):
    o = _ch(j)
    x1 = w[(R_Y + 2 * j) * LANES + l]
    x2 = w[(R_Y + 2 * j + 1) * LANES + l]
    z0 = w[(R_Y + OBS + 2 * j) * LANES + l]
    z1 = w[(R_Y + OBS + 2 * j + 1) * LANES + l]
    r0 = w[(R_Y + DIF + 2 * j) * LANES + l]
    r1 = w[(R_Y + DIF + 2 * j + 1) * LANES + l]
    dhat = z0 + w[(o + DC_K1) * LANES + l] * x1
    e = r0 - dhat
    levant = -w[(o + DC_LAM0) * LANES + l] * math.sqrt(abs(e)) * _sign(e) + r1
    model = w[(o + DC_OOMEGA) * LANES + l] * (z1 + w[(o + DC_K2) * LANES + l] * x1)
    mode = w[(R_C + D_DERIVATIVE) * LANES + l]
    ddhat = _where(mode == DER_LEVANT, levant, _where(mode == DER_MODEL, model, 0.0))
    w[(R_DHAT + j) * LANES + l] = dhat
    w[(R_DDHAT + j) * LANES + l] = ddhat
    v = x2 + dhat
    w[(R_V + j) * LANES + l] = v
    return v


@jit
def _loop_law1(w, nl):
    """d̂, its derivative, v = x2 + d̂ and the 5/3 powers of v (other p/q:
    :func:`_fix_pow`)."""
    for l in range(nl):
        # _cbrt is called here, not inside _law1_ch: numba's nested inlining of
        # its integer operations keeps LLVM from vectorising the loop
        r = _cbrt(_law1_ch(w, l, 0))
        r2 = r * r
        w[R_SIGPQ * LANES + l] = r2 * r2 * r
        w[R_SIG2M * LANES + l] = r
        r = _cbrt(_law1_ch(w, l, 1))
        r2 = r * r
        w[(R_SIGPQ + 1) * LANES + l] = r2 * r2 * r
        w[(R_SIG2M + 1) * LANES + l] = r
        r = _cbrt(_law1_ch(w, l, 2))
        r2 = r * r
        w[(R_SIGPQ + 2) * LANES + l] = r2 * r2 * r
        w[(R_SIG2M + 2) * LANES + l] = r
        r = _cbrt(_law1_ch(w, l, 3))
        r2 = r * r
        w[(R_SIGPQ + 3) * LANES + l] = r2 * r2 * r
        w[(R_SIG2M + 3) * LANES + l] = r


@jit
def _fix_pow(w):
    """sig^(p/q), sig^(2-p/q) by pow for the lanes whose p/q is not 5/3."""
    for l in range(LANES):
        for j in range(N_CH):
            o = _ch(j)
            if w[(o + DC_IS53) * LANES + l] == 0.0:
                v = w[(R_V + j) * LANES + l]
                av = abs(v)
                sv = _sign(v)
                w[(R_SIGPQ + j) * LANES + l] = sv * av ** w[(o + DC_PQ) * LANES + l]
                w[(R_SIG2M + j) * LANES + l] = sv * av ** w[(o + DC_2MPQ) * LANES + l]


@ijit
def _law2_ch(w, l, j):
    o = _ch(j)
    s = ((w[(R_Y + 2 * j) * LANES + l] - w[(o + DC_REF) * LANES + l])
         + w[(o + DC_INV_BETA) * LANES + l] * w[(R_SIGPQ + j) * LANES + l])
    x = s * w[(o + DC_INV_BL) * LANES + l]
    sat = _where(x > 1.0, 1.0, _where(x < -1.0, -1.0, x))
    mode = w[(R_C + D_SWITCHING) * LANES + l]
    w[(R_S + j) * LANES + l] = s
    w[(R_SW + j) * LANES + l] = _where(mode == SW_SIGN, _sign(s), _where(mode == SW_SAT, sat, 0.0))


@jit
def _loop_law2(w, nl):
    """Sliding variable s and sw(s) for sign and sat (tanh: :func:`_fix_tanh`).
    (Folding this into _loop_law1 made that loop slower than the two.)"""
    for l in range(nl):
        _law2_ch(w, l, 0)
        _law2_ch(w, l, 1)
        _law2_ch(w, l, 2)
        _law2_ch(w, l, 3)


@jit
def _fix_tanh(w):
    for l in range(LANES):
        if w[(R_C + D_SWITCHING) * LANES + l] == SW_TANH:
            for j in range(N_CH):
                x = w[(R_S + j) * LANES + l] * w[(_ch(j) + DC_INV_BL) * LANES + l]
                w[(R_SW + j) * LANES + l] = math.tanh(x)


@ijit
def _bracket(w, l, j, a):
    """a + β (q/p) sig^(2−p/q)(v) + ḋ̂ + L sw(s) of control.channel_law; u is
    minus this over b."""
    o = _ch(j)
    return (a + w[(o + DC_BETA) * LANES + l] * w[(o + DC_QP) * LANES + l]
            * w[(R_SIG2M + j) * LANES + l] + w[(R_DDHAT + j) * LANES + l]
            + w[(o + DC_L) * LANES + l] * w[(R_SW + j) * LANES + l])


@ijit
def _clip_w(wi, lo, wmax2):
    """rotor.clip_w as selects: (clipped Ω², 1 if clipped)."""
    return (_where(wi < lo, lo, _where(wi > wmax2, wmax2, wi)),
            _where((wi < lo) | (wi > wmax2), 1, 0))


@ijit
def _metrics_ch(w, l, j, n, u, d, live, late, first):
    """One channel's online metrics at t_n (batch.simulate_sample), for live lanes."""
    o = _ch(j)
    e = w[(R_Y + 2 * j) * LANES + l] - w[(o + DC_REF) * LANES + l]
    ae = abs(e)
    old = w[(R_MAXE + j) * LANES + l]
    w[(R_MAXE + j) * LANES + l] = _where(live & (ae > old), ae, old)
    w[(R_ELAST + j) * LANES + l] = _where(live, ae, w[(R_ELAST + j) * LANES + l])
    old = w[(R_SUME2 + j) * LANES + l]
    w[(R_SUME2 + j) * LANES + l] = _where(live, old + e * e, old)
    old = w[(R_LASTOUT + j) * LANES + l]
    out = live & (ae >= w[(o + DC_BAND) * LANES + l])
    w[(R_LASTOUT + j) * LANES + l] = _where(out, float(n), old)
    au = abs(u)
    old = w[(R_MAXU + j) * LANES + l]
    w[(R_MAXU + j) * LANES + l] = _where(live & (au > old), au, old)
    old = w[(R_SUMU2 + j) * LANES + l]
    w[(R_SUMU2 + j) * LANES + l] = _where(live, old + u * u, old)
    old = w[(R_TVU + j) * LANES + l]
    du = abs(u - w[(R_UPREV + j) * LANES + l])
    w[(R_TVU + j) * LANES + l] = _where(live & (not first), old + du, old)
    old = w[(R_UPREV + j) * LANES + l]
    w[(R_UPREV + j) * LANES + l] = _where(live, u, old)
    dtl = d - w[(R_DHAT + j) * LANES + l]
    old = w[(R_LATEE2 + j) * LANES + l]
    w[(R_LATEE2 + j) * LANES + l] = _where(live & (late), old + e * e, old)
    old = w[(R_LATEDT2 + j) * LANES + l]
    w[(R_LATEDT2 + j) * LANES + l] = _where(live & (late), old + dtl * dtl, old)


@jit
def _loop_law3(w, nl, n, late):
    """Inputs, rotor map and the online metrics at t_n."""
    first = n == 0
    for l in range(nl):
        live = w[R_ALIVE * LANES + l] != 0.0
        phi = w[(R_Y + X_PHI) * LANES + l]
        theta = w[(R_Y + X_THETA) * LANES + l]
        phid = w[(R_Y + X_PHID) * LANES + l]
        thetad = w[(R_Y + X_THETAD) * LANES + l]
        psid = w[(R_Y + X_PSID) * LANES + l]
        # the attitude trig of y_n, for this law and for the first RK4 stage
        sphi, cphi = _sincos(phi)
        sth, cth = _sincos(theta)
        spsi, cpsi = _sincos(w[(R_Y + X_PSI) * LANES + l])
        w[R_TRIG * LANES + l] = sphi
        w[(R_TRIG + 1) * LANES + l] = cphi
        w[(R_TRIG + 2) * LANES + l] = sth
        w[(R_TRIG + 3) * LANES + l] = cth
        w[(R_TRIG + 4) * LANES + l] = spsi
        w[(R_TRIG + 5) * LANES + l] = cpsi
        omr_prev = w[R_OMR * LANES + l]
        # u = −[...] / b; for roll, pitch, yaw b is a constant and the division
        # is a product with its reciprocal (see R_INV)
        a_roll = (w[(R_C + D_CA1) * LANES + l] * thetad * psid
                  - w[(R_C + D_CA2) * LANES + l] * thetad * omr_prev)
        a_pitch = (w[(R_C + D_CA3) * LANES + l] * phid * psid
                   + w[(R_C + D_CA4) * LANES + l] * phid * omr_prev)
        a_yaw = w[(R_C + D_CA5) * LANES + l] * phid * thetad
        u2 = -_bracket(w, l, 0, a_roll) * w[R_INV * LANES + l]
        u3 = -_bracket(w, l, 1, a_pitch) * w[(R_INV + 1) * LANES + l]
        u4 = -_bracket(w, l, 2, a_yaw) * w[(R_INV + 2) * LANES + l]
        # altitude: b = cos φ cos θ / m (Assumption 2 keeps it > 0)
        b_alt = cphi * cth * w[(R_INV + 3) * LANES + l]
        u1 = -_bracket(w, l, 3, -w[(R_C + D_G) * LANES + l]) / b_alt
        # rotor.command_speeds: commanded U -> clipped Ω² (nominal allocation)
        ikt = w[(R_INV + 4) * LANES + l]
        wmin2 = w[(R_C + D_WMIN2) * LANES + l]
        wmax2 = w[(R_C + D_WMAX2) * LANES + l]
        s_ = u1 * ikt
        dd = u4 * w[(R_INV + 5) * LANES + l]
        even = 0.5 * (s_ + dd)
        odd = 0.5 * (s_ - dd)
        lo = _where(wmin2 > 0.0, wmin2, 0.0)
        w4, c4 = _clip_w(0.5 * (even + u2 * ikt), lo, wmax2)
        w2, c2 = _clip_w(0.5 * (even - u2 * ikt), lo, wmax2)
        w3, c3 = _clip_w(0.5 * (odd + u3 * ikt), lo, wmax2)
        w1, c1 = _clip_w(0.5 * (odd - u3 * ikt), lo, wmax2)
        # applied inputs through the plant's coefficients (rotor.rotor_inputs)
        ktp = w[(R_C + D_KT_PLANT) * LANES + l]
        kdp = w[(R_C + D_KD_PLANT) * LANES + l]
        a1 = ktp * (w1 + w2 + w3 + w4)
        a2 = ktp * (w4 - w2)
        a3 = ktp * (w3 - w1)
        a4 = kdp * (w2 + w4 - w1 - w3)
        w[R_U * LANES + l] = a1
        w[R_U1M * LANES + l] = a1 * w[(R_INV + 6) * LANES + l]      # U1 / m
        w[R_U1MG * LANES + l] = a1 * w[(R_INV + 7) * LANES + l]     # U1 / (m g)
        w[(R_U + 1) * LANES + l] = a2
        w[(R_U + 2) * LANES + l] = a3
        w[(R_U + 3) * LANES + l] = a4
        w[R_OMR * LANES + l] = math.sqrt(w2) + math.sqrt(w4) - math.sqrt(w1) - math.sqrt(w3)
        sat = (c1 + c2 + c3 + c4) > 0
        old = w[R_NSAT * LANES + l]
        w[R_NSAT * LANES + l] = _where(live & sat, old + 1.0, old)
        # channel j is driven by U[(j + 1) % 4]: roll→U2, pitch→U3, yaw→U4, alt→U1
        _metrics_ch(w, l, 0, n, a2, w[R_DIST * LANES + l], live, late, first)
        _metrics_ch(w, l, 1, n, a3, w[(R_DIST + 1) * LANES + l], live, late, first)
        _metrics_ch(w, l, 2, n, a4, w[(R_DIST + 2) * LANES + l], live, late, first)
        _metrics_ch(w, l, 3, n, a1, w[(R_DIST + 3) * LANES + l], live, late, first)


# --------------------------------------------------------------------------
# One RK4 stage of the 28-state right-hand side (dynamics.py), per lane, then
# the stage's contribution to the RK4 sums (integrate.rk4_step) row by row.
# --------------------------------------------------------------------------
@ijit
def _observer_differentiator(w, l, j, rd):
    """Observer (SPEC §3) and Levant differentiator (§4) derivatives of channel j."""
    o = _ch(j)
    wo = w[(o + DC_OOMEGA) * LANES + l]
    k1 = w[(o + DC_K1) * LANES + l]
    k2 = w[(o + DC_K2) * LANES + l]
    x1 = w[(R_T + 2 * j) * LANES + l]
    x2 = w[(R_T + 2 * j + 1) * LANES + l]
    z0 = w[(R_T + OBS + 2 * j) * LANES + l]
    z1 = w[(R_T + OBS + 2 * j + 1) * LANES + l]
    r0 = w[(R_T + DIF + 2 * j) * LANES + l]
    r1 = w[(R_T + DIF + 2 * j + 1) * LANES + l]
    ckx = k1 * x1 + x2
    w[(rd + OBS + 2 * j) * LANES + l] = -k1 * z0 + wo * z1 + wo * k2 * x1 - k1 * ckx
    w[(rd + OBS + 2 * j + 1) * LANES + l] = -(wo + k2) * z0 - wo * k1 * x1 - k2 * ckx
    e = r0 - (z0 + k1 * x1)
    sg = _sign(e)
    lam0 = w[(o + DC_LAM0) * LANES + l]
    w[(rd + DIF + 2 * j) * LANES + l] = -lam0 * math.sqrt(abs(e)) * sg + r1
    w[(rd + DIF + 2 * j + 1) * LANES + l] = -w[(o + DC_LAM1) * LANES + l] * sg


@ijit
def _diverged(w, l, acc, phi, theta, z):
    """batch.simulate_sample's test on y_{n+1} (acc = its left-to-right sum)."""
    max_angle = w[(R_C + D_MAX_ANGLE) * LANES + l]
    return ((not math.isfinite(acc)) | (abs(phi) >= max_angle) | (abs(theta) >= max_angle)
            | (abs(z - w[(_ch(3) + DC_REF) * LANES + l]) > w[(R_C + D_MAX_ALT_ERR) * LANES + l]))


@jit
def _loop_stage(w, ds, nl, n, stage):
    """Right-hand side at the stage state (rows R_T) of RK4 stage ``stage``
    (1..4) of step n into rows R_D (R_K for k1), for every lane
    (dynamics.augmented_rhs).

    ``ds`` holds the disturbances at the stage time; numba compiles one loop
    per (literal) ``stage``, the first taking the trig of y_n from law 3.
    Returns how many lanes have (had, this step) an attitude beyond
    TRIG_LIMIT (flagged in R_BAD).
    """
    first = stage == 1
    rd = R_K if first else R_D    # k1 goes straight into the RK4 sum
    n_far = 0
    for l in range(nl):
        phi = w[(R_T + X_PHI) * LANES + l]
        phid = w[(R_T + X_PHID) * LANES + l]
        theta = w[(R_T + X_THETA) * LANES + l]
        thetad = w[(R_T + X_THETAD) * LANES + l]
        psi = w[(R_T + X_PSI) * LANES + l]
        psid = w[(R_T + X_PSID) * LANES + l]
        if first:
            sphi = w[R_TRIG * LANES + l]
            cphi = w[(R_TRIG + 1) * LANES + l]
            sth = w[(R_TRIG + 2) * LANES + l]
            cth = w[(R_TRIG + 3) * LANES + l]
            spsi = w[(R_TRIG + 4) * LANES + l]
            cpsi = w[(R_TRIG + 5) * LANES + l]
        else:
            sphi, cphi = _sincos(phi)
            sth, cth = _sincos(theta)
            spsi, cpsi = _sincos(psi)
        far = (((not first) & (w[R_BAD * LANES + l] != 0.0)) | (abs(phi) > TRIG_LIMIT)
               | (abs(theta) > TRIG_LIMIT) | (abs(psi) > TRIG_LIMIT))
        w[R_BAD * LANES + l] = _where(far, 1.0, 0.0)
        n_far += _where(far, 1, 0)
        u1m = w[R_U1M * LANES + l]
        omr = w[R_OMR * LANES + l]
        # plant, paper eq. 7 (dynamics.plant_rhs)
        w[(rd + X_PHI) * LANES + l] = phid + ds[l]
        w[(rd + X_PHID) * LANES + l] = (
            w[(R_C + D_A1) * LANES + l] * thetad * psid
            - w[(R_C + D_A2) * LANES + l] * thetad * omr
            + w[(R_C + D_B1) * LANES + l] * w[(R_U + 1) * LANES + l] + ds[(N_CH + 0) * LANES + l])
        w[(rd + X_THETA) * LANES + l] = (
            thetad + ds[LANES + l])
        w[(rd + X_THETAD) * LANES + l] = (
            w[(R_C + D_A3) * LANES + l] * phid * psid + w[(R_C + D_A4) * LANES + l] * phid * omr
            + w[(R_C + D_B2) * LANES + l] * w[(R_U + 2) * LANES + l] + ds[(N_CH + 1) * LANES + l])
        w[(rd + X_PSI) * LANES + l] = psid + ds[2 * LANES + l]
        w[(rd + X_PSID) * LANES + l] = (
            w[(R_C + D_A5) * LANES + l] * phid * thetad
            + w[(R_C + D_B3) * LANES + l] * w[(R_U + 3) * LANES + l] + ds[(N_CH + 2) * LANES + l])
        xd = w[(R_T + X_XD) * LANES + l]
        yd = w[(R_T + X_YD) * LANES + l]
        zd = w[(R_T + X_ZD) * LANES + l]
        w[(rd + X_Z) * LANES + l] = zd + ds[3 * LANES + l]
        g = w[(R_C + D_G) * LANES + l]
        zdd = (g * (cphi * cth * w[R_U1MG * LANES + l] - 1.0)
               + ds[(N_CH + 3) * LANES + l])
        xdd = (cphi * sth * cpsi + sphi * spsi) * u1m
        ydd = (cphi * sth * spsi - sphi * cpsi) * u1m
        drag = w[(R_C + D_DRAG) * LANES + l] != 0.0   # translational drag −A·v/m
        w[(rd + X_X) * LANES + l] = xd
        w[(rd + X_XD) * LANES + l] = _where(drag, xdd - w[(R_C + D_AX) * LANES + l] * xd, xdd)
        w[(rd + X_Y) * LANES + l] = yd
        w[(rd + X_YD) * LANES + l] = _where(drag, ydd - w[(R_C + D_AY) * LANES + l] * yd, ydd)
        w[(rd + X_ZD) * LANES + l] = _where(drag, zdd - w[(R_C + D_AZ) * LANES + l] * zd, zdd)
        _observer_differentiator(w, l, 0, rd)
        _observer_differentiator(w, l, 1, rd)
        _observer_differentiator(w, l, 2, rd)
        _observer_differentiator(w, l, 3, rd)
    return n_far


@jit
def _fold(w, h, first):
    """Stages 1–3 into the RK4 sums: K = k1 (already there after the ``first``
    stage) or K + 2 k_i, and the next stage state y + h k_i. The block shares
    dt, so this is one flat loop over the contiguous rows of all states and
    lanes."""
    for i in range(N_STATE * LANES):
        if first:
            w[R_T * LANES + i] = w[R_Y * LANES + i] + h * w[R_K * LANES + i]
        else:
            d = w[R_D * LANES + i]
            w[R_K * LANES + i] = w[R_K * LANES + i] + 2.0 * d
            w[R_T * LANES + i] = w[R_Y * LANES + i] + h * d


@jit
def _kill_lane(w, l):
    """Mark lane l dead with a zero state (a padding lane, or one that diverged: its
    frozen values must not keep the block on a slow path)."""
    w[R_ALIVE * LANES + l] = 0.0
    for k in range(N_STATE):
        w[(R_Y + k) * LANES + l] = 0.0
        w[(R_T + k) * LANES + l] = 0.0


#: |y| below which 28 finite states cannot sum to ±inf (the divergence test)
_SAFE = 1e300


@jit
def _loop_last(w, nl, n, h6):
    """y_{n+1} = y + dt/6 (k1 + 2 k2 + 2 k3 + k4) (rk4_step), stored in R_Y and
    R_T where the lane is live and its trig in range; then the divergence test.

    batch.simulate_sample tests the left-to-right sum of y_{n+1} for
    finiteness; when every |y| < _SAFE that sum is finite, and only otherwise
    is it formed. A lane that diverges gets a zero state, so that its frozen
    values do not keep the block on that slow path. Returns (lanes alive,
    live lanes waiting for the libm fallback).
    """
    small = 1
    for i in range(N_STATE * LANES):
        y1 = w[R_Y * LANES + i] + h6 * (w[R_K * LANES + i] + w[R_D * LANES + i])
        w[R_T * LANES + i] = y1
        small &= _where(abs(y1) < _SAFE, 1, 0)
    if small == 0:
        for l in range(nl):
            w[R_ACC * LANES + l] = 0.0
        for k in range(N_STATE):
            for l in range(nl):
                w[R_ACC * LANES + l] = w[R_ACC * LANES + l] + w[(R_T + k) * LANES + l]
    n_commit = 0
    for l in range(nl):
        commit = (w[R_ALIVE * LANES + l] != 0.0) & (w[R_BAD * LANES + l] == 0.0)
        w[R_COMMIT * LANES + l] = _where(commit, 1.0, 0.0)
        n_commit += _where(commit, 1, 0)
    if n_commit == nl:
        for i in range(N_STATE * LANES):
            w[R_Y * LANES + i] = w[R_T * LANES + i]
    else:
        for k in range(N_STATE):
            for l in range(nl):
                keep = w[R_COMMIT * LANES + l] == 0.0
                y = _where(keep, w[(R_Y + k) * LANES + l], w[(R_T + k) * LANES + l])
                w[(R_Y + k) * LANES + l] = y
                w[(R_T + k) * LANES + l] = y
    n_alive = 0
    n_far = 0
    n_died = 0
    for l in range(nl):
        live = w[R_ALIVE * LANES + l] != 0.0
        commit = w[R_COMMIT * LANES + l] != 0.0
        acc = _where(small != 0, 0.0, w[R_ACC * LANES + l])
        div = commit & _diverged(w, l, acc, w[(R_Y + X_PHI) * LANES + l],
                                 w[(R_Y + X_THETA) * LANES + l], w[(R_Y + X_Z) * LANES + l])
        old = w[R_NDIV * LANES + l]
        w[R_NDIV * LANES + l] = _where(div, float(n + 1), old)
        w[R_ALIVE * LANES + l] = _where(live & (not div), 1.0, 0.0)
        n_alive += _where(live & (not div), 1, 0)
        n_far += _where(live & (not commit), 1, 0)
        n_died += _where(div, 1, 0)
    if n_died > 0:
        for l in range(nl):
            if w[R_NDIV * LANES + l] == n + 1:
                _kill_lane(w, l)
    return n_alive, n_far


@jit
def _fallback(w, n, c, y, k1, k2, k3, k4, tmp):
    """Redo step n with the scalar ``rk4_step`` (libm trig) for the live lanes whose
    attitude left TRIG_LIMIT; returns the lanes alive afterwards."""
    n_alive = 0
    for l in range(LANES):
        if w[R_ALIVE * LANES + l] != 0.0 and w[R_BAD * LANES + l] != 0.0:
            for k in range(N_DERIVED):
                c[k] = w[(R_C + k) * LANES + l]
            for k in range(N_STATE):
                y[k] = w[(R_Y + k) * LANES + l]
            dt = c[D_DT]
            rk4_step(n * dt, y, c, w[R_U * LANES + l], w[(R_U + 1) * LANES + l],
                     w[(R_U + 2) * LANES + l], w[(R_U + 3) * LANES + l], w[R_OMR * LANES + l],
                     dt, k1, k2, k3, k4, tmp)
            acc = 0.0
            for k in range(N_STATE):
                w[(R_Y + k) * LANES + l] = y[k]
                w[(R_T + k) * LANES + l] = y[k]
                acc += y[k]
            if _diverged(w, l, acc, y[X_PHI], y[X_THETA], y[X_Z]):
                w[R_NDIV * LANES + l] = float(n + 1)
                _kill_lane(w, l)
        if w[R_ALIVE * LANES + l] != 0.0:
            n_alive += 1
    return n_alive


# --------------------------------------------------------------------------
# The driver.
# --------------------------------------------------------------------------
#: Steps per phase. Between phases every block stops at the same step and the
#: lanes still alive are packed into as few blocks as hold them (_compact): a
#: lane that diverged early (42 % of the default amplitude study, mostly within
#: its first second) no longer keeps computing in a block whose other lanes
#: live on. 250 steps: short enough to catch the early divergences, long
#: enough that the phase barrier and the packing cost nothing measurable.
PHASE = 250

#: Largest number of blocks simulated together (their work arrays, 62 kB each,
#: live side by side): 512 blocks = 8,192 rows = 32 MB.
MAX_BLOCKS = 512


@jit
def _run_steps(w, dd, n0, n1, n_total, nl, n_alive, any_matched, any_pow, any_tanh,
               any_step, c, y, k1, k2, k3, k4, tmp):
    """Steps n0 <= n < n1 of the block whose work array is ``w`` and which has
    ``n_alive`` live lanes; returns the number alive afterwards (the scalar
    kernel's loop: control at t_n, then one RK4 step; at n == n_total only the
    control and its metrics).

    ``nl`` is LANES, passed at run time so that LLVM vectorises the lane loops
    instead of unrolling them (numba leaves the SLP vectoriser off).
    """
    half = n_total // 2
    dt = w[(R_C + D_DT) * LANES]     # the same for every lane of the block
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for n in range(n0, n1):
        if n_alive == 0:
            break       # every lane of the block has diverged
        if _loop_disturbance(w, dd, nl, n) > 0:
            _fix_disturbance(w, dd, n, False)
        if any_step:
            _fix_steps(w, dd, n)
        if any_matched and _loop_matched(w, dd, nl, n) > 0:
            _fix_disturbance(w, dd, n, True)
        _loop_law1(w, nl)
        if any_pow:
            _fix_pow(w)
        _loop_law2(w, nl)
        if any_tanh:
            _fix_tanh(w)
        if n >= half:   # a literal: one compiled loop without the late sums
            _loop_law3(w, nl, n, True)
        else:
            _loop_law3(w, nl, n, False)
        if n == n_total:
            break
        # classic RK4 with U and Ωr held (integrate.rk4_step)
        _loop_stage(w, dd[:DD_AT], nl, n, 1)
        _fold(w, h2, True)
        _loop_stage(w, dd[DD_AT:2 * DD_AT], nl, n, 2)
        _fold(w, h2, False)
        _loop_stage(w, dd[DD_AT:2 * DD_AT], nl, n, 3)
        _fold(w, dt, False)
        _loop_stage(w, dd[2 * DD_AT:], nl, n, 4)
        n_alive, n_far = _loop_last(w, nl, n, h6)
        if n_far > 0:
            n_alive = _fallback(w, n, c, y, k1, k2, k3, k4, tmp)
    return n_alive


@jit
def _init_blocks(table, rows, W, slot, alive, modes):
    """Lane l of block b gets table row rows[b·LANES + l] (slot = that row), or,
    past the end of ``rows``, a dead copy of the last one (slot −1); then the
    block's live-lane count and fix-up flags."""
    n_rows = rows.shape[0]
    c = np.empty(N_DERIVED)
    y = np.empty(N_STATE)
    for b in range(W.shape[0]):
        w = W[b]
        for l in range(LANES):
            i = b * LANES + l
            _init_lane(w, l, table[rows[min(i, n_rows - 1)]], c, y)
            if i < n_rows:
                slot[i] = rows[i]
            else:
                slot[i] = -1
                _kill_lane(w, l)
        alive[b] = min(LANES, n_rows - b * LANES)
        _block_modes(w, slot, b, modes)


@jit
def _block_modes(w, slot, b, modes):
    """Which fix-ups block b needs (matched disturbance, pow, tanh, steps), from
    its live lanes."""
    for k in range(4):
        modes[b, k] = 0
    for l in range(LANES):
        if slot[b * LANES + l] < 0:
            continue
        for j in range(N_CH):
            if w[(_ch(j) + DC_MAMP) * LANES + l] != 0.0:
                modes[b, 0] = 1
            if w[(_ch(j) + DC_IS53) * LANES + l] == 0.0:
                modes[b, 1] = 1
            if w[(_ch(j) + DC_STEP) * LANES + l] != 0.0:
                modes[b, 3] = 1
        if w[(R_C + D_SWITCHING) * LANES + l] == SW_TANH:
            modes[b, 2] = 1


@pjit
def _phase(W, n_blocks, n0, n1, n_total, nl, modes, alive):
    """Steps [n0, n1) of blocks 0 .. n_blocks − 1, in parallel."""
    for b in prange(n_blocks):
        if alive[b] > 0:
            dd = np.zeros(3 * DD_AT)
            c = np.empty(N_DERIVED)
            y, k1, k2, k3, k4, tmp = rk4_scratch()
            alive[b] = _run_steps(W[b], dd, n0, n1, n_total, nl, alive[b], modes[b, 0] != 0,
                                  modes[b, 1] != 0, modes[b, 2] != 0, modes[b, 3] != 0,
                                  c, y, k1, k2, k3, k4, tmp)


@jit
def _compact(W, n_blocks, n_total, slot, alive, modes, metrics, final):
    """Write the metrics of the lanes that have died (of every lane if
    ``final``), then move the live lanes of the last blocks into the dead lanes
    of the first ones, so that ceil(live / LANES) blocks hold them all; returns
    that number. A lane's numbers are its column of the work array, all of
    which moves with it, so where it runs does not change them."""
    n_live = 0
    for b in range(n_blocks):
        w = W[b]
        for l in range(LANES):
            s = b * LANES + l
            if slot[s] >= 0 and (final or w[R_ALIVE * LANES + l] == 0.0):
                _finish_lane(w, l, n_total, metrics[slot[s]])
                slot[s] = -1
            if slot[s] >= 0:
                n_live += 1
    nb = (n_live + LANES - 1) // LANES
    d = 0
    for s in range(nb * LANES, n_blocks * LANES):
        if slot[s] < 0:
            continue
        while slot[d] >= 0:
            d += 1
        src, ls = W[s // LANES], s % LANES
        dst, ld = W[d // LANES], d % LANES
        for r in range(N_ROWS):
            dst[r * LANES + ld] = src[r * LANES + ls]
        slot[d] = slot[s]
        slot[s] = -1
    for b in range(nb):
        alive[b] = 0
        for l in range(LANES):
            alive[b] += 1 if slot[b * LANES + l] >= 0 else 0
        _block_modes(W[b], slot, b, modes)
    return nb


def _zeros_aligned(n, m):
    """np.zeros((n, m)) starting on a 64-byte boundary (one cache line). numpy
    aligns to 16 bytes only; a row of LANES doubles is then split over two
    lines, and with 512-bit vectors every load and store of the lane loops
    straddles a line boundary. m · 8 is a multiple of 64 (LANES = 16), so every
    block's work array is aligned too."""
    buf = np.zeros(n * m + 8)
    k = (-buf.ctypes.data % 64) // 8
    return buf[k:k + n * m].reshape(n, m)


def _run_group(table, rows, n_total, metrics):
    """Every step of the rows ``rows`` of ``table`` (one number of steps and
    one dt), phase by phase, packing the live lanes between phases."""
    n_blocks = -(-len(rows) // LANES)
    W = _zeros_aligned(n_blocks, N_ROWS * LANES)  # the metric sums start at 0
    slot = np.empty(n_blocks * LANES, dtype=np.int64)
    alive = np.empty(n_blocks, dtype=np.int64)
    modes = np.zeros((n_blocks, 4), dtype=np.int64)
    _init_blocks(table, rows, W, slot, alive, modes)
    for n0 in range(0, n_total + 1, PHASE):
        n1 = min(n0 + PHASE, n_total + 1)
        _phase(W, n_blocks, n0, n1, n_total, LANES, modes, alive)
        n_blocks = _compact(W, n_blocks, n_total, slot, alive, modes, metrics, n1 > n_total)
        if n_blocks == 0:
            break


def supported(table):
    """Rows (a bool mask) that the lane-blocked kernel runs; the others use the
    robustness extensions it does not implement (another controller kind,
    control.every > 1, control.delay, a rotor lag, measurement noise, a second
    harmonic or noise in a disturbance) and go to the scalar kernel."""
    ok = ((table[:, P_KIND] == K_DO_NTSMC) & (table[:, P_EVERY] == 1.0)
          & (table[:, P_DELAY] == 0.0) & (table[:, P_TAU_M] == 0.0)
          & (table[:, P_NOISE_ANGLE] == 0.0) & (table[:, P_NOISE_RATE] == 0.0)
          & (table[:, P_NOISE_ALT] == 0.0) & (table[:, P_NOISE_VZ] == 0.0))
    for j in range(N_CH):
        ok &= (table[:, ch_col(j, F_AMP2)] == 0.0) & (table[:, ch_col(j, F_NOISE_STD)] == 0.0)
    return ok


def run_batch_blocked(table, metrics):
    """Simulate every row of ``table`` (N, P) into ``metrics`` (N, M), lane-blocked.

    The metric row is that of :func:`quadsmc.core.batch.run_batch` (no traces:
    those keep the scalar kernel). Rows that :func:`supported` rejects run on
    the scalar kernel; the others are grouped by (number of steps, ``sim.dt``)
    and each group (up to ``MAX_BLOCKS`` blocks at a time) run phase by phase
    (:func:`_run_group`). The number of threads is numba's
    (``numba.set_num_threads``). Returns ``metrics``.
    """
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != N_PARAMS:
        raise ValueError(f"table must have shape (N, {N_PARAMS}); got {table.shape}")
    n = table.shape[0]
    if (metrics.shape != (n, N_METRICS) or metrics.dtype != np.float64
            or not metrics.flags.c_contiguous or not metrics.flags.writeable):
        raise ValueError(f"metrics must be a writable C-contiguous float64 array of shape "
                         f"({n}, {N_METRICS})")
    ok = supported(table)
    if not ok.all():
        rest = np.flatnonzero(~ok)
        out = np.empty((len(rest), N_METRICS))
        run_batch(table[rest], out, np.full(len(rest), -1, dtype=np.int64), 1,
                  np.empty((1, 1, N_TRACE)), np.zeros(1, dtype=np.int64))
        metrics[rest] = out
    # derive.n_steps: int(round(horizon / dt)), round half to even as np.rint
    steps = np.rint(table[:, P_HORIZON] / table[:, P_DT]).astype(np.int64)
    dts = table[:, P_DT]
    for n_total, dt in sorted(set(zip(steps[ok].tolist(), dts[ok].tolist()))):
        idx = np.flatnonzero(ok & (steps == n_total) & (dts == dt))
        for a in range(0, len(idx), MAX_BLOCKS * LANES):
            _run_group(table, idx[a:a + MAX_BLOCKS * LANES], int(n_total), metrics)
    return metrics
