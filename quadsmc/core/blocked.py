"""The drivers: the lane-blocked sweep driver and the trace driver, both made
of the equations of :mod:`.model` (each written once there).

Samples run in blocks of ``L.LANES`` that share ``sim.dt`` and the horizon. A
block's working set is one flat array ``w``: structure of arrays, one row of
L.LANES values per quantity (state, RK4 sums, derived constants, control memory,
metric sums), indexed ``w[row * L.LANES + lane]``; the rows are declared once
below (``R_*``). Each part of a step is a loop over the lanes whose body only
loads the lane's numbers, calls the model's functions (inlined, branch-free)
and stores the results, so that LLVM vectorises it (``<8 x double>`` with
AVX-512, ``<4 x double>`` with AVX2; see benchmarks/blocked_notes.md). What
that takes with numba:

* the functions called inside a lane loop are inlined at numba-IR level
  (``ijit``);
* every lane loop is ``for l in range(L.LANES)``, a trip count known at
  compile time: LLVM then vectorises the whole loop, with no scalar remainder
  and no run-time checks that rows of ``w`` do not overlap (a lane count
  passed at run time leaves both in every loop);
* one flat array with constant row offsets, so that LLVM can prove that rows
  do not overlap (a loop that also reads a second array gets run-time
  overlap checks instead, so :func:`_loop_stage` copies its slice of ``dd``
  into ``w`` first);
* a value kept unless a condition holds (a running maximum, a held command)
  is stored through :func:`fmath.update`, not :func:`fmath.where`: LLVM's
  code generator turns the store of ``select(c, x, load p)`` to ``p`` into a
  masked store, ``vmaskmovpd``, which costs several cycles each on AMD Zen
  (the metrics loop takes 3.5× as long with them).

**Every parameter runs here.** All four controller kinds, ``control.every``
and ``control.delay`` (a per-lane countdown and selects), the motor lag,
drag, model error, measurement noise (a vectorised counter-based generator),
the second harmonic, disturbance noise, steps, matched disturbances, tanh
and any p/q. The costly options (pow for p/q ≠ 5/3, tanh, measurement noise,
the second harmonic, the disturbance noise and the matched disturbance) are
loops of their own that run only in blocks having a lane that needs them, and
change only those lanes; so a block of paper-scenario samples pays for none
of them. Trigonometric arguments beyond :data:`fmath.TRIG_LIMIT` are redone
with libm in small scalar fix-ups (the same equations, exact trig).

**Compiled per set of option loops.** Which option loops exist in the
compiled step function at all is decided at compile time: :func:`_run_steps`
(and the drivers above it) take one switch per ``L.BLOCK_PATHS``, ``None`` or
``1``, and numba prunes a branch on ``switch is None`` before typing, so a
loop switched off is never compiled. :func:`table_paths` finds the loops a
table needs; a study runs all its chunks on its own set (``SweepDef.paths``),
so it compiles (or loads) one specialisation: the paper scenario none of the
option loops, ``compare`` the baselines'. A row's numbers do not depend on
the set (the loops it needs run the same code in every set), and a set that
leaves out a loop the table needs is refused (:func:`_check_mask`).

**The trace driver** (:func:`run_traced`) is this driver with one live lane:
it calls the same step function one step at a time and records the lane
between steps. So a row's metrics are the same bits whether it is traced or
swept.

**Phases**: the blocks run ``PHASE`` steps at a time; between phases the lanes
still alive are packed into as few blocks as hold them (:func:`_compact`), so
that samples which diverged early stop costing time.

**Bit-reproducibility**: a lane's arithmetic depends on its own row only (all
of its numbers are its column of the work array, which moves with it when
lanes are packed). The last block is padded with dead lanes, block-wide
decisions (which option loops run, packing, the early exit once every lane
has diverged) never change a lane's numbers, and fastmath stays off, so
vector and scalar epilogue code give the same bits: a row's metrics are the
same alone, in any batch, at any position and on any number of threads.
"""
import math

import numba
import numpy as np

from . import layout as L
from .derive import derive
from .fmath import TRIG_LIMIT, cbrt, sincos, update, where
from .jit import DISABLED, ijit, jit
from .model import (
    actuator_step,
    allocate,
    attitude_rhs,
    baseline_bracket,
    baseline_surface,
    command_filter,
    dhat_of,
    dhat_rate,
    diverged,
    divergence_code,
    filter_acceleration,
    finish_channel,
    finish_global,
    finish_position,
    harmonic_stages,
    is_baseline,
    lagged,
    levant_rhs,
    levant_v0,
    metric_step,
    ntsmc_bracket,
    ntsmc_surface,
    observer_rhs,
    omega_r,
    path_reference,
    pid_integral,
    position_metric_step,
    reference,
    reported_dhat,
    roll_pitch_yaw_a,
    rotor_inputs,
    sig_powers,
    sig_powers_53,
    speed,
    switch_sign_sat,
    switch_tanh,
    tilt_command,
    translational_rhs,
    with_step,
    without_observer,
)
from .noise import gaussian_pair
from .wind import (
    gust_shapes,
    initial_turbulence,
    second_order_output,
    turbulence_advance,
    turbulence_last_pair,
    turbulence_normals,
    with_gust,
    world_wind,
)

if L.N_NOISE_TONES != 8:  # pragma: no cover - _dnoise_ch spells the tones out
    raise RuntimeError("blocked._dnoise_ch sums 8 noise tones; update it with N_NOISE_TONES")


N_CH = L.N_CH
N_STATE = L.N_STATE
#: the work-array layout (core/layout.py), under the names callers know
LANES, N_ROWS, N_PATHS, DD_AT = L.LANES, L.N_ROWS, L.N_PATHS, L.DD_AT


@ijit
def _ch(j):
    """Row of channel j's first derived constant."""
    return L.R_C + L.D_CH + j * L.D_CH_STRIDE


# --------------------------------------------------------------------------
# Block set-up and finish (scalar code, once per lane).
# --------------------------------------------------------------------------
@jit
def _init_lane(w, l, row, c):
    """Derive the lane's constants and set its initial state (SPEC §3, §4):
    the plant from ``init.*``, the observer at z(0) = −K x1(0) (so ξ̂(0) = 0),
    the differentiator at r0(0) = d̂(0), r1(0) = 0."""
    derive(row, c)
    for k in range(L.N_DERIVED):
        w[(L.R_C + k) * L.LANES + l] = c[k]
    for k in range(L.N_PLANT):
        w[(L.R_Y + k) * L.LANES + l] = row[L.P_INIT + k]
    for j in range(N_CH):
        o = L.D_CH + j * L.D_CH_STRIDE
        x1 = row[L.P_INIT + 2 * j]
        z0 = -c[o + L.DC_K1] * x1
        w[(L.R_Y + L.OBS + 2 * j) * L.LANES + l] = z0
        w[(L.R_Y + L.OBS + 2 * j + 1) * L.LANES + l] = -c[o + L.DC_K2] * x1
        w[(L.R_Y + L.DIF + 2 * j) * L.LANES + l] = dhat_of(z0, x1, c[o + L.DC_K1])
        w[(L.R_Y + L.DIF + 2 * j + 1) * L.LANES + l] = 0.0
        w[(L.R_LASTOUT + j) * L.LANES + l] = -1.0
        w[(L.R_REF + j) * L.LANES + l] = c[o + L.DC_REF]     # r(t) of a constant
        w[(L.R_REFD + j) * L.LANES + l] = 0.0                # reference; _loop_ref
        w[(L.R_REFDD + j) * L.LANES + l] = 0.0               # moves the others
        for k in range(L.N_NOISE_TONES):
            r = L.R_TONE + 2 * (j * L.N_NOISE_TONES + k)
            p = c[o + L.DC_TONE_P + k]
            w[r * L.LANES + l] = math.sin(p)
            w[(r + 1) * L.LANES + l] = math.cos(p)
    w[L.R_PREF * L.LANES + l] = c[L.D_PX0]         # the x–y target (hover; _loop_position
    w[(L.R_PREF + 1) * L.LANES + l] = c[L.D_PY0]   # moves it along a path)
    for k in range(4):
        w[(L.R_PF + k) * L.LANES + l] = 0.0        # the command filter starts level, at rest
    for k in range(N_STATE):
        w[(L.R_T + k) * L.LANES + l] = w[(L.R_Y + k) * L.LANES + l]
    w[L.R_OMR * L.LANES + l] = 0.0       # rotors equal at the start: Ωr = 0
    _init_wind(w, l, c)
    w[L.R_ALIVE * L.LANES + l] = 1.0
    w[L.R_NDIV * L.LANES + l] = -1.0
    w[L.R_DIVBY * L.LANES + l] = 0.0
    w[L.R_DIVCH * L.LANES + l] = -1.0


@jit
def _init_wind(w, l, c):
    """The air's velocity rows at the mean wind (all that a lane without
    turbulence or gust ever sees; _loop_wind moves them where either is on),
    and the Dryden filters in their stationary law (SPEC §14)."""
    for k in range(3):
        w[(L.R_WIND + 3 * k) * L.LANES + l] = c[L.D_WIND_MX]
        w[(L.R_WIND + 3 * k + 1) * L.LANES + l] = c[L.D_WIND_MY]
        w[(L.R_WIND + 3 * k + 2) * L.LANES + l] = c[L.D_WIND_MZ]
    for k in range(3):
        w[(L.R_WS + k) * L.LANES + l] = w[(L.R_WIND + k) * L.LANES + l]
    x = np.zeros(6)
    initial_turbulence(c, x)
    for k in range(6):
        w[(L.R_TURB + k) * L.LANES + l] = x[k]


@jit
def _finish_lane(w, l, n_total, m):
    """The metric row from the lane's sums (model.finish_global, finish_channel)."""
    half = n_total // 2
    dt = w[(L.R_C + L.D_DT) * L.LANES + l]
    div = w[L.R_NDIV * L.LANES + l] >= 0.0
    n_eval = int(w[L.R_NDIV * L.LANES + l]) if div else n_total + 1
    n_late = n_eval - half if n_eval > half else 0
    t_last = finish_global(m, div, n_eval, w[L.R_NSAT * L.LANES + l], dt,
                           w[L.R_MAXW2 * L.LANES + l], w[L.R_MAXTW * L.LANES + l],
                           w[(L.R_C + L.D_TW_LIMIT) * L.LANES + l],
                           w[L.R_DIVBY * L.LANES + l], w[L.R_DIVCH * L.LANES + l])
    for j in range(N_CH):
        finish_channel(m, j, div, n_eval, n_late, t_last, n_total, dt,
                       w[(L.R_MAXE + j) * L.LANES + l], w[(L.R_SUME2 + j) * L.LANES + l],
                       w[(L.R_LATEE2 + j) * L.LANES + l], w[(L.R_LATEDT2 + j) * L.LANES + l],
                       w[(L.R_MAXU + j) * L.LANES + l], w[(L.R_SUMU2 + j) * L.LANES + l],
                       w[(L.R_TVU + j) * L.LANES + l], w[(L.R_ELAST + j) * L.LANES + l],
                       int(w[(L.R_LASTOUT + j) * L.LANES + l]), w[(L.R_MAXEL + j) * L.LANES + l])
    finish_position(m, n_eval, n_late, w[L.R_PSUM * L.LANES + l], w[L.R_PSUML * L.LANES + l],
                    w[L.R_PMAX * L.LANES + l], w[L.R_PMAXL * L.LANES + l])


@jit
def _kill_lane(w, l):
    """Mark lane l dead with a zero state (a padding lane, or one that diverged:
    its frozen values must not keep the block on a slow path)."""
    w[L.R_ALIVE * L.LANES + l] = 0.0
    for k in range(N_STATE):
        w[(L.R_Y + k) * L.LANES + l] = 0.0
        w[(L.R_T + k) * L.LANES + l] = 0.0


# --------------------------------------------------------------------------
# Disturbances (SPEC §2, §10) at the three stage times t_n, t_n + h/2, t_n + h
# into their own array ``dd`` (3, 2 N_CH, L.LANES): a stage reads its slice.
# --------------------------------------------------------------------------
@ijit
def _harmonic(w, l, t, o_amp, o_omega, o_phase, o_rot):
    """One sinusoid of a lane at the three stage times, by model.harmonic_stages
    from sin, cos of ω t_n + φ; and 1 if that argument is beyond TRIG_LIMIT."""
    arg = w[o_omega * L.LANES + l] * t + w[o_phase * L.LANES + l]
    s, c = sincos(arg)
    d0, d1, d2 = harmonic_stages(w[o_amp * L.LANES + l], s, c, w[o_rot * L.LANES + l],
                                 w[(o_rot + 1) * L.LANES + l], w[(o_rot + 2) * L.LANES + l],
                                 w[(o_rot + 3) * L.LANES + l])
    return d0, d1, d2, where(abs(arg) > TRIG_LIMIT, 1, 0)


