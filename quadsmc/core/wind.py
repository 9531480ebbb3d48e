"""Wind at the vehicle (SPEC.md §14): a mean wind, Dryden turbulence and a
discrete 1-cosine gust, each equation once as a function of plain floats.

The turbulence is the low-altitude Dryden model of MIL-F-8785C §3.7 (the
same spectra as MIL-HDBK-1797's, which writes the lateral and vertical scales
as 2 L_v = L_u, 2 L_w = h): three independent components in the axes of the
mean wind — u along it, v across it (to its left), w up — each the output of
a shaping filter driven by white noise,

    Φ_u(ω) = σ_u² (2 L_u / (π V)) / (1 + (L_u ω / V)²)
    Φ_v(ω) = σ_v² (L_v / (π V)) (1 + 3 (L_v ω / V)²) / (1 + (L_v ω / V)²)²

(Φ_w as Φ_v with σ_w, L_w), one-sided over ω >= 0 so that ∫ Φ dω = σ²; V is
the speed of the air past the vehicle (Taylor's frozen turbulence). With
T = L / V the filters are u: 1/(1 + T s) and v, w: (1 + √3 T s)/(1 + T s)².

Each filter is advanced *exactly* over one step: its state is a linear SDE
dx = A x dt + B dW, and x_{n+1} = e^{A dt} x_n + chol(Q) g_n with
Q = ∫_0^dt e^{As} B Bᵀ e^{Aᵀs} ds and g_n standard normal, so the samples
x_0, x_1, ... have exactly the joint law of the continuous process at t_n
whatever dt is (their spectrum is the Dryden form aliased at the step). The
state starts in the stationary law, so the turbulence is there from t = 0.

No function here allocates or branches on a lane's value; the setup
functions (``*_coefficients``, :func:`derive_wind`) run once per sample.
"""
import math

import numpy as np

from . import layout as L
from .fmath import f2i, i2f, sincos, update, where
from .jit import ijit, jit
from .noise import gaussian_keyed, stream_key

#: first Box–Muller pair of the turbulence's generator streams (SPEC §14);
#: measurement noise uses pairs 0..3, the disturbance tones streams 1000..1063
TURB_PAIR = 1500


# --------------------------------------------------------------------------
# Exact one-step coefficients of the shaping filters
# --------------------------------------------------------------------------
@jit
def _exp_moments(h):
    """I_n(h) = ∫_0^h τ^n e^{−2τ} dτ for n = 0, 1, 2: by their power series
    Σ_k (−2)^k h^{n+k+1}/(k! (n+k+1)) for h <= 1 (the closed forms lose
    digits to cancellation there), else by the closed forms."""
    if h <= 1.0:
        i0 = 0.0
        i1 = 0.0
        i2 = 0.0
        term = h             # (−2)^k h^{k+1} / k!
        for k in range(60):
            i0 += term / (k + 1)
            i1 += term * h / (k + 2)
            i2 += term * h * h / (k + 3)
            term *= -2.0 * h / (k + 1)
        return i0, i1, i2
    e = math.exp(-2.0 * h)
    return (0.5 * (1.0 - e), 0.25 * (1.0 - e * (1.0 + 2.0 * h)),
            0.25 * (1.0 - e * (1.0 + 2.0 * h + 2.0 * h * h)))


@jit
def first_order_coefficients(sigma, length, speed, dt):
    """(φ, q, s0) of the u filter: u_{n+1} = φ u_n + q g_n with φ = e^{−dt/T},
    q = σ √(1 − φ²), T = L/V, and the stationary std s0 = σ of u_0 = s0 g."""
    t = length / speed
    phi = math.exp(-dt / t)
    return phi, sigma * math.sqrt(-math.expm1(-2.0 * dt / t)), sigma


