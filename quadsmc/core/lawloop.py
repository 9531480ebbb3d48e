"""A user law's part of the drivers: the lane loops that call a channel law
of plain floats (SPEC §13), and the two hooks by which the step loop of
:mod:`.blocked` runs it.

The step loop reaches the law only through the global names ``_control``
(the control law at t_n, measurement to applied U), ``_init_lane`` (a
lane's set-up) and ``_finish_lane`` (its metric row), and numba resolves a global when it compiles the function
that names it. So a law's drivers are :mod:`.blocked`'s own ``_init_blocks``,
``_run_steps``, ``_phase`` and ``_run_traced``, compiled in a module whose
hooks are this module's and whose ``_law_ch``
calls that law: ``quadsmc.laws`` writes that module, per law, from the
sources of these functions (one source, several drivers) and numba caches
it like any other. Compiled here, the functions below would call the
placeholder :func:`_law_ch`; nothing in the package does.

The law is evaluated every step, for every lane, like the built-in laws; at
a control update its u is the command and its new state is kept (between
updates both are discarded, so the law is, in effect, called at each update).
"""
import math

from . import layout as L
from .blocked import (
    _actuate,
    _allocate,
    _b_alt,
    _countdown,
    _estimates,
    _measured,
    _nominal_a,
)
from .blocked import _finish_lane as _finish_builtin_lane
from .blocked import _init_lane as _init_builtin_lane
from .fmath import update, where
from .jit import ijit, jit

#: the law's table columns per channel (set in a law's module)
_N_LAW_PARAMS = 0


@ijit
def _law_ch(w, l, j, t, period, upd, sat, mode, a, b):
    """Channel j's law at t_n (a law's module defines the real one): its
    inputs from the lane, the law's call, and u, the held d̂ and s and, at
    an update, the new state into their rows."""
    return _measured(w, l, 2 * j) + _estimates(w, l, j, mode)[0]


@jit
def _loop_law(w, n):
    """The law of every channel at t_n on the measured state (SPEC §13):
    t, the control period, the rotors' clipping at the last update, a(x)
    and b(x) with the nominal constants (SPEC §5)."""
    for l in range(L.LANES):
        dt = w[(L.R_C + L.D_DT) * L.LANES + l]
        t = n * dt
        period = w[(L.R_C + L.D_EVERY) * L.LANES + l] * dt
        upd = w[L.R_CNT * L.LANES + l] == 0.0
        sat = w[L.R_SATC * L.LANES + l] != 0.0
        mode = w[(L.R_C + L.D_DERIVATIVE) * L.LANES + l]
        a_roll, a_pitch, a_yaw = _nominal_a(w, l)
        _law_ch(w, l, 0, t, period, upd, sat, mode, a_roll, w[(L.R_C + L.D_CB1) * L.LANES + l])
        _law_ch(w, l, 1, t, period, upd, sat, mode, a_pitch, w[(L.R_C + L.D_CB2) * L.LANES + l])
        _law_ch(w, l, 2, t, period, upd, sat, mode, a_yaw, w[(L.R_C + L.D_CB3) * L.LANES + l])
        _law_ch(w, l, 3, t, period, upd, sat, mode, -w[(L.R_C + L.D_G) * L.LANES + l],
                _b_alt(w, l))


@ijit
def _law_u(w, l, j, n, upd, live):
    """The u channel j's law returned at t_n; NaN where it is not finite (so
    the command is NaN and the sample diverges at this step), and the first
    update at which a live lane's was not, in row LAWBAD."""
    u = w[(L.R_ULAW + j) * L.LANES + l]
    ok = math.isfinite(u)
    old = w[L.R_LAWBAD * L.LANES + l]
    w[L.R_LAWBAD * L.LANES + l] = update(upd & live & (not ok) & (old < 0.0), float(n), old)
    return where(ok, u, math.nan)


@jit
def _loop_law_actuate(w, n):
    """The laws' u into the rotor map and the control hold at t_n, as the
    built-in laws' (blocked._loop_law3): channel j drives U[i], roll→U2,
    pitch→U3, yaw→U4, alt→U1."""
    first = n == 0
    for l in range(L.LANES):
        live = w[L.R_ALIVE * L.LANES + l] != 0.0
        upd = _countdown(w, l)
        u2 = _law_u(w, l, 0, n, upd, live)
        u3 = _law_u(w, l, 1, n, upd, live)
        u4 = _law_u(w, l, 2, n, upd, live)
        u1 = _law_u(w, l, 3, n, upd, live)
        w1, w2, w3, w4, sat = _allocate(w, l, u1, u2, u3, u4)
        _actuate(w, l, first, live, upd, w1, w2, w3, w4, sat)


@jit
def _control(w, n, pow_on, tanh_on, baseline_on, pow_, tanh_, baseline):
    """The control law at t_n: the user law's two lane loops (the built-in
    laws' option switches do not apply to it)."""
    _loop_law(w, n)
    _loop_law_actuate(w, n)


@jit
def _init_lane(w, l, row, c):
    """A lane's set-up (blocked._init_lane) and the law's parameters from
    the columns after the table's ``L.N_PARAMS``: channel j's k-th at
    ``L.N_PARAMS + j·n + k`` for n parameters per channel. The law's state
    starts at 0."""
    _init_builtin_lane(w, l, row, c)
    for j in range(L.N_CH):
        for k in range(L.MAX_LAW_PARAMS):
            v = row[L.N_PARAMS + j * _N_LAW_PARAMS + k] if k < _N_LAW_PARAMS else 0.0
            w[(L.R_LAWP + j * L.MAX_LAW_PARAMS + k) * L.LANES + l] = v
        for k in range(L.MAX_LAW_STATE):
            w[(L.R_LAWZ + j * L.MAX_LAW_STATE + k) * L.LANES + l] = 0.0
    w[L.R_LAWBAD * L.LANES + l] = -1.0


#: metric columns a law's drivers write after L.N_METRICS: the time of the
#: first update whose u was not finite (NaN if none)
N_LAW_METRICS = 1


@jit
def _finish_lane(w, l, n_total, m):
    """The metric row (blocked._finish_lane) and, after its L.N_METRICS
    columns, the time of the first update at which the law's u was not
    finite (the sample diverged there), NaN if none."""
    _finish_builtin_lane(w, l, n_total, m)
    bad = w[L.R_LAWBAD * L.LANES + l]
    m[L.N_METRICS] = bad * w[(L.R_C + L.D_DT) * L.LANES + l] if bad >= 0.0 else math.nan