@ijit
def _store_stages(dd, l, row, d0, d1, d2):
    dd[row * L.LANES + l] = d0
    dd[(2 * N_CH + row) * L.LANES + l] = d1
    dd[(4 * N_CH + row) * L.LANES + l] = d2


@ijit
def _dist_ch(w, dd, l, t, dt, j):
    o = _ch(j)
    d0, d1, d2, far = _harmonic(w, l, t, o + L.DC_TAU, o + L.DC_OMEGA, o + L.DC_PHASE,
                                o + L.DC_ROT)
    _store_stages(dd, l, j, d0, d1, d2)
    w[(L.R_DIST + j) * L.LANES + l] = d0
    return far


@ijit
def _step_ch(w, dd, l, t, dt, j):
    o = _ch(j)
    step = w[(o + L.DC_STEP) * L.LANES + l]
    ts = w[(o + L.DC_STEP_T) * L.LANES + l]
    d0 = with_step(dd[j * L.LANES + l], t, step, ts)
    dd[j * L.LANES + l] = d0
    a = dd[(2 * N_CH + j) * L.LANES + l]
    dd[(2 * N_CH + j) * L.LANES + l] = with_step(a, t + 0.5 * dt, step, ts)
    a = dd[(4 * N_CH + j) * L.LANES + l]
    dd[(4 * N_CH + j) * L.LANES + l] = with_step(a, t + dt, step, ts)
    w[(L.R_DIST + j) * L.LANES + l] = d0


@jit
def _loop_steps(w, dd, n):
    """The step disturbances, added to d_j once due (blocks that have one)."""
    for l in range(L.LANES):
        dt = w[(L.R_C + L.D_DT) * L.LANES + l]
        t = n * dt
        _step_ch(w, dd, l, t, dt, 0)
        _step_ch(w, dd, l, t, dt, 1)
        _step_ch(w, dd, l, t, dt, 2)
        _step_ch(w, dd, l, t, dt, 3)


@jit
def _loop_disturbance(w, dd, n):
    """d_j = τ sin(ω t + φ) at the stage times of step n, every lane; returns
    how many arguments left TRIG_LIMIT."""
    n_far = 0
    for l in range(L.LANES):
        dt = w[(L.R_C + L.D_DT) * L.LANES + l]
        t = n * dt
        n_far += (_dist_ch(w, dd, l, t, dt, 0) + _dist_ch(w, dd, l, t, dt, 1)
                  + _dist_ch(w, dd, l, t, dt, 2) + _dist_ch(w, dd, l, t, dt, 3))
    return n_far


@ijit
def _add_stages(dd, l, j, d0, d1, d2, on):
    """Add a term to the stage values of d_j where ``on``; returns d_j(t_n)."""
    a = dd[j * L.LANES + l]
    d = update(on, a + d0, a)
    dd[j * L.LANES + l] = d
    a = dd[(2 * N_CH + j) * L.LANES + l]
    dd[(2 * N_CH + j) * L.LANES + l] = update(on, a + d1, a)
    a = dd[(4 * N_CH + j) * L.LANES + l]
    dd[(4 * N_CH + j) * L.LANES + l] = update(on, a + d2, a)
    return d


@ijit
def _harm2_ch(w, dd, l, t, j):
    o = _ch(j)
    d0, d1, d2, far = _harmonic(w, l, t, o + L.DC_TAU2, o + L.DC_OMEGA2, o + L.DC_PHASE2,
                                o + L.DC_ROT2)
    on = w[(o + L.DC_TAU2) * L.LANES + l] != 0.0
    w[(L.R_DIST + j) * L.LANES + l] = _add_stages(dd, l, j, d0, d1, d2, on)
    return where(on, far, 0)


@jit
def _loop_harmonic2(w, dd, n):
    """The second harmonic τ2 sin(ω2 t + φ2) added to d_j (blocks that have one)."""
    n_far = 0
    for l in range(L.LANES):
        t = n * w[(L.R_C + L.D_DT) * L.LANES + l]
        n_far += (_harm2_ch(w, dd, l, t, 0) + _harm2_ch(w, dd, l, t, 1)
                  + _harm2_ch(w, dd, l, t, 2) + _harm2_ch(w, dd, l, t, 3))
    return n_far


@ijit
def _tone(w, l, j, k, amp):
    """Noise tone k of channel j at the three stage times (model.harmonic_stages)
    from the lane's phasor sin, cos(w_k t_n + p_k), which it then carries to
    t_{n+1} by the same exact angle addition: no sine to evaluate, and an
    argument that never grows (the phasor's rounding drift is about
    sqrt(n) ulp, 1e-14 after 20 s of 1 ms steps)."""
    r = L.R_TONE + 2 * (j * L.N_NOISE_TONES + k)
    rot = _ch(j) + L.DC_TONE_ROT + 4 * k
    s = w[r * L.LANES + l]
    c = w[(r + 1) * L.LANES + l]
    cdt = w[(rot + 2) * L.LANES + l]
    sdt = w[(rot + 3) * L.LANES + l]
    d0, d1, d2 = harmonic_stages(amp, s, c, w[rot * L.LANES + l], w[(rot + 1) * L.LANES + l],
                                 cdt, sdt)
    w[r * L.LANES + l] = s * cdt + c * sdt
    w[(r + 1) * L.LANES + l] = c * cdt - s * sdt
    return d0, d1, d2