@jit
def second_order_coefficients(sigma, length, speed, dt):
    """The v (or w) filter (1 + √3 T s)/(1 + T s)² in the canonical state
    x = (x1, ẋ1) of ẍ1 + 2a ẋ1 + a² x1 = white noise (unit intensity), a = 1/T,
    output y = K (a² x1 + √3 a x2) with K = σ √T (so var y = σ²).

    Returns (Φ11, Φ12, Φ21, Φ22, l11, l21, l22, c1, c2, p1, p2): Φ = e^{A dt}
    = e^{−h} [[1 + h, dt], [−a² dt, 1 − h]] (h = a dt); l the Cholesky factor
    of Q, Q11 = I_2(h)/a³, Q12 = (I_1 − I_2)/a², Q22 = (I_0 − 2 I_1 + I_2)/a;
    c = K (a², √3 a); p the stationary stds 1/(2 a^{3/2}), 1/(2 √a) (the
    stationary covariance is diagonal in these coordinates)."""
    t = length / speed
    a = 1.0 / t
    h = a * dt
    e = math.exp(-h)
    i0, i1, i2 = _exp_moments(h)
    q11 = i2 / (a * a * a)
    q12 = (i1 - i2) / (a * a)
    q22 = (i0 - 2.0 * i1 + i2) / a
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    k = sigma * math.sqrt(t)
    return (e * (1.0 + h), e * dt, -e * a * a * dt, e * (1.0 - h), l11, l21, l22,
            k * a * a, k * math.sqrt(3.0) * a, 0.5 / (a * math.sqrt(a)), 0.5 / math.sqrt(a))


# --------------------------------------------------------------------------
# One step of the filters (lane loops inline these)
# --------------------------------------------------------------------------
@ijit
def first_order_step(x, phi, q, g):
    """u_{n+1} = φ u_n + q g_n."""
    return phi * x + q * g


@ijit
def second_order_step(x1, x2, f11, f12, f21, f22, l11, l21, l22, g1, g2):
    """x_{n+1} = Φ x_n + chol(Q) (g1, g2)."""
    return (f11 * x1 + f12 * x2 + l11 * g1,
            f21 * x1 + f22 * x2 + l21 * g1 + l22 * g2)


@ijit
def second_order_output(x1, x2, c1, c2):
    """y = c1 x1 + c2 x2."""
    return c1 * x1 + c2 * x2


@ijit
def _key(bits):
    return np.uint64(f2i(bits))


@ijit
def turbulence_normals(k0, k1, k2, k3, counter):
    """Four of the five standard normals of one step at ``counter``: u's g0,
    v's g1 and g2, w's first g3 (Box–Muller pairs TURB_PAIR and TURB_PAIR + 1
    of :func:`noise.gaussian_pair`), from the four streams' keys ``k0`` ..
    ``k3`` (their bits as floats; see :func:`derive_wind`), so that a step
    hashes each stream once, not twice. w's second: :func:`turbulence_last_pair`."""
    g0, g1 = gaussian_keyed(_key(k0), _key(k1), counter)
    g2, g3 = gaussian_keyed(_key(k2), _key(k3), counter)
    return g0, g1, g2, g3


@ijit
def turbulence_last_pair(k4, k5, counter):
    """The Box–Muller pair whose halves are the w filter's second normal at
    two counters (SPEC §14): at an even ``counter`` c its cos half is that
    normal, and its sin half the one of c + 1, which a caller keeps for the
    next step; both are of counter c // 2. Five normals a step cost two and
    a half transforms, not three."""
    return gaussian_keyed(_key(k4), _key(k5), counter // 2)


# --------------------------------------------------------------------------
# The discrete gust and the wind in the world frame
# --------------------------------------------------------------------------
@ijit
def gust_shape(tau, cos_arg, duration):
    """The 1-cosine pulse (1 − cos(ω τ))/2 at τ = t − start (``cos_arg`` =
    cos(ω τ), ω = 2π/duration) for 0 <= τ <= duration, else 0: it rises from
    0 to 1 at mid-gust and returns to 0 with zero slope at both ends."""
    return where((tau >= 0.0) & (tau <= duration), 0.5 * (1.0 - cos_arg), 0.0)


@ijit
def gust_shapes(t, h, start, duration, omega, ch, sh, cdt, sdt):
    """The gust's shape at the stage times t, t + h/2 and t + h, from one
    sincos of ω (t − start) and the rotations ch, sh = cos, sin(ω h/2), cdt,
    sdt = cos, sin(ω h) (exact angle addition)."""
    tau = t - start
    s, c = sincos(omega * tau)
    return (gust_shape(tau, c, duration), gust_shape(tau + 0.5 * h, c * ch - s * sh, duration),
            gust_shape(tau + h, c * cdt - s * sdt, duration))


@ijit
def world_wind(along, across, up, cdir, sdir):
    """The mean wind and the turbulence in the world frame (x, y, z up) from
    their wind-axis components (along = mean speed + u, across = v, up =
    mean vertical + w; the mean wind blows toward the direction whose cos,
    sin are cdir, sdir)."""
    return along * cdir - across * sdir, along * sdir + across * cdir, up


@ijit
def with_gust(wind, peak, shape):
    """One component of the air's velocity with the gust's added: w + ĝ·shape."""
    return wind + peak * shape


# --------------------------------------------------------------------------
# Per-sample set-up (scalar code; derive.derive calls it)
# --------------------------------------------------------------------------
@jit
def derive_wind(row, c):
    """The wind's derived constants of one resolved parameter row into ``c``
    (the D_WIND_* ... D_GUST_* slots of layout)."""
    dt = row[L.P_DT]
    speed = row[L.P_WIND_SPEED]
    sd, cd = math.sin(row[L.P_WIND_DIR]), math.cos(row[L.P_WIND_DIR])
    c[L.D_WIND_CDIR] = cd
    c[L.D_WIND_SDIR] = sd
    c[L.D_WIND_U] = speed
    c[L.D_WIND_W] = row[L.P_WIND_W]
    c[L.D_WIND_MX] = speed * cd
    c[L.D_WIND_MY] = speed * sd
    c[L.D_WIND_MZ] = row[L.P_WIND_W]
    v = row[L.P_WIND_AIRSPEED]
    su, sv, sw = row[L.P_WIND_SIG_U], row[L.P_WIND_SIG_V], row[L.P_WIND_SIG_W]
    turb = (su > 0.0) | (sv > 0.0) | (sw > 0.0)
    c[L.D_TURB_ON] = 1.0 if turb else 0.0
    for k in range(L.N_TURB_U):
        c[L.D_TURB_U + k] = 0.0
    for k in range(2 * L.N_TURB_VW):
        c[L.D_TURB_V + k] = 0.0
    if turb:
        c[L.D_TURB_U], c[L.D_TURB_U + 1], c[L.D_TURB_U + 2] = first_order_coefficients(
            su, row[L.P_WIND_LEN_U], v, dt)
        for o, sig, length in ((L.D_TURB_V, sv, row[L.P_WIND_LEN_V]),
                               (L.D_TURB_W, sw, row[L.P_WIND_LEN_W])):
            co = second_order_coefficients(sig, length, v, dt)
            for k in range(L.N_TURB_VW):
                c[o + k] = co[k]
    gs, gc = math.sin(row[L.P_GUST_DIR]), math.cos(row[L.P_GUST_DIR])
    amp = row[L.P_GUST_AMP]
    gust = (amp != 0.0) | (row[L.P_GUST_W] != 0.0)
    c[L.D_GUST_X] = amp * gc
    c[L.D_GUST_Y] = amp * gs
    c[L.D_GUST_Z] = row[L.P_GUST_W]
    c[L.D_GUST_T0] = row[L.P_GUST_T0]
    dur = row[L.P_GUST_DUR]
    c[L.D_GUST_DUR] = dur
    om = 2.0 * math.pi / dur
    c[L.D_GUST_OMEGA] = om
    c[L.D_GUST_ON] = 1.0 if gust else 0.0
    c[L.D_GUST_ROT] = math.cos(0.5 * om * dt)
    c[L.D_GUST_ROT + 1] = math.sin(0.5 * om * dt)
    c[L.D_GUST_ROT + 2] = math.cos(om * dt)
    c[L.D_GUST_ROT + 3] = math.sin(om * dt)
    seed = row[L.P_NOISE_SEED]
    for k in range(6):
        c[L.D_TURB_KEY + k] = i2f(np.int64(stream_key(seed, 2 * TURB_PAIR + k)))
    c[L.D_WIND_ON] = 1.0 if (turb or gust) else 0.0


@jit
def initial_turbulence(c, x):
    """The filters' states at t_0, drawn from their stationary law with the
    normals of counter 0, into ``x`` (u, v1, v2, w1, w2), and in x[5] the w
    filter's second normal of counter 1 (see :func:`turbulence_last_pair`);
    all 0 without turbulence."""
    k = L.D_TURB_KEY
    g0, g1, g2, g3 = turbulence_normals(c[k], c[k + 1], c[k + 2], c[k + 3], 0)
    g4, g5 = turbulence_last_pair(c[k + 4], c[k + 5], 0)
    on = c[L.D_TURB_ON] != 0.0
    x[0] = c[L.D_TURB_U + 2] * g0 if on else 0.0
    x[1] = c[L.D_TURB_V + 9] * g1 if on else 0.0
    x[2] = c[L.D_TURB_V + 10] * g2 if on else 0.0
    x[3] = c[L.D_TURB_W + 9] * g3 if on else 0.0
    x[4] = c[L.D_TURB_W + 10] * g4 if on else 0.0
    x[5] = g5 if on else 0.0


@ijit
def turbulence_advance(on, g0, g1, g2, g3, g4, u, v1, v2, w1, w2, fu, qu,
                       v11, v12, v21, v22, vl11, vl21, vl22,
                       w11, w12, w21, w22, wl11, wl21, wl22):
    """The filters' states after one step, driven by the normals g0 .. g4
    (:func:`turbulence_normals`), where ``on``; unchanged (0) elsewhere."""
    nv1, nv2 = second_order_step(v1, v2, v11, v12, v21, v22, vl11, vl21, vl22, g1, g2)
    nw1, nw2 = second_order_step(w1, w2, w11, w12, w21, w22, wl11, wl21, wl22, g3, g4)
    return (update(on, first_order_step(u, fu, qu, g0), u), update(on, nv1, v1),
            update(on, nv2, v2), update(on, nw1, w1), update(on, nw2, w2))


@jit
def turbulence_series(c, n, out):
    """The turbulence (u, v, w) in wind axes at t_0 .. t_{n−1} into ``out``
    (n, 3), from a sample's derived constants ``c`` (its seed is in the
    generator keys): the kernel's filters
    (the same functions, one lane), for tests and plots of the spectrum."""
    xs = np.zeros(6)
    initial_turbulence(c, xs)
    u, v1, v2, w1, w2, kept = xs[0], xs[1], xs[2], xs[3], xs[4], xs[5]
    on = c[L.D_TURB_ON] != 0.0
    tu, tv, tw, k = L.D_TURB_U, L.D_TURB_V, L.D_TURB_W, L.D_TURB_KEY
    for i in range(n):
        out[i, 0] = u
        out[i, 1] = second_order_output(v1, v2, c[tv + 7], c[tv + 8])
        out[i, 2] = second_order_output(w1, w2, c[tw + 7], c[tw + 8])
        g0, g1, g2, g3 = turbulence_normals(c[k], c[k + 1], c[k + 2], c[k + 3], i + 1)
        if (i + 1) % 2 == 0:
            g4, kept = turbulence_last_pair(c[k + 4], c[k + 5], i + 1)
        else:
            g4 = kept
        u, v1, v2, w1, w2 = turbulence_advance(
            on, g0, g1, g2, g3, g4, u, v1, v2, w1, w2, c[tu], c[tu + 1],
            c[tv], c[tv + 1], c[tv + 2], c[tv + 3], c[tv + 4], c[tv + 5], c[tv + 6],
            c[tw], c[tw + 1], c[tw + 2], c[tw + 3], c[tw + 4], c[tw + 5], c[tw + 6])