@ijit
def _dnoise_ch(w, dd, l, j):
    amp = w[(_ch(j) + L.DC_NOISE_AMP) * L.LANES + l]
    a0, a1, a2 = _tone(w, l, j, 0, amp)
    b0, b1, b2 = _tone(w, l, j, 1, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 2, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 3, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 4, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 5, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 6, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    b0, b1, b2 = _tone(w, l, j, 7, amp)
    a0, a1, a2 = a0 + b0, a1 + b1, a2 + b2
    w[(L.R_DIST + j) * L.LANES + l] = _add_stages(dd, l, j, a0, a1, a2, amp != 0.0)


@jit
def _loop_disturbance_noise(w, dd):
    """Band-limited noise Σ_k a sin(w_k t + p_k), N_NOISE_TONES = 8 tones per
    channel, added to d_j (blocks that have it), after every other term."""
    # one lane loop per channel: with all 32 tones in one loop body LLVM's
    # dependence analysis gives up and the loop stays scalar
    for l in range(L.LANES):
        _dnoise_ch(w, dd, l, 0)
    for l in range(L.LANES):
        _dnoise_ch(w, dd, l, 1)
    for l in range(L.LANES):
        _dnoise_ch(w, dd, l, 2)
    for l in range(L.LANES):
        _dnoise_ch(w, dd, l, 3)


@ijit
def _matched_ch(w, dd, l, t, j):
    o = _ch(j)
    d0, d1, d2, far = _harmonic(w, l, t, o + L.DC_MAMP, o + L.DC_MOMEGA, o + L.DC_MPHASE,
                                o + L.DC_MROT)
    on = w[(o + L.DC_MAMP) * L.LANES + l] != 0.0
    _store_stages(dd, l, N_CH + j, where(on, d0, 0.0), where(on, d1, 0.0), where(on, d2, 0.0))
    return where(on, far, 0)


@jit
def _loop_matched(w, dd, n):
    """The matched disturbances m_j (blocks that have one; 0 in the others)."""
    n_far = 0
    for l in range(L.LANES):
        t = n * w[(L.R_C + L.D_DT) * L.LANES + l]
        n_far += (_matched_ch(w, dd, l, t, 0) + _matched_ch(w, dd, l, t, 1)
                  + _matched_ch(w, dd, l, t, 2) + _matched_ch(w, dd, l, t, 3))
    return n_far


@jit
def _libm_harmonic(w, l, t, o_amp, o_omega, o_phase, o_rot):
    """:func:`_harmonic` with libm's sin and cos (arguments beyond TRIG_LIMIT)."""
    arg = w[o_omega * L.LANES + l] * t + w[o_phase * L.LANES + l]
    return harmonic_stages(w[o_amp * L.LANES + l], math.sin(arg), math.cos(arg),
                           w[o_rot * L.LANES + l], w[(o_rot + 1) * L.LANES + l],
                           w[(o_rot + 2) * L.LANES + l], w[(o_rot + 3) * L.LANES + l])


@jit
def _far(w, l, t, o_omega, o_phase):
    return abs(w[o_omega * L.LANES + l] * t + w[o_phase * L.LANES + l]) > TRIG_LIMIT


@jit
def _fix_disturbance(w, dd, n):
    """The whole disturbance of each lane that has an argument beyond
    TRIG_LIMIT, again with libm (the same terms, in the same order, as the
    loops above; the noise tones, which need no sine, come after)."""
    for l in range(L.LANES):
        dt = w[(L.R_C + L.D_DT) * L.LANES + l]
        t = n * dt
        far = False
        for j in range(N_CH):
            o = _ch(j)
            far |= _far(w, l, t, o + L.DC_OMEGA, o + L.DC_PHASE)
            far |= _far(w, l, t, o + L.DC_MOMEGA, o + L.DC_MPHASE)
            far |= _far(w, l, t, o + L.DC_OMEGA2, o + L.DC_PHASE2)
        if not far:
            continue
        for j in range(N_CH):
            o = _ch(j)
            d0, d1, d2 = _libm_harmonic(w, l, t, o + L.DC_TAU, o + L.DC_OMEGA,
                                        o + L.DC_PHASE, o + L.DC_ROT)
            step = w[(o + L.DC_STEP) * L.LANES + l]
            ts = w[(o + L.DC_STEP_T) * L.LANES + l]
            d0 = with_step(d0, t, step, ts)
            d1 = with_step(d1, t + 0.5 * dt, step, ts)
            d2 = with_step(d2, t + dt, step, ts)
            if w[(o + L.DC_TAU2) * L.LANES + l] != 0.0:
                e0, e1, e2 = _libm_harmonic(w, l, t, o + L.DC_TAU2, o + L.DC_OMEGA2,
                                            o + L.DC_PHASE2, o + L.DC_ROT2)
                d0 += e0
                d1 += e1
                d2 += e2
            _store_stages(dd, l, j, d0, d1, d2)
            w[(L.R_DIST + j) * L.LANES + l] = d0
            if w[(o + L.DC_MAMP) * L.LANES + l] != 0.0:
                e0, e1, e2 = _libm_harmonic(w, l, t, o + L.DC_MAMP, o + L.DC_MOMEGA,
                                            o + L.DC_MPHASE, o + L.DC_MROT)
                _store_stages(dd, l, N_CH + j, e0, e1, e2)


# --------------------------------------------------------------------------
# Measurement noise (SPEC §10) and the trigonometry of a state.
# --------------------------------------------------------------------------
@ijit
def _noise_ch(w, l, j, upd, seed, k):
    """Channel j's output and rate noise of update k: streams 2j and 2j + 1,
    one Box–Muller pair; 0 where the std is 0; held where not ``upd``."""
    g_pos, g_vel = gaussian_pair(seed, j, k)
    sd = w[(L.R_C + L.D_NOISE_STD + 2 * j) * L.LANES + l]
    old = w[(L.R_MEAS + 2 * j) * L.LANES + l]
    w[(L.R_MEAS + 2 * j) * L.LANES + l] = update(upd, where(sd > 0.0, sd * g_pos, 0.0), old)
    sd = w[(L.R_C + L.D_NOISE_STD + 2 * j + 1) * L.LANES + l]
    old = w[(L.R_MEAS + 2 * j + 1) * L.LANES + l]
    w[(L.R_MEAS + 2 * j + 1) * L.LANES + l] = update(upd, where(sd > 0.0, sd * g_vel, 0.0), old)


@jit
def _loop_noise(w):
    """At a control update, the measurement noise of that update for every
    lane whose noise is on (blocks that have such a lane); held otherwise:
    output of channel j in stream 2j, its rate in 2j + 1, counter = update."""
    for l in range(L.LANES):
        upd = (w[L.R_CNT * L.LANES + l] == 0.0) & (w[(L.R_C + L.D_NOISE_ON) * L.LANES + l] != 0.0)
        seed = w[(L.R_C + L.D_NOISE_SEED) * L.LANES + l]
        k = w[L.R_NUPD * L.LANES + l]
        _noise_ch(w, l, 0, upd, seed, k)
        _noise_ch(w, l, 1, upd, seed, k)
        _noise_ch(w, l, 2, upd, seed, k)
        _noise_ch(w, l, 3, upd, seed, k)


@ijit
def _trig_one(w, l, k):
    x = w[(L.R_T + 2 * k) * L.LANES + l]
    s, c = sincos(x)
    w[(L.R_TRIG + 2 * k) * L.LANES + l] = s
    w[(L.R_TRIG + 2 * k + 1) * L.LANES + l] = c
    return where(abs(x) > TRIG_LIMIT, 1, 0)


@jit
def _loop_trig(w):
    """sin, cos of φ, θ, ψ of the stage state (rows L.R_T) into L.R_TRIG; returns
    how many angles are beyond TRIG_LIMIT."""
    n_far = 0
    for l in range(L.LANES):
        n_far += _trig_one(w, l, 0) + _trig_one(w, l, 1) + _trig_one(w, l, 2)
    return n_far


@jit
def _fix_trig(w):
    """libm's sin, cos for the angles beyond TRIG_LIMIT."""
    for l in range(L.LANES):
        for k in range(3):
            x = w[(L.R_T + 2 * k) * L.LANES + l]
            if abs(x) > TRIG_LIMIT:
                w[(L.R_TRIG + 2 * k) * L.LANES + l] = math.sin(x)
                w[(L.R_TRIG + 2 * k + 1) * L.LANES + l] = math.cos(x)


@ijit
def _mtrig_one(w, l, k):
    x = w[(L.R_Y + 2 * k) * L.LANES + l] + w[(L.R_MEAS + 2 * k) * L.LANES + l]
    s, c = sincos(x)
    w[(L.R_MTRIG + k) * L.LANES + l] = c
    return where(abs(x) > TRIG_LIMIT, 1, 0)


@jit
def _loop_measured_trig(w):
    """cos φ, cos θ of the measured state (b(x) of the altitude law) for blocks
    with measurement noise; libm beyond TRIG_LIMIT."""
    n_far = 0
    for l in range(L.LANES):
        n_far += _mtrig_one(w, l, 0) + _mtrig_one(w, l, 1)
    if n_far > 0:
        for l in range(L.LANES):
            for k in range(2):
                x = w[(L.R_Y + 2 * k) * L.LANES + l] + w[(L.R_MEAS + 2 * k) * L.LANES + l]
                if abs(x) > TRIG_LIMIT:
                    w[(L.R_MTRIG + k) * L.LANES + l] = math.cos(x)


# --------------------------------------------------------------------------
# The control law (SPEC §5, §10) at t_n, in three lane loops, with the
# block-level pow and tanh loops between them.
# --------------------------------------------------------------------------
@ijit
def _measured(w, l, k):
    """Plant state k as the controller and observers see it: the truth plus
    the measurement noise of the last update (0 unless noise.* is set)."""
    return w[(L.R_Y + k) * L.LANES + l] + w[(L.R_MEAS + k) * L.LANES + l]


@ijit
def _estimates(w, l, j, mode):
    """d̂ of channel j's observer and the estimate of dd̂/dt that
    ``control.derivative`` names (SPEC §3, §4), on the measured x1."""
    o = _ch(j)
    x1 = _measured(w, l, 2 * j)
    k1 = w[(o + L.DC_K1) * L.LANES + l]
    dh = dhat_of(w[(L.R_Y + L.OBS + 2 * j) * L.LANES + l], x1, k1)
    ddh = dhat_rate(mode, levant_v0(w[(L.R_Y + L.DIF + 2 * j) * L.LANES + l],
                                    w[(L.R_Y + L.DIF + 2 * j + 1) * L.LANES + l], dh,
                                    w[(o + L.DC_LAM0) * L.LANES + l]),
                    w[(L.R_Y + L.OBS + 2 * j + 1) * L.LANES + l], x1,
                    w[(o + L.DC_OOMEGA) * L.LANES + l], w[(o + L.DC_K2) * L.LANES + l])
    return dh, ddh


@ijit
def _law1_ch(w, l, j, kind, mode):
    dh, ddh = _estimates(w, l, j, mode)
    dh, ddh = without_observer(kind, dh, ddh)
    v = _measured(w, l, 2 * j + 1) + dh - w[(L.R_REFD + j) * L.LANES + l]
    w[(L.R_DHAT + j) * L.LANES + l] = dh
    w[(L.R_DDHAT + j) * L.LANES + l] = ddh
    w[(L.R_V + j) * L.LANES + l] = v
    return v


@ijit
def _store_powers(w, l, j, r):
    sig_pq, sig_2m = sig_powers_53(r)
    w[(L.R_SIGPQ + j) * L.LANES + l] = sig_pq
    w[(L.R_SIG2M + j) * L.LANES + l] = sig_2m


@jit
def _loop_law1(w):
    """d̂, its derivative and v = x2 + d̂ on the measured state, per kind; the
    5/3 powers of v (other p/q: :func:`_loop_pow`)."""
    for l in range(L.LANES):
        kind = w[(L.R_C + L.D_KIND) * L.LANES + l]
        mode = w[(L.R_C + L.D_DERIVATIVE) * L.LANES + l]
        # the cube roots are taken here, not inside a helper: numba's nested
        # inlining of their integer operations keeps LLVM from vectorising
        _store_powers(w, l, 0, cbrt(_law1_ch(w, l, 0, kind, mode)))
        _store_powers(w, l, 1, cbrt(_law1_ch(w, l, 1, kind, mode)))
        _store_powers(w, l, 2, cbrt(_law1_ch(w, l, 2, kind, mode)))
        _store_powers(w, l, 3, cbrt(_law1_ch(w, l, 3, kind, mode)))


@ijit
def _pow_ch(w, l, j):
    o = _ch(j)
    general = w[(o + L.DC_IS53) * L.LANES + l] == 0.0
    sig_pq, sig_2m = sig_powers(w[(L.R_V + j) * L.LANES + l], w[(o + L.DC_PQ) * L.LANES + l],
                                w[(o + L.DC_2MPQ) * L.LANES + l])
    old = w[(L.R_SIGPQ + j) * L.LANES + l]
    w[(L.R_SIGPQ + j) * L.LANES + l] = update(general, sig_pq, old)
    old = w[(L.R_SIG2M + j) * L.LANES + l]
    w[(L.R_SIG2M + j) * L.LANES + l] = update(general, sig_2m, old)


@ijit
def _ref_ch(w, l, j, t):
    o = _ch(j)
    r, rd, rdd = reference(w[(o + L.DC_RKIND) * L.LANES + l], t, w[(o + L.DC_REF) * L.LANES + l],
                           w[(o + L.DC_RAMP) * L.LANES + l], w[(o + L.DC_RRATE) * L.LANES + l],
                           w[(o + L.DC_ROMEGA) * L.LANES + l], w[(o + L.DC_RT0) * L.LANES + l],
                           w[(o + L.DC_RINV_DUR) * L.LANES + l])
    w[(L.R_REF + j) * L.LANES + l] = r
    w[(L.R_REFD + j) * L.LANES + l] = rd
    w[(L.R_REFDD + j) * L.LANES + l] = rdd


@jit
def _loop_ref(w, t):
    """r, ṙ, r̈ of every channel's reference at t = t_n (model.reference), for
    the blocks with a lane whose reference varies (a constant one gives r0, 0, 0)."""
    for l in range(L.LANES):
        _ref_ch(w, l, 0, t)
        _ref_ch(w, l, 1, t)
        _ref_ch(w, l, 2, t)
        _ref_ch(w, l, 3, t)


@ijit
def _advance_filter(w, l, i, first):
    """Command filter i (0: roll, 1: pitch) of the position loop one step on,
    with the command held since the last update (not at the first step)."""
    x = w[(L.R_PF + 2 * i) * L.LANES + l]
    v = w[(L.R_PF + 2 * i + 1) * L.LANES + l]
    xn, vn = command_filter(x, v, w[(L.R_PCMD + i) * L.LANES + l], w[(L.R_C + L.D_FW) * L.LANES + l],
                            w[(L.R_C + L.D_FE) * L.LANES + l], w[(L.R_C + L.D_DT) * L.LANES + l])
    w[(L.R_PF + 2 * i) * L.LANES + l] = where(first, x, xn)
    w[(L.R_PF + 2 * i + 1) * L.LANES + l] = where(first, v, vn)


@ijit
def _filter_refs(w, l, i, on):
    """Channel i's (roll, pitch) r, ṙ, r̈ from command filter i, where ``on``."""
    x = w[(L.R_PF + 2 * i) * L.LANES + l]
    v = w[(L.R_PF + 2 * i + 1) * L.LANES + l]
    a = filter_acceleration(x, v, w[(L.R_PCMD + i) * L.LANES + l], w[(L.R_C + L.D_FW) * L.LANES + l])
    _put(w, l, L.R_REF + i, x, on)
    _put(w, l, L.R_REFD + i, v, on)
    _put(w, l, L.R_REFDD + i, a, on)


@jit
def _loop_position(w, n, t):
    """The outer x–y loop at t_n (SPEC §12), for blocks with a lane that flies
    one: the path's reference; the command filters advanced to t_n; at an
    update the PD with feed-forward and the tilt commands; then the roll and
    pitch references from the filters, and the helix's climb."""
    first = n == 0
    c = L.R_C
    for l in range(L.LANES):
        on = w[(c + L.D_POS_ON) * L.LANES + l] != 0.0
        upd = w[L.R_CNT * L.LANES + l] == 0.0
        path = w[(c + L.D_PATH) * L.LANES + l]
        xr, xrd, xrdd, yr, yrd, yrdd = path_reference(
            path, t, w[(c + L.D_PX0) * L.LANES + l], w[(c + L.D_PY0) * L.LANES + l],
            w[(c + L.D_PR) * L.LANES + l], w[(c + L.D_POMEGA) * L.LANES + l],
            w[(c + L.D_PLEG) * L.LANES + l])
        w[L.R_PREF * L.LANES + l] = xr
        w[(L.R_PREF + 1) * L.LANES + l] = yr
        _advance_filter(w, l, 0, first)
        _advance_filter(w, l, 1, first)
        kp = w[(c + L.D_POS_KP) * L.LANES + l]
        kd = w[(c + L.D_POS_KD) * L.LANES + l]
        ax = xrdd + kp * (xr - w[(L.R_Y + L.X_X) * L.LANES + l]) + kd * (xrd - w[(L.R_Y + L.X_XD) * L.LANES + l])
        ay = yrdd + kp * (yr - w[(L.R_Y + L.X_Y) * L.LANES + l]) + kd * (yrd - w[(L.R_Y + L.X_YD) * L.LANES + l])
        spsi, cpsi = sincos(_measured(w, l, L.X_PSI))
        phid, thetad = tilt_command(ax, ay, spsi, cpsi, w[(c + L.D_G) * L.LANES + l],
                                    w[(c + L.D_MAX_TILT) * L.LANES + l])
        _put(w, l, L.R_PCMD, phid, upd & on)
        _put(w, l, L.R_PCMD + 1, thetad, upd & on)
        _filter_refs(w, l, 0, on)
        _filter_refs(w, l, 1, on)
        helix = on & (path == L.PATH_HELIX)
        climb = w[(c + L.D_PCLIMB) * L.LANES + l]
        _put(w, l, L.R_REF + 3, w[(L.R_REF + 3) * L.LANES + l] + climb * t, helix)
        _put(w, l, L.R_REFD + 3, w[(L.R_REFD + 3) * L.LANES + l] + climb, helix)


@jit
def _loop_pow(w):
    """sig^(p/q), sig^(2−p/q) of v for the lanes whose p/q is not 5/3."""
    for l in range(L.LANES):
        _pow_ch(w, l, 0)
        _pow_ch(w, l, 1)
        _pow_ch(w, l, 2)
        _pow_ch(w, l, 3)


@ijit
def _law2_ch(w, l, j, mode):
    o = _ch(j)
    e1 = _measured(w, l, 2 * j) - w[(L.R_REF + j) * L.LANES + l]
    s = ntsmc_surface(e1, w[(o + L.DC_INV_BETA) * L.LANES + l], w[(L.R_SIGPQ + j) * L.LANES + l])
    w[(L.R_S + j) * L.LANES + l] = s
    w[(L.R_SW + j) * L.LANES + l] = switch_sign_sat(s, mode, w[(o + L.DC_INV_BL) * L.LANES + l])


@jit
def _loop_law2(w):
    """The NTSMC's sliding variable s and sw(s) for sign and sat (the
    baselines': :func:`_loop_baselines`)."""
    for l in range(L.LANES):
        mode = w[(L.R_C + L.D_SWITCHING) * L.LANES + l]
        _law2_ch(w, l, 0, mode)
        _law2_ch(w, l, 1, mode)
        _law2_ch(w, l, 2, mode)
        _law2_ch(w, l, 3, mode)


@ijit
def _tanh_ch(w, l, j, on):
    sw = switch_tanh(w[(L.R_S + j) * L.LANES + l], w[(_ch(j) + L.DC_INV_BL) * L.LANES + l])
    old = w[(L.R_SW + j) * L.LANES + l]
    w[(L.R_SW + j) * L.LANES + l] = update(on, sw, old)


@jit
def _loop_tanh(w):
    """sw(s) = tanh(s/Φ) for the lanes that switch by tanh."""
    for l in range(L.LANES):
        on = w[(L.R_C + L.D_SWITCHING) * L.LANES + l] == L.SW_TANH
        _tanh_ch(w, l, 0, on)
        _tanh_ch(w, l, 1, on)
        _tanh_ch(w, l, 2, on)
        _tanh_ch(w, l, 3, on)


@ijit
def _input(w, l, j, kind, a):
    """−B of channel j's law, u = that over b: the NTSMC's (model.ntsmc_bracket),
    or the baselines' that :func:`_loop_baselines` left in rows R_BR."""
    o = _ch(j)
    b_nt = ntsmc_bracket(a, w[(L.R_SIG2M + j) * L.LANES + l], w[(L.R_DDHAT + j) * L.LANES + l],
                         w[(L.R_REFDD + j) * L.LANES + l], w[(L.R_SW + j) * L.LANES + l], w[(o + L.DC_BETA) * L.LANES + l],
                         w[(o + L.DC_QP) * L.LANES + l], w[(o + L.DC_L) * L.LANES + l])
    return -where(is_baseline(kind), w[(L.R_BR + j) * L.LANES + l], b_nt)


@ijit
def _baseline_ch(w, l, j, kind, mode, a, a0, rate, pid, period, sat_prev):
    """The baselines' s, sw(s) and B for channel j (model.baseline_surface,
    baseline_bracket), where the lane runs one."""
    o = _ch(j)
    on = is_baseline(kind)
    e1 = _measured(w, l, 2 * j) - w[(L.R_REF + j) * L.LANES + l]
    e2 = rate - w[(L.R_REFD + j) * L.LANES + l]
    v = w[(L.R_V + j) * L.LANES + l]
    s = baseline_surface(kind, e1, v, w[(o + L.DC_LSMC_C) * L.LANES + l])
    inv_bl = w[(o + L.DC_INV_BL) * L.LANES + l]
    sw = where(mode == L.SW_TANH, switch_tanh(s, inv_bl), switch_sign_sat(s, mode, inv_bl))
    br = baseline_bracket(kind, a, a0, v, e1, e2, w[(L.R_DDHAT + j) * L.LANES + l],
                          w[(L.R_REFDD + j) * L.LANES + l], sw,
                          w[(o + L.DC_L) * L.LANES + l], w[(o + L.DC_LSMC_C) * L.LANES + l],
                          w[(o + L.DC_PID_KP) * L.LANES + l], w[(o + L.DC_PID_KI) * L.LANES + l],
                          w[(o + L.DC_PID_KD) * L.LANES + l], w[(L.R_PIDI + j) * L.LANES + l])
    old = w[(L.R_S + j) * L.LANES + l]
    w[(L.R_S + j) * L.LANES + l] = update(on, s, old)
    old = w[(L.R_SW + j) * L.LANES + l]
    w[(L.R_SW + j) * L.LANES + l] = update(on, sw, old)
    w[(L.R_BR + j) * L.LANES + l] = br
    # then, at an update, the PID integral (the law above used the old one),
    # frozen while the previous update's command clipped a rotor
    old = w[(L.R_PIDI + j) * L.LANES + l]
    new = pid_integral(old, e1, period, sat_prev, w[(o + L.DC_PID_IMAX) * L.LANES + l])
    w[(L.R_PIDI + j) * L.LANES + l] = update(pid, new, old)


@jit
def _loop_baselines(w):
    """s, sw(s) and B of the linear SMC and the PID for the lanes that run one
    (blocks that have such a lane), after the NTSMC's (law 2, tanh)."""
    for l in range(L.LANES):
        kind = w[(L.R_C + L.D_KIND) * L.LANES + l]
        mode = w[(L.R_C + L.D_SWITCHING) * L.LANES + l]
        phid = _measured(w, l, L.X_PHID)
        thetad = _measured(w, l, L.X_THETAD)
        psid = _measured(w, l, L.X_PSID)
        a_roll, a_pitch, a_yaw = roll_pitch_yaw_a(
            phid, thetad, psid, w[L.R_OMR * L.LANES + l], w[(L.R_C + L.D_CA1) * L.LANES + l],
            w[(L.R_C + L.D_CA2) * L.LANES + l], w[(L.R_C + L.D_CA3) * L.LANES + l],
            w[(L.R_C + L.D_CA4) * L.LANES + l], w[(L.R_C + L.D_CA5) * L.LANES + l])
        g = w[(L.R_C + L.D_G) * L.LANES + l]
        every = w[(L.R_C + L.D_EVERY) * L.LANES + l]
        pid = (w[L.R_CNT * L.LANES + l] == 0.0) & (kind == L.K_PID)    # at an update
        period = every * w[(L.R_C + L.D_DT) * L.LANES + l]
        sat_prev = w[L.R_SATC * L.LANES + l] != 0.0
        _baseline_ch(w, l, 0, kind, mode, a_roll, 0.0, phid, pid, period, sat_prev)
        _baseline_ch(w, l, 1, kind, mode, a_pitch, 0.0, thetad, pid, period, sat_prev)
        _baseline_ch(w, l, 2, kind, mode, a_yaw, 0.0, psid, pid, period, sat_prev)
        _baseline_ch(w, l, 3, kind, mode, -g, -g, _measured(w, l, L.X_ZD), pid, period, sat_prev)


@ijit
def _hold_ch(w, l, j, kind, upd):
    """At an update: the d̂ and s of channel j that the metrics and the trace
    report until the next update."""
    old = w[(L.R_DHATH + j) * L.LANES + l]
    w[(L.R_DHATH + j) * L.LANES + l] = update(upd, reported_dhat(kind, w[(L.R_DHAT + j) * L.LANES + l]), old)
    old = w[(L.R_SH + j) * L.LANES + l]
    w[(L.R_SH + j) * L.LANES + l] = update(upd, w[(L.R_S + j) * L.LANES + l], old)


@ijit
def _rotor(w, l, i, wi, upd, delayed):
    """Rotor i: the squared speed commanded (held between updates; the previous
    update's with control.delay), applied unless there is a motor lag
    (:func:`_loop_lag`)."""
    nxt = w[(L.R_WNEXT + i) * L.LANES + l]
    cmd = update(upd, where(delayed, nxt, wi), w[(L.R_WAPP + i) * L.LANES + l])
    w[(L.R_WAPP + i) * L.LANES + l] = cmd
    w[(L.R_WNEXT + i) * L.LANES + l] = update(upd, wi, nxt)
    return cmd


@ijit
def _metrics_ch(w, l, j, i, n, live, late, first):
    """Channel j's online metrics at t_n: the true state, the applied input
    U[i], the d̂ of the last update."""
    o = _ch(j)
    sums = metric_step(
        w[(L.R_Y + 2 * j) * L.LANES + l] - w[(L.R_REF + j) * L.LANES + l],
        w[(L.R_U + i) * L.LANES + l],
        w[(L.R_DIST + j) * L.LANES + l] - w[(L.R_DHATH + j) * L.LANES + l], n, live, late, first,
        w[(o + L.DC_BAND) * L.LANES + l],
        w[(L.R_MAXE + j) * L.LANES + l], w[(L.R_ELAST + j) * L.LANES + l],
        w[(L.R_SUME2 + j) * L.LANES + l], w[(L.R_LASTOUT + j) * L.LANES + l],
        w[(L.R_MAXU + j) * L.LANES + l], w[(L.R_SUMU2 + j) * L.LANES + l],
        w[(L.R_TVU + j) * L.LANES + l], w[(L.R_UPREV + j) * L.LANES + l],
        w[(L.R_LATEE2 + j) * L.LANES + l], w[(L.R_LATEDT2 + j) * L.LANES + l],
        w[(L.R_MAXEL + j) * L.LANES + l])
    w[(L.R_MAXE + j) * L.LANES + l] = sums[0]
    w[(L.R_ELAST + j) * L.LANES + l] = sums[1]
    w[(L.R_SUME2 + j) * L.LANES + l] = sums[2]
    w[(L.R_LASTOUT + j) * L.LANES + l] = sums[3]
    w[(L.R_MAXU + j) * L.LANES + l] = sums[4]
    w[(L.R_SUMU2 + j) * L.LANES + l] = sums[5]
    w[(L.R_TVU + j) * L.LANES + l] = sums[6]
    w[(L.R_UPREV + j) * L.LANES + l] = sums[7]
    w[(L.R_LATEE2 + j) * L.LANES + l] = sums[8]
    w[(L.R_LATEDT2 + j) * L.LANES + l] = sums[9]
    w[(L.R_MAXEL + j) * L.LANES + l] = sums[10]


@jit
def _loop_law3(w, n):
    """Inputs, rotor map and the control hold at t_n.

    At a control update (the lane's countdown at 0) the law's command is
    allocated and clipped, and d̂, s and the PID integrals are updated. Every
    step: the held (or, with control.delay, the previous) command, the motor
    lag, and the applied U and Ωr through the plant's coefficients."""
    first = n == 0
    for l in range(L.LANES):
        live = w[L.R_ALIVE * L.LANES + l] != 0.0
        kind = w[(L.R_C + L.D_KIND) * L.LANES + l]
        upd = _countdown(w, l)
        a_roll, a_pitch, a_yaw = _nominal_a(w, l)
        # u = −B / b; for roll, pitch, yaw 1/b is a constant
        u2 = _input(w, l, 0, kind, a_roll) * w[(L.R_C + L.D_INV_CB) * L.LANES + l]
        u3 = _input(w, l, 1, kind, a_pitch) * w[(L.R_C + L.D_INV_CB + 1) * L.LANES + l]
        u4 = _input(w, l, 2, kind, a_yaw) * w[(L.R_C + L.D_INV_CB + 2) * L.LANES + l]
        # altitude: b = cos φ cos θ / m of the measured angles (Assumption 2 keeps it > 0)
        b_alt = _b_alt(w, l)
        g = w[(L.R_C + L.D_G) * L.LANES + l]
        u1 = _input(w, l, 3, kind, -g) / b_alt
        # the command's rotor speeds (nominal allocation, clipped)
        w1, w2, w3, w4, sat = _allocate(w, l, u1, u2, u3, u4)
        _hold_ch(w, l, 0, kind, upd)
        _hold_ch(w, l, 1, kind, upd)
        _hold_ch(w, l, 2, kind, upd)
        _hold_ch(w, l, 3, kind, upd)
        _actuate(w, l, first, live, upd, w1, w2, w3, w4, sat)


@ijit
def _countdown(w, l):
    """Whether t_n is a control update of lane l (its countdown at 0); moves
    the countdown and the update counter on."""
    every = w[(L.R_C + L.D_EVERY) * L.LANES + l]
    cnt = w[L.R_CNT * L.LANES + l]
    upd = cnt == 0.0
    w[L.R_CNT * L.LANES + l] = where(upd, every - 1.0, cnt - 1.0)
    w[L.R_NUPD * L.LANES + l] = w[L.R_NUPD * L.LANES + l] + where(upd, 1.0, 0.0)
    return upd


@ijit
def _nominal_a(w, l):
    """a(x) of the roll, pitch and yaw channels (SPEC §5) on the measured
    rates, with the controller's (nominal) constants."""
    return roll_pitch_yaw_a(
        _measured(w, l, L.X_PHID), _measured(w, l, L.X_THETAD), _measured(w, l, L.X_PSID),
        w[L.R_OMR * L.LANES + l], w[(L.R_C + L.D_CA1) * L.LANES + l],
        w[(L.R_C + L.D_CA2) * L.LANES + l], w[(L.R_C + L.D_CA3) * L.LANES + l],
        w[(L.R_C + L.D_CA4) * L.LANES + l], w[(L.R_C + L.D_CA5) * L.LANES + l])


@ijit
def _b_alt(w, l):
    """b of the altitude channel, cos φ cos θ / m of the measured angles
    (Assumption 2 keeps it > 0)."""
    noisy = w[(L.R_C + L.D_NOISE_ON) * L.LANES + l] != 0.0
    cphi = where(noisy, w[L.R_MTRIG * L.LANES + l], w[(L.R_TRIG + 1) * L.LANES + l])
    cth = where(noisy, w[(L.R_MTRIG + 1) * L.LANES + l], w[(L.R_TRIG + 3) * L.LANES + l])
    return cphi * cth * w[(L.R_C + L.D_INV_CM) * L.LANES + l]


@ijit
def _allocate(w, l, u1, u2, u3, u4):
    """The command's squared rotor speeds through the nominal allocation,
    clipped, and whether a rotor was (model.allocate)."""
    return allocate(
        u1, u2, u3, u4, w[(L.R_C + L.D_INV_KT) * L.LANES + l], w[(L.R_C + L.D_INV_KD) * L.LANES + l],
        w[(L.R_C + L.D_WLO2) * L.LANES + l], w[(L.R_C + L.D_WMAX2) * L.LANES + l])


@ijit
def _actuate(w, l, first, live, upd, w1, w2, w3, w4, sat):
    """The command w1..w4 (clipped: ``sat``) into force at an update (the
    previous one's with control.delay), the applied U and Ωr, and the
    saturation count; every law's last part of a step."""
    sat_prev = w[L.R_SATC * L.LANES + l] != 0.0
    satc = where(upd, sat, sat_prev)
    w[L.R_SATC * L.LANES + l] = where(satc, 1.0, 0.0)
    delayed = upd & (w[(L.R_C + L.D_DELAY) * L.LANES + l] != 0.0) & (not first)
    wa1 = _rotor(w, l, 0, w1, upd, delayed)
    wa2 = _rotor(w, l, 1, w2, upd, delayed)
    wa3 = _rotor(w, l, 2, w3, upd, delayed)
    wa4 = _rotor(w, l, 3, w4, upd, delayed)
    _apply(w, l, wa1, wa2, wa3, wa4, True)
    old = w[L.R_NSAT * L.LANES + l]
    w[L.R_NSAT * L.LANES + l] = update(live & satc, old + 1.0, old)


@ijit
def _apply(w, l, wa1, wa2, wa3, wa4, on):
    """The applied inputs through the plant's coefficients (model.rotor_inputs)
    and Ωr, from the applied squared speeds, where ``on``."""
    a1, a2, a3, a4 = rotor_inputs(wa1, wa2, wa3, wa4, w[(L.R_C + L.D_KT_PLANT) * L.LANES + l],
                                  w[(L.R_C + L.D_KD_PLANT) * L.LANES + l])
    _put(w, l, L.R_U, a1, on)
    _put(w, l, L.R_U + 1, a2, on)
    _put(w, l, L.R_U + 2, a3, on)
    _put(w, l, L.R_U + 3, a4, on)
    _put(w, l, L.R_U1M, a1 * w[(L.R_C + L.D_INV_M) * L.LANES + l], on)
    _put(w, l, L.R_U1MG, a1 * w[(L.R_C + L.D_INV_MG) * L.LANES + l], on)
    _put(w, l, L.R_OMR, omega_r(wa1, wa2, wa3, wa4), on)


@ijit
def _put(w, l, r, x, on):
    """Row r of lane l becomes x where ``on``."""
    w[r * L.LANES + l] = update(on, x, w[r * L.LANES + l])


@ijit
def _lag_one(w, l, i, lag, first):
    om = lagged(w[(L.R_OM + i) * L.LANES + l], speed(w[(L.R_WAPP + i) * L.LANES + l]), lag, first)
    w[(L.R_OM + i) * L.LANES + l] = om
    return om * om


@jit
def _loop_lag(w, n):
    """The first-order motor lag (blocks that have it): the applied speeds
    follow the commanded ones, Ω ← Ω_cmd + λ (Ω − Ω_cmd), and the applied U
    and Ωr are those of the lagged speeds, for the lanes with a lag."""
    first = n == 0
    for l in range(L.LANES):
        lag = w[(L.R_C + L.D_LAG) * L.LANES + l]
        wa1 = _lag_one(w, l, 0, lag, first)
        wa2 = _lag_one(w, l, 1, lag, first)
        wa3 = _lag_one(w, l, 2, lag, first)
        wa4 = _lag_one(w, l, 3, lag, first)
        _apply(w, l, wa1, wa2, wa3, wa4, lag > 0.0)


@jit
def _loop_metrics(w, n, late):
    """The online metrics at t_n (SPEC §7). A loop of its own: fused with
    _loop_law3, whose stores it reads, the loop is not vectorised."""
    first = n == 0
    for l in range(L.LANES):
        live = w[L.R_ALIVE * L.LANES + l] != 0.0
        # channel j is driven by U[i]: roll→U2, pitch→U3, yaw→U4, alt→U1
        # (SPEC §5; spelled out: a run-time tuple lookup would be a switch)
        _metrics_ch(w, l, 0, 1, n, live, late, first)
        _metrics_ch(w, l, 1, 2, n, live, late, first)
        _metrics_ch(w, l, 2, 3, n, live, late, first)
        _metrics_ch(w, l, 3, 0, n, live, late, first)
        w[L.R_MAXW2 * L.LANES + l], w[L.R_MAXTW * L.LANES + l] = actuator_step(
            live, w[L.R_WAPP * L.LANES + l], w[(L.R_WAPP + 1) * L.LANES + l],
            w[(L.R_WAPP + 2) * L.LANES + l], w[(L.R_WAPP + 3) * L.LANES + l],
            w[L.R_U1MG * L.LANES + l], w[L.R_MAXW2 * L.LANES + l], w[L.R_MAXTW * L.LANES + l])
        (w[L.R_PSUM * L.LANES + l], w[L.R_PSUML * L.LANES + l], w[L.R_PMAX * L.LANES + l],
         w[L.R_PMAXL * L.LANES + l]) = position_metric_step(
            live, late, w[(L.R_Y + L.X_X) * L.LANES + l] - w[L.R_PREF * L.LANES + l],
            w[(L.R_Y + L.X_Y) * L.LANES + l] - w[(L.R_PREF + 1) * L.LANES + l],
            w[(L.R_Y + L.X_Z) * L.LANES + l] - w[(L.R_REF + 3) * L.LANES + l],
            w[L.R_PSUM * L.LANES + l], w[L.R_PSUML * L.LANES + l], w[L.R_PMAX * L.LANES + l],
            w[L.R_PMAXL * L.LANES + l])


# --------------------------------------------------------------------------
# Wind (SPEC §14; core/wind.py): the air's velocity at the three stage times
# into rows L.R_WIND, for blocks that have turbulence or a gust.
# --------------------------------------------------------------------------
@ijit
def _c(w, l, k):
    """Derived constant k of lane l."""
    return w[(L.R_C + k) * L.LANES + l]


@ijit
def _turb_out(w, l, u, v1, v2, w1, w2):
    """(u, v, w) of the Dryden filters' states (their outputs)."""
    return (u, second_order_output(v1, v2, _c(w, l, L.D_TURB_V + 7), _c(w, l, L.D_TURB_V + 8)),
            second_order_output(w1, w2, _c(w, l, L.D_TURB_W + 7), _c(w, l, L.D_TURB_W + 8)))


@ijit
def _store_wind(w, l, k, along, across, up):
    """The mean wind and turbulence at stage time k in the world frame."""
    wx, wy, wz = world_wind(along, across, up, _c(w, l, L.D_WIND_CDIR), _c(w, l, L.D_WIND_SDIR))
    w[(L.R_WIND + 3 * k) * L.LANES + l] = wx
    w[(L.R_WIND + 3 * k + 1) * L.LANES + l] = wy
    w[(L.R_WIND + 3 * k + 2) * L.LANES + l] = wz


@ijit
def _turb_lane(w, l, n, fresh):
    """One lane's turbulence from t_n to t_{n+1} and the wind (without the
    gust) at the three stage times. ``fresh``: counter n + 1 is even, so
    the w filter's second normal comes from a new pair, whose other half is
    kept in row R_TURB + 5 for the next step (wind.turbulence_last_pair)."""
    r = L.R_TURB
    u, v1, v2, w1, w2 = (w[r * L.LANES + l], w[(r + 1) * L.LANES + l],
                         w[(r + 2) * L.LANES + l], w[(r + 3) * L.LANES + l],
                         w[(r + 4) * L.LANES + l])
    a0, b0, c0 = _turb_out(w, l, u, v1, v2, w1, w2)
    k = L.D_TURB_KEY
    g0, g1, g2, g3 = turbulence_normals(_c(w, l, k), _c(w, l, k + 1), _c(w, l, k + 2),
                                        _c(w, l, k + 3), n + 1)
    if fresh:
        g4, kept = turbulence_last_pair(_c(w, l, k + 4), _c(w, l, k + 5), n + 1)
        w[(r + 5) * L.LANES + l] = kept
    else:
        g4 = w[(r + 5) * L.LANES + l]
    tu, tv, tw = L.D_TURB_U, L.D_TURB_V, L.D_TURB_W
    u, v1, v2, w1, w2 = turbulence_advance(
        _c(w, l, L.D_TURB_ON) != 0.0, g0, g1, g2, g3, g4, u, v1, v2, w1, w2,
        _c(w, l, tu), _c(w, l, tu + 1), _c(w, l, tv), _c(w, l, tv + 1), _c(w, l, tv + 2),
        _c(w, l, tv + 3), _c(w, l, tv + 4), _c(w, l, tv + 5), _c(w, l, tv + 6),
        _c(w, l, tw), _c(w, l, tw + 1), _c(w, l, tw + 2), _c(w, l, tw + 3),
        _c(w, l, tw + 4), _c(w, l, tw + 5), _c(w, l, tw + 6))
    w[r * L.LANES + l] = u
    w[(r + 1) * L.LANES + l] = v1
    w[(r + 2) * L.LANES + l] = v2
    w[(r + 3) * L.LANES + l] = w1
    w[(r + 4) * L.LANES + l] = w2
    a1, b1, c1 = _turb_out(w, l, u, v1, v2, w1, w2)
    mean_u = _c(w, l, L.D_WIND_U)
    mean_w = _c(w, l, L.D_WIND_W)
    _store_wind(w, l, 0, mean_u + a0, b0, mean_w + c0)
    _store_wind(w, l, 1, mean_u + 0.5 * (a0 + a1), 0.5 * (b0 + b1), mean_w + 0.5 * (c0 + c1))
    _store_wind(w, l, 2, mean_u + a1, b1, mean_w + c1)


@ijit
def _add_gust(w, l, k, shape):
    for i in range(3):
        r = (L.R_WIND + 3 * k + i) * L.LANES + l
        w[r] = with_gust(w[r], _c(w, l, L.D_GUST_X + i), shape)


@ijit
def _gust_lane(w, l, n):
    """One lane's gust added to its wind at the three stage times."""
    dt = w[(L.R_C + L.D_DT) * L.LANES + l]
    o = L.D_GUST_ROT
    s0, s1, s2 = gust_shapes(n * dt, dt, _c(w, l, L.D_GUST_T0), _c(w, l, L.D_GUST_DUR),
                             _c(w, l, L.D_GUST_OMEGA), _c(w, l, o), _c(w, l, o + 1),
                             _c(w, l, o + 2), _c(w, l, o + 3))
    _add_gust(w, l, 0, s0)
    _add_gust(w, l, 1, s1)
    _add_gust(w, l, 2, s2)


@jit
def _loop_wind(w, n):
    """The wind at the three stage times of step n, every lane: the mean
    wind plus the turbulence, advanced from t_n to t_{n+1} (the exact step
    of its filters, the normals of counter n + 1) and linear in between
    (the midpoint stages take the mean of both ends), plus the gust at each
    stage time (zero where off). The turbulence and the gust are lane loops
    of their own, each run only if some lane of the block has it."""
    turb = 0
    gust = 0
    for l in range(L.LANES):
        turb += where(_c(w, l, L.D_TURB_ON) != 0.0, 1, 0)
        gust += where(_c(w, l, L.D_GUST_ON) != 0.0, 1, 0)
    if turb > 0 and (n + 1) % 2 == 0:      # a new pair for the w filter (every lane alike)
        for l in range(L.LANES):
            _turb_lane(w, l, n, True)
    elif turb > 0:
        for l in range(L.LANES):
            _turb_lane(w, l, n, False)
    else:           # the mean wind alone (the gust adds to it)
        for l in range(L.LANES):
            for k in range(3):
                w[(L.R_WIND + 3 * k) * L.LANES + l] = _c(w, l, L.D_WIND_MX)
                w[(L.R_WIND + 3 * k + 1) * L.LANES + l] = _c(w, l, L.D_WIND_MY)
                w[(L.R_WIND + 3 * k + 2) * L.LANES + l] = _c(w, l, L.D_WIND_MZ)
    if gust > 0:
        for l in range(L.LANES):
            _gust_lane(w, l, n)


@jit
def _wind_stage(w, k):
    """The wind at stage time k (0: t_n, 1: t_n + h/2, 2: t_n + h) into the
    rows L.R_WS that _loop_stage reads (a copy, so that its lane loop reads
    rows at constant offsets)."""
    for i in range(3 * L.LANES):
        w[L.R_WS * L.LANES + i] = w[(L.R_WIND + 3 * k) * L.LANES + i]


# --------------------------------------------------------------------------
# One RK4 stage of the 28-state right-hand side (SPEC §1, §3, §4) at the
# stage state (rows L.R_T) into rows L.R_D, then the stage's RK4 bookkeeping.
# --------------------------------------------------------------------------
@ijit
def _estimators_ch(w, l, j):
    """Observer (SPEC §3) and Levant differentiator (§4) derivatives of channel
    j, on the measured x1, x2."""
    o = _ch(j)
    x1 = w[(L.R_T + 2 * j) * L.LANES + l] + w[(L.R_MEAS + 2 * j) * L.LANES + l]
    x2 = w[(L.R_T + 2 * j + 1) * L.LANES + l] + w[(L.R_MEAS + 2 * j + 1) * L.LANES + l]
    z0 = w[(L.R_T + L.OBS + 2 * j) * L.LANES + l]
    k1 = w[(o + L.DC_K1) * L.LANES + l]
    dz0, dz1 = observer_rhs(x1, x2, z0, w[(L.R_T + L.OBS + 2 * j + 1) * L.LANES + l],
                            w[(o + L.DC_OOMEGA) * L.LANES + l], k1, w[(o + L.DC_K2) * L.LANES + l])
    dr0, dr1 = levant_rhs(w[(L.R_T + L.DIF + 2 * j) * L.LANES + l],
                          w[(L.R_T + L.DIF + 2 * j + 1) * L.LANES + l], dhat_of(z0, x1, k1),
                          w[(o + L.DC_LAM0) * L.LANES + l], w[(o + L.DC_LAM1) * L.LANES + l])
    w[(L.R_D + L.OBS + 2 * j) * L.LANES + l] = dz0
    w[(L.R_D + L.OBS + 2 * j + 1) * L.LANES + l] = dz1
    w[(L.R_D + L.DIF + 2 * j) * L.LANES + l] = dr0
    w[(L.R_D + L.DIF + 2 * j + 1) * L.LANES + l] = dr1


@jit
def _loop_stage(w, ds):
    """Plant, observers and differentiators at the stage state, every lane;
    ``ds`` holds the disturbances at the stage time, L.R_TRIG its trigonometry.

    ``ds`` is first copied into rows L.R_DS, so that the lane loop reads and
    writes ``w`` alone, at constant offsets: LLVM then proves at compile time
    that no load meets a store. Reading ``ds`` itself (a second array) makes
    it check that at run time, one comparison per pair of rows, about 100
    instructions per call."""
    for i in range(2 * N_CH * L.LANES):
        w[L.R_DS * L.LANES + i] = ds[i]
    for l in range(L.LANES):
        (w[(L.R_D + L.X_PHI) * L.LANES + l], w[(L.R_D + L.X_PHID) * L.LANES + l],
         w[(L.R_D + L.X_THETA) * L.LANES + l], w[(L.R_D + L.X_THETAD) * L.LANES + l],
         w[(L.R_D + L.X_PSI) * L.LANES + l], w[(L.R_D + L.X_PSID) * L.LANES + l]) = attitude_rhs(
            w[(L.R_T + L.X_PHID) * L.LANES + l], w[(L.R_T + L.X_THETAD) * L.LANES + l],
            w[(L.R_T + L.X_PSID) * L.LANES + l], w[L.R_OMR * L.LANES + l],
            w[(L.R_C + L.D_A1) * L.LANES + l], w[(L.R_C + L.D_A2) * L.LANES + l],
            w[(L.R_C + L.D_A3) * L.LANES + l], w[(L.R_C + L.D_A4) * L.LANES + l],
            w[(L.R_C + L.D_A5) * L.LANES + l], w[(L.R_C + L.D_B1) * L.LANES + l],
            w[(L.R_C + L.D_B2) * L.LANES + l], w[(L.R_C + L.D_B3) * L.LANES + l],
            w[(L.R_U + 1) * L.LANES + l], w[(L.R_U + 2) * L.LANES + l], w[(L.R_U + 3) * L.LANES + l],
            w[L.R_DS * L.LANES + l], w[(L.R_DS + 1) * L.LANES + l], w[(L.R_DS + 2) * L.LANES + l],
            w[(L.R_DS + N_CH) * L.LANES + l], w[(L.R_DS + N_CH + 1) * L.LANES + l], w[(L.R_DS + N_CH + 2) * L.LANES + l])
        (w[(L.R_D + L.X_Z) * L.LANES + l], w[(L.R_D + L.X_ZD) * L.LANES + l],
         w[(L.R_D + L.X_X) * L.LANES + l], w[(L.R_D + L.X_XD) * L.LANES + l],
         w[(L.R_D + L.X_Y) * L.LANES + l], w[(L.R_D + L.X_YD) * L.LANES + l]) = translational_rhs(
            w[(L.R_T + L.X_XD) * L.LANES + l], w[(L.R_T + L.X_YD) * L.LANES + l],
            w[(L.R_T + L.X_ZD) * L.LANES + l],
            w[L.R_TRIG * L.LANES + l], w[(L.R_TRIG + 1) * L.LANES + l], w[(L.R_TRIG + 2) * L.LANES + l],
            w[(L.R_TRIG + 3) * L.LANES + l], w[(L.R_TRIG + 4) * L.LANES + l], w[(L.R_TRIG + 5) * L.LANES + l],
            w[L.R_U1M * L.LANES + l], w[L.R_U1MG * L.LANES + l], w[(L.R_C + L.D_G) * L.LANES + l],
            w[(L.R_DS + 3) * L.LANES + l], w[(L.R_DS + N_CH + 3) * L.LANES + l],
            w[(L.R_C + L.D_DRAG) * L.LANES + l] != 0.0, w[(L.R_C + L.D_AX) * L.LANES + l],
            w[(L.R_C + L.D_AY) * L.LANES + l], w[(L.R_C + L.D_AZ) * L.LANES + l],
            w[L.R_WS * L.LANES + l], w[(L.R_WS + 1) * L.LANES + l], w[(L.R_WS + 2) * L.LANES + l])
        _estimators_ch(w, l, 0)
        _estimators_ch(w, l, 1)
        _estimators_ch(w, l, 2)
        _estimators_ch(w, l, 3)


@jit
def _fold(w, h, first):
    """The stage's derivative into the RK4 sums: K = k1 (``first``) or
    K + 2 k_i, and the next stage state y + h k_i. The block shares dt, so this
    is one flat loop over the contiguous rows of all states and lanes."""
    if first:
        for i in range(N_STATE * L.LANES):
            d = w[L.R_D * L.LANES + i]
            w[L.R_K * L.LANES + i] = d
            w[L.R_T * L.LANES + i] = w[L.R_Y * L.LANES + i] + h * d
    else:
        for i in range(N_STATE * L.LANES):
            d = w[L.R_D * L.LANES + i]
            w[L.R_K * L.LANES + i] = w[L.R_K * L.LANES + i] + 2.0 * d
            w[L.R_T * L.LANES + i] = w[L.R_Y * L.LANES + i] + h * d


#: |y| below which 28 finite states cannot sum to ±inf (the divergence test)
_SAFE = 1e300


@jit
def _loop_last(w, n, h6):
    """y_{n+1} = y + dt/6 (k1 + 2 k2 + 2 k3 + k4), stored in L.R_Y and L.R_T where
    the lane is live; then the divergence test (model.diverged) on the
    left-to-right sum of y_{n+1}, which is finite when every |y| < _SAFE and
    only otherwise formed. A lane that diverges gets a zero state. Returns the
    lanes alive."""
    n_live = 0
    for l in range(L.LANES):
        n_live += where(w[L.R_ALIVE * L.LANES + l] != 0.0, 1, 0)
    every = n_live == L.LANES      # then y_{n+1} goes to L.R_Y in the same pass
    small = 1
    for i in range(N_STATE * L.LANES):
        y = w[L.R_Y * L.LANES + i]
        y1 = y + h6 * (w[L.R_K * L.LANES + i] + w[L.R_D * L.LANES + i])
        w[L.R_T * L.LANES + i] = y1
        w[L.R_Y * L.LANES + i] = update(every, y1, y)
        small &= where(abs(y1) < _SAFE, 1, 0)
    if small == 0:
        for l in range(L.LANES):
            w[L.R_ACC * L.LANES + l] = 0.0
        for k in range(N_STATE):
            for l in range(L.LANES):
                w[L.R_ACC * L.LANES + l] = w[L.R_ACC * L.LANES + l] + w[(L.R_T + k) * L.LANES + l]
    if not every:
        for k in range(N_STATE):
            for l in range(L.LANES):
                keep = w[L.R_ALIVE * L.LANES + l] == 0.0
                y = where(keep, w[(L.R_Y + k) * L.LANES + l], w[(L.R_T + k) * L.LANES + l])
                w[(L.R_Y + k) * L.LANES + l] = y
                w[(L.R_T + k) * L.LANES + l] = y
    n_alive = 0
    n_died = 0
    for l in range(L.LANES):
        live = w[L.R_ALIVE * L.LANES + l] != 0.0
        acc = where(small != 0, 0.0, w[L.R_ACC * L.LANES + l])
        div = live & diverged(acc, w[(L.R_Y + L.X_PHI) * L.LANES + l],
                              w[(L.R_Y + L.X_THETA) * L.LANES + l], w[(L.R_Y + L.X_Z) * L.LANES + l],
                              w[(L.R_REF + 3) * L.LANES + l],
                              w[(L.R_C + L.D_MAX_ANGLE) * L.LANES + l],
                              w[(L.R_C + L.D_MAX_ALT_ERR) * L.LANES + l])
        old = w[L.R_NDIV * L.LANES + l]
        w[L.R_NDIV * L.LANES + l] = update(div, float(n + 1), old)
        w[L.R_ALIVE * L.LANES + l] = where(live & (not div), 1.0, 0.0)
        n_alive += where(live & (not div), 1, 0)
        n_died += where(div, 1, 0)
    if n_died > 0:
        for l in range(L.LANES):
            if w[L.R_NDIV * L.LANES + l] == n + 1:
                _record_divergence(w, l, where(small != 0, 0.0, w[L.R_ACC * L.LANES + l]))
                _kill_lane(w, l)
    return n_alive


@jit
def _record_divergence(w, l, acc):
    """Which test fired on lane l's y_{n+1} (model.divergence_code) and on
    which channel: φ's roll, θ's pitch, the altitude's alt; for a non-finite
    state the first channel (roll, pitch, yaw, alt) whose plant, observer or
    differentiator state is not finite (−1 when only their sum overflowed
    or the non-finite entry is x or y). Runs once per lane, as it dies."""
    code = divergence_code(acc, w[(L.R_T + L.X_PHI) * L.LANES + l],
                           w[(L.R_T + L.X_THETA) * L.LANES + l], w[(L.R_T + L.X_Z) * L.LANES + l],
                           w[(L.R_REF + 3) * L.LANES + l],
                           w[(L.R_C + L.D_MAX_ANGLE) * L.LANES + l],
                           w[(L.R_C + L.D_MAX_ALT_ERR) * L.LANES + l])
    ch = -1
    if code == L.DIV_PHI:
        ch = 0
    elif code == L.DIV_THETA:
        ch = 1
    elif code == L.DIV_ALT:
        ch = 3
    elif code == L.DIV_NONFINITE:
        for j in range(N_CH - 1, -1, -1):
            bad = False
            for k in (2 * j, 2 * j + 1, L.OBS + 2 * j, L.OBS + 2 * j + 1, L.DIF + 2 * j,
                      L.DIF + 2 * j + 1):
                bad = bad or not math.isfinite(w[(L.R_T + k) * L.LANES + l])
            if bad:
                ch = j
    w[L.R_DIVBY * L.LANES + l] = float(code)
    w[L.R_DIVCH * L.LANES + l] = float(ch)


@jit
def _control(w, n, pow_on, tanh_on, baseline_on, pow_, tanh_, baseline):
    """The control law at t_n, measurement to applied U: the built-in laws'
    lane loops (the option loops among them as :func:`_run_steps` says).

    The drivers reach the law through this one name: a user law's drivers
    (quadsmc.laws) are this module's step loop compiled in a module whose
    ``_control`` runs that law (core/lawloop.py)."""
    _loop_law1(w)
    if pow_on is not None and pow_:
        _loop_pow(w)
    _loop_law2(w)
    if tanh_on is not None and tanh_:
        _loop_tanh(w)
    if baseline_on is not None and baseline:
        _loop_baselines(w)
    _loop_law3(w, n)


# --------------------------------------------------------------------------
# The step loop, shared by both drivers.
# --------------------------------------------------------------------------
@jit
def _run_steps(w, dd, n0, n1, n_total, n_alive, paths, pow_on, tanh_on, noise_on, matched_on,
               harm2_on, dnoise_on, step_on, baseline_on, lag_on, ref_on, pos_on, wind_on):
    """Steps n0 <= n < n1 of the block whose work array is ``w`` and which has
    ``n_alive`` live lanes; returns the number alive afterwards. At each step:
    the disturbances at the stage times, the control law at t_n (measurement
    noise first, at an update), its metrics, then one classic RK4 step with U
    and Ωr held; at n == n_total only the law and its metrics. ``paths`` says
    which block-level option loops this block needs (``L.BLOCK_PATHS``).

    ``pow_on`` … ``wind_on`` (one per ``L.BLOCK_PATHS``, in that order) say at
    compile time which option loops are compiled in at all: ``None`` prunes
    that loop from this specialisation (numba removes a branch on ``arg is
    None`` before typing, so the loop is never compiled), ``1`` keeps it and
    ``paths`` decides per block. A study compiles only the loops its table
    uses (:func:`table_paths`); the paper scenario compiles none of them.
    """
    half = n_total // 2
    dt = w[(L.R_C + L.D_DT) * L.LANES]     # the same for every lane of the block
    h2 = 0.5 * dt
    h6 = dt / 6.0
    pow_ = paths[L.B_POW] != 0
    tanh_ = paths[L.B_TANH] != 0
    noise = paths[L.B_NOISE] != 0
    matched = paths[L.B_MATCHED] != 0
    harm2 = paths[L.B_HARM2] != 0
    dnoise = paths[L.B_DNOISE] != 0
    steps = paths[L.B_STEP] != 0
    baseline = paths[L.B_BASELINE] != 0
    lag_ = paths[L.B_LAG] != 0
    ref_ = paths[L.B_REF] != 0
    pos_ = paths[L.B_POS] != 0
    wind_ = paths[L.B_WIND] != 0
    for n in range(n0, n1):
        if n_alive == 0:
            break       # every lane of the block has diverged
        if ref_on is not None and ref_:
            _loop_ref(w, n * dt)
        n_far = _loop_disturbance(w, dd, n)
        if step_on is not None and steps:
            _loop_steps(w, dd, n)
        if harm2_on is not None and harm2:
            n_far += _loop_harmonic2(w, dd, n)
        if matched_on is not None and matched:
            n_far += _loop_matched(w, dd, n)
        if n_far > 0:
            _fix_disturbance(w, dd, n)
        if dnoise_on is not None and dnoise:
            _loop_disturbance_noise(w, dd)
        if wind_on is not None and wind_:
            _loop_wind(w, n)
        if noise_on is not None and noise:
            _loop_noise(w)
            _loop_measured_trig(w)
        if pos_on is not None and pos_:    # after the noise: it reads the measured ψ of this update
            _loop_position(w, n, n * dt)
        if _loop_trig(w) > 0:      # of y_n: for the law and the first stage
            _fix_trig(w)
        _control(w, n, pow_on, tanh_on, baseline_on, pow_, tanh_, baseline)
        if lag_on is not None and lag_:
            _loop_lag(w, n)
        _loop_metrics(w, n, n >= half)
        if n == n_total:
            break
        # classic RK4 with U and Ωr held
        if wind_on is not None and wind_:
            _wind_stage(w, 0)
        _loop_stage(w, dd[:L.DD_AT])
        _fold(w, h2, True)
        if _loop_trig(w) > 0:
            _fix_trig(w)
        if wind_on is not None and wind_:
            _wind_stage(w, 1)
        _loop_stage(w, dd[L.DD_AT:2 * L.DD_AT])
        _fold(w, h2, False)
        if _loop_trig(w) > 0:
            _fix_trig(w)
        _loop_stage(w, dd[L.DD_AT:2 * L.DD_AT])
        _fold(w, dt, False)
        if _loop_trig(w) > 0:
            _fix_trig(w)
        if wind_on is not None and wind_:
            _wind_stage(w, 2)
        _loop_stage(w, dd[2 * L.DD_AT:])
        n_alive = _loop_last(w, n, h6)
    return n_alive


@jit
def _block_paths(w, slot, b, paths):
    """Which option loops block b needs, from its live lanes."""
    for k in range(L.N_PATHS):
        paths[b, k] = 0
    for l in range(L.LANES):
        if slot[b * L.LANES + l] < 0:
            continue
        if w[(L.R_C + L.D_ANY_POW) * L.LANES + l] != 0.0:
            paths[b, L.B_POW] = 1
        if w[(L.R_C + L.D_SWITCHING) * L.LANES + l] == L.SW_TANH:
            paths[b, L.B_TANH] = 1
        if w[(L.R_C + L.D_NOISE_ON) * L.LANES + l] != 0.0:
            paths[b, L.B_NOISE] = 1
        if w[(L.R_C + L.D_ANY_MATCHED) * L.LANES + l] != 0.0:
            paths[b, L.B_MATCHED] = 1
        if w[(L.R_C + L.D_ANY_HARM2) * L.LANES + l] != 0.0:
            paths[b, L.B_HARM2] = 1
        if w[(L.R_C + L.D_ANY_DNOISE) * L.LANES + l] != 0.0:
            paths[b, L.B_DNOISE] = 1
        if w[(L.R_C + L.D_ANY_STEP) * L.LANES + l] != 0.0:
            paths[b, L.B_STEP] = 1
        if is_baseline(w[(L.R_C + L.D_KIND) * L.LANES + l]):
            paths[b, L.B_BASELINE] = 1
        if w[(L.R_C + L.D_LAG) * L.LANES + l] > 0.0:
            paths[b, L.B_LAG] = 1
        if w[(L.R_C + L.D_ANY_REF) * L.LANES + l] != 0.0:
            paths[b, L.B_REF] = 1
        if w[(L.R_C + L.D_POS_ON) * L.LANES + l] != 0.0:
            paths[b, L.B_POS] = 1
        if w[(L.R_C + L.D_WIND_ON) * L.LANES + l] != 0.0:
            paths[b, L.B_WIND] = 1


@jit
def _init_blocks(table, rows, W, slot, alive, paths):
    """Lane l of block b gets table row rows[b·L.LANES + l] (slot = that row), or,
    past the end of ``rows``, a dead copy of the last one (slot −1); then the
    block's live-lane count and option paths."""
    n_rows = rows.shape[0]
    c = np.empty(L.N_DERIVED)
    for b in range(W.shape[0]):
        w = W[b]
        for l in range(L.LANES):
            i = b * L.LANES + l
            _init_lane(w, l, table[rows[min(i, n_rows - 1)]], c)
            if i < n_rows:
                slot[i] = rows[i]
            else:
                slot[i] = -1
                _kill_lane(w, l)
        alive[b] = min(L.LANES, n_rows - b * L.LANES)
        _block_paths(w, slot, b, paths)


@jit
def _phase(W, b0, b1, n0, n1, n_total, paths, alive, pow_on, tanh_on, noise_on, matched_on,
           harm2_on, dnoise_on, step_on, baseline_on, lag_on, ref_on, pos_on, wind_on):
    """Steps [n0, n1) of blocks b0 .. b1 − 1: one share of a phase
    (:func:`_run_phase` runs the shares on threads; this releases the GIL).
    ``pow_on`` … ``pos_on`` are :func:`_run_steps`' compile-time switches."""
    for b in range(b0, b1):
        if alive[b] > 0:
            dd = _zeros_aligned(1, 3 * L.DD_AT)[0]
            alive[b] = _run_steps(W[b], dd, n0, n1, n_total, alive[b], paths[b], pow_on,
                                  tanh_on, noise_on, matched_on, harm2_on, dnoise_on, step_on,
                                  baseline_on, lag_on, ref_on, pos_on, wind_on)


@jit
def _compact(W, n_blocks, n_total, slot, alive, paths, metrics, final):
    """Write the metrics of the lanes that have died (of every lane if
    ``final``), then move the live lanes of the last blocks into the dead lanes
    of the first ones, so that ceil(live / L.LANES) blocks hold them all; returns
    that number. A lane's numbers are its column of the work array, all of
    which moves with it, so where it runs does not change them."""
    n_live = 0
    for b in range(n_blocks):
        w = W[b]
        for l in range(L.LANES):
            s = b * L.LANES + l
            if slot[s] >= 0 and (final or w[L.R_ALIVE * L.LANES + l] == 0.0):
                _finish_lane(w, l, n_total, metrics[slot[s]])
                slot[s] = -1
            if slot[s] >= 0:
                n_live += 1
    nb = (n_live + L.LANES - 1) // L.LANES
    d = 0
    for s in range(nb * L.LANES, n_blocks * L.LANES):
        if slot[s] < 0:
            continue
        while slot[d] >= 0:
            d += 1
        src, ls = W[s // L.LANES], s % L.LANES
        dst, ld = W[d // L.LANES], d % L.LANES
        for r in range(L.N_ROWS):
            dst[r * L.LANES + ld] = src[r * L.LANES + ls]
        slot[d] = slot[s]
        slot[s] = -1
    for b in range(nb):
        alive[b] = 0
        for l in range(L.LANES):
            alive[b] += 1 if slot[b * L.LANES + l] >= 0 else 0
        _block_paths(W[b], slot, b, paths)
    return nb


# --------------------------------------------------------------------------
# The drivers.
# --------------------------------------------------------------------------
#: The compile-time switches of :func:`_run_steps`, one per ``L.BLOCK_PATHS``:
#: ``None`` compiles that option loop out, ``1`` in.
ON = 1


def switches(mask):
    """``mask`` (one bool per ``L.BLOCK_PATHS``) as :func:`_run_steps`'
    compile-time switches: each distinct mask is one specialisation of the
    drivers, compiled (and cached) the first time it is used."""
    return tuple(ON if m else None for m in mask)


def union(*masks):
    """The mask that compiles in every loop of any of ``masks``."""
    return tuple(any(col) for col in zip(*masks)) if masks else (False,) * L.N_PATHS


def _check_switch_names():
    """The drivers' switch arguments are named after ``L.BLOCK_PATHS``, in its
    order (``POW`` -> ``pow_on``): a path added to the layout without its
    switch, or switches passed in another order, fail at import."""
    want = [f"{p.lower()}_on" for p in L.BLOCK_PATHS]
    for f in (_run_steps, _phase, _run_traced):
        code = getattr(f, "py_func", f).__code__
        got = list(code.co_varnames[code.co_argcount - L.N_PATHS:code.co_argcount])
        if got != want:  # pragma: no cover - a layout change without its switch
            raise RuntimeError(f"blocked.{code.co_name}: switch arguments {got} != {want}")


def _as_mask(paths):
    """A mask from a tuple of bools or a collection of ``L.BLOCK_PATHS`` names."""
    if isinstance(paths, (set, frozenset, list)) and all(isinstance(p, str) for p in paths):
        unknown = sorted(set(paths) - set(L.BLOCK_PATHS))
        if unknown:
            raise ValueError(f"paths: unknown option path(s) {', '.join(unknown)} "
                             f"(known: {', '.join(L.BLOCK_PATHS)})")
        return tuple(p in paths for p in L.BLOCK_PATHS)
    mask = tuple(bool(p) for p in paths)
    if len(mask) != L.N_PATHS:
        raise ValueError(f"paths: expected {L.N_PATHS} flags (one per {L.BLOCK_PATHS}); "
                         f"got {len(mask)}")
    return mask


@jit
def _table_paths(table, out):
    """out[k] = 1 if some row of ``table`` needs option loop k (the rule of
    :func:`_block_paths`, applied block by block)."""
    n = table.shape[0]
    W = np.zeros((1, L.N_ROWS * L.LANES))
    slot = np.empty(L.LANES, dtype=np.int64)
    alive = np.empty(1, dtype=np.int64)
    paths = np.zeros((1, L.N_PATHS), dtype=np.int64)
    rows = np.arange(n)
    for a in range(0, n, L.LANES):
        _init_blocks(table, rows[a:min(a + L.LANES, n)], W, slot, alive, paths)
        for k in range(L.N_PATHS):
            out[k] = max(out[k], paths[0, k])


def _paths_array(table):
    out = np.zeros(L.N_PATHS, dtype=np.int64)
    if table.shape[0]:
        _table_paths(np.ascontiguousarray(table, dtype=np.float64), out)
    return out


def table_paths(table):
    """Which option loops (``L.BLOCK_PATHS``) some row of ``table`` needs, as a
    tuple of bools: the specialisation of the drivers that runs it."""
    return tuple(bool(v) for v in _paths_array(table))


def path_names(mask):
    """The names of the option loops a mask compiles in."""
    return tuple(p for p, m in zip(L.BLOCK_PATHS, mask) if m)


def _check_mask(paths, mask):
    """Fail closed: a block needing an option loop that ``mask`` compiles out
    would silently skip it."""
    need = np.asarray(paths).reshape(-1, L.N_PATHS).any(axis=0)
    missing = [p for p, n, m in zip(L.BLOCK_PATHS, need, mask) if n and not m]
    if missing:
        raise ValueError(f"paths: the table needs the option loop(s) {', '.join(missing)}, "
                         "which the given paths leave out")


#: Steps per phase. Between phases every block stops at the same step and the
#: lanes still alive are packed into as few blocks as hold them (_compact): a
#: lane that diverged early (42 % of the default amplitude study, mostly within
#: its first second) no longer keeps computing in a block whose other lanes
#: live on. 250 steps: short enough to catch the early divergences, long
#: enough that the phase barrier and the packing cost nothing measurable.
PHASE = 250

#: Largest number of blocks simulated together (their work arrays live side
#: by side): 512 blocks = 8,192 rows.
MAX_BLOCKS = 512


@jit
def _zeros_aligned(n, m):
    """np.zeros((n, m)) starting on a 64-byte boundary (one cache line). numpy
    aligns to 16 bytes only; a row of L.LANES doubles is then split over two
    lines, and with 512-bit vectors every load and store of the lane loops
    straddles a line boundary. m · 8 is a multiple of 64 (LANES = 16), so every
    block's work array is aligned too. Jitted, so that the trace driver and
    :func:`_phase` align theirs as well (with numpy's alignment a traced
    run's speed moves by a third from one process to the next, with where its
    array happens to start)."""
    buf = np.zeros(n * m + 8)
    k = (-buf.ctypes.data % 64) // 8
    return buf[k:k + n * m].reshape(n, m)


def _serial(calls, width):
    """Run each of ``calls`` (functions of no argument) in turn."""
    for call in calls:
        call()


#: How the shares of a phase run: ``run_shares(calls, width)`` calls every
#: one of ``calls`` (functions of no argument; any order, up to ``width`` at
#: once) and returns when all are done. Serial here; importing ``quadsmc.engine``
#: installs a thread pool (``quadsmc/engine/threads.py``), so that the core itself
#: imports no threading. The shares are independent blocks, so how they are
#: run never changes a bit.
run_shares = _serial

#: Shares a phase is cut into per thread: a thread that is done early (its
#: blocks hold fewer live lanes) takes another.
SHARES_PER_THREAD = 4


def _run_phase(W, n_blocks, n0, n1, n_total, paths, alive, flags, width, drv):
    """Steps [n0, n1) of blocks 0 .. n_blocks − 1, on up to ``width`` threads:
    contiguous shares of the blocks, each one :func:`_phase` call.

    A plain loop with Python threads rather than a ``numba.prange``: a parfor
    costs about 4 s of compile per specialisation (numba's parfor lowering and
    its gufunc), more than the threads cost at run time (a call per share per
    250 steps)."""
    phase = drv._phase
    k = min(n_blocks, SHARES_PER_THREAD * width) if width > 1 else 1
    if k <= 1:
        phase(W, 0, n_blocks, n0, n1, n_total, paths, alive, *flags)
        return
    edges = [n_blocks * i // k for i in range(k + 1)]

    def share(b0, b1):
        return lambda: phase(W, b0, b1, n0, n1, n_total, paths, alive, *flags)
    run_shares([share(edges[i], edges[i + 1]) for i in range(k)], width)


def _run_group(table, rows, n_total, metrics, mask, drv):
    """Every step of the rows ``rows`` of ``table`` (one number of steps and
    one dt), phase by phase, packing the live lanes between phases, on the
    specialisation of the drivers ``drv`` that compiles the option loops of
    ``mask``."""
    n_blocks = -(-len(rows) // L.LANES)
    W = _zeros_aligned(n_blocks, L.N_ROWS * L.LANES)  # the sums and the memory start at 0
    slot = np.empty(n_blocks * L.LANES, dtype=np.int64)
    alive = np.empty(n_blocks, dtype=np.int64)
    paths = np.zeros((n_blocks, L.N_PATHS), dtype=np.int64)
    drv._init_blocks(table, rows, W, slot, alive, paths)
    _check_mask(paths, mask)
    flags = switches(mask)
    # this thread's setting (simulate.threads); one thread for the Python kernels
    width = 1 if DISABLED else numba.get_num_threads()
    for n0 in range(0, n_total + 1, PHASE):
        n1 = min(n0 + PHASE, n_total + 1)
        _run_phase(W, n_blocks, n0, n1, n_total, paths, alive, flags, width, drv)
        n_blocks = drv._compact(W, n_blocks, n_total, slot, alive, paths, metrics, n1 > n_total)
        if n_blocks == 0:
            break


def _check(table, metrics, drv):
    width = L.N_PARAMS + drv.N_LAW_COLUMNS
    if table.ndim != 2 or table.shape[1] != width:
        raise ValueError(f"table must have shape (N, {width}); got {table.shape}")
    n = table.shape[0]
    m = L.N_METRICS + drv.N_LAW_METRICS
    if (metrics.shape != (n, m) or metrics.dtype != np.float64
            or not metrics.flags.c_contiguous or not metrics.flags.writeable):
        raise ValueError(f"metrics must be a writable C-contiguous float64 array of shape "
                         f"({n}, {m})")


def run_batch_blocked(table, metrics, paths=None, drivers=None):
    """Simulate every row of ``table`` (N, P) into ``metrics`` (N, M), lane-blocked.

    Rows are grouped by (number of steps, ``sim.dt``) and each group (up to
    ``MAX_BLOCKS`` blocks at a time) run phase by phase (:func:`_run_group`).
    The number of threads is numba's (``numba.set_num_threads``). Every row's
    metric row is written. Returns ``metrics``.

    ``paths`` (default: :func:`table_paths` of ``table``) names the option
    loops to compile in; a superset is allowed (a study passes its own to
    every chunk, so that it compiles one specialisation), a subset is an error.

    ``drivers`` (default: this module, the built-in laws) is a user law's
    drivers (``quadsmc.laws``): a module with this one's ``_init_blocks``,
    ``_phase``, ``_compact`` and ``_run_traced`` compiled around that law, and
    ``N_LAW_COLUMNS``, the columns of the law's parameters that follow the
    ``L.N_PARAMS`` of ``table``, and ``N_LAW_METRICS``, the columns its
    metric rows have after ``L.N_METRICS`` (core/lawloop.py).
    """
    drv = _BUILTIN if drivers is None else drivers
    table = np.ascontiguousarray(table, dtype=np.float64)
    _check(table, metrics, drv)
    mask = table_paths(table) if paths is None else _as_mask(paths)
    metrics.fill(np.nan)
    # derive.n_steps: int(round(horizon / dt)), round half to even as np.rint
    steps = np.rint(table[:, L.P_HORIZON] / table[:, L.P_DT]).astype(np.int64)
    dts = table[:, L.P_DT]
    for n_total, dt in sorted(set(zip(steps.tolist(), dts.tolist()))):
        idx = np.flatnonzero((steps == n_total) & (dts == dt))
        for a in range(0, len(idx), MAX_BLOCKS * L.LANES):
            _run_group(table, idx[a:a + MAX_BLOCKS * L.LANES], int(n_total), metrics, mask, drv)
    return metrics


@jit
def _run_traced(table, rows, every, traces, n_records, metrics, pow_on, tanh_on, noise_on,
                matched_on, harm2_on, dnoise_on, step_on, baseline_on, lag_on, ref_on, pos_on,
                wind_on):
    """One lane per row, one step at a time (see :func:`run_traced`): not a
    parallel loop, which would cost a parfor's compile time for what is
    usually one traced sample."""
    for i in range(rows.shape[0]):
        W = _zeros_aligned(1, L.N_ROWS * L.LANES)
        slot = np.empty(L.LANES, dtype=np.int64)
        alive = np.empty(1, dtype=np.int64)
        paths = np.zeros((1, L.N_PATHS), dtype=np.int64)
        _init_blocks(table, rows[i:i + 1], W, slot, alive, paths)
        w = W[0]
        dd = _zeros_aligned(1, 3 * L.DD_AT)[0]
        dt = w[(L.R_C + L.D_DT) * L.LANES]
        n_total = int(w[(L.R_C + L.D_NSTEPS) * L.LANES])
        tr = traces[i]
        k = 0
        a = alive[0]     # 1; a literal 1 would make numba compile _run_steps once more
        for n in range(n_total + 1):
            rec = n % every == 0
            if rec:
                tr[k, L.T_T] = n * dt
                for s in range(L.N_PLANT):
                    tr[k, L.T_STATE + s] = w[(L.R_Y + s) * L.LANES]
            a = _run_steps(w, dd, n, n + 1, n_total, a, paths[0], pow_on, tanh_on,
                           noise_on, matched_on, harm2_on, dnoise_on, step_on, baseline_on,
                           lag_on, ref_on, pos_on, wind_on)
            if rec:
                for s in range(4):
                    tr[k, L.T_U + s] = w[(L.R_U + s) * L.LANES]
                for j in range(N_CH):
                    tr[k, L.T_D + j] = w[(L.R_DIST + j) * L.LANES]
                    tr[k, L.T_DHAT + j] = w[(L.R_DHATH + j) * L.LANES]
                    tr[k, L.T_S + j] = w[(L.R_SH + j) * L.LANES]
                    tr[k, L.T_REF + j] = w[(L.R_REF + j) * L.LANES]
                tr[k, L.T_PREF] = w[L.R_PREF * L.LANES]
                tr[k, L.T_PREF + 1] = w[(L.R_PREF + 1) * L.LANES]
                for s in range(3):
                    tr[k, L.T_WIND + s] = w[(L.R_WIND + s) * L.LANES]
                k += 1
            if a == 0:
                break
        n_records[i] = k
        _finish_lane(w, 0, n_total, metrics[i])


def run_traced(table, every, traces, n_records, metrics, paths=None, drivers=None):
    """Simulate every row of ``table`` (N, P) one lane each, recording row i
    into ``traces[i]`` (R, N_TRACE) every ``every`` steps; ``n_records[i]``
    gets the count and ``metrics[i]`` the metric row, the same bits as
    :func:`run_batch_blocked` gives that row. ``paths`` and ``drivers`` as there."""
    drv = _BUILTIN if drivers is None else drivers
    table = np.ascontiguousarray(table, dtype=np.float64)
    _check(table, metrics, drv)
    need = _paths_array(table)
    mask = tuple(bool(v) for v in need) if paths is None else _as_mask(paths)
    _check_mask(need, mask)
    metrics.fill(np.nan)
    drv._run_traced(table, np.arange(table.shape[0], dtype=np.int64), every, traces, n_records,
                    metrics, *switches(mask))
    return metrics


_check_switch_names()


class _Builtin:
    """This module's drivers (the built-in laws) under the names
    :func:`run_batch_blocked` takes a user law's drivers by."""

    N_LAW_COLUMNS = 0
    N_LAW_METRICS = 0
    _init_blocks = staticmethod(_init_blocks)
    _phase = staticmethod(_phase)
    _compact = staticmethod(_compact)
    _run_traced = staticmethod(_run_traced)


_BUILTIN = _Builtin
