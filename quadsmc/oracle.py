"""Plain-NumPy reference of the closed loop, written from SPEC.md §1–5 and §10.

This module exists so that tests can catch the numba kernel's mistakes: it
transcribes the specification a second time, independently of
:mod:`quadsmc.core` (whose functions it neither imports nor copies; it takes
only column indices and names from :mod:`quadsmc.scenario.params` and
:mod:`quadsmc.core.layout`). Speed is secondary; clarity is the point. Every
quantity is a NumPy array over the samples, shape ``(N,)``; the augmented state
is held as ``(28, N)`` so that ``y[i]`` is one state over all samples.

Conventions shared with the kernel (they are part of the contract):

* time ``t_n = n * dt``, computed, never accumulated;
* the control law is evaluated at the update steps ``n = 0, K, 2K, ...``
  (``K = control.every``, per row) on the *measured* state and its rotor
  command held until the next update (zero-order hold); the commanded U is
  mapped to squared rotor speeds through the nominal k, b, clipped, and the
  *applied* U and Ωr are recomputed from the applied speeds with the plant's
  coefficients (SPEC §1, §10);
* the law uses the Ωr of the speeds applied during the previous step
  (Ωr = 0 before the first step); the plant integrates step n with the speeds
  applied during step n;
* one classic RK4 step per integration step, stage times t, t + dt/2,
  t + dt/2, t + dt, over all 28 states (plant on the true state; observer and
  differentiator on the measured outputs and rates, the measurement noise held
  from the last update);
* ``sign(0) = 0``; general powers ``|v|**(p/q)`` (no cube-root shortcut).

Augmented state layout (``quadsmc.core.layout``): 12 plant states
``φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż, x, ẋ, y, ẏ``; observer ``z0, z1`` per channel;
differentiator ``r0, r1`` per channel; channel order roll, pitch, yaw, alt.
Channel j's output is state ``2j`` and its rate ``2j + 1``, so the measured
quantities are exactly the first eight plant states.

Readings of SPEC §10 where its text leaves a choice (the kernel agrees with
each; ``tests/test_oracle_options.py``):

* measurement noise starts at update 0: the initial observer and
  differentiator states (``z(0) = −K x1(0)``, ``r0(0) = d̂(0)``) use the true
  x1(0);
* between updates the recorded s and d̂ are those of the latest update;
* "the Ωr of the rotor speeds applied until then" is that of the speeds
  applied during the previous *step* (with motor lag they move every step);
* PID anti-windup under ``control.delay``: "the previous update's command" is
  the command *computed* at update k − 1 (whose allocation clipped a rotor),
  not the one applied during the previous interval; "clipped" means a squared
  speed strictly outside ``[w_lo, w_hi]`` before the clip;
* motor lag acts on the speeds Ω (not Ω²), and the applied U uses Ω·Ω;
* a disturbance step is on at the stage times ``n·dt + dt/2`` etc. that
  satisfy ``t ≥ step_time``.

What the reference does not model: divergence detection (a diverged sample
runs on with non-finite values; ``sim.max_angle`` and ``sim.max_alt_error``
never change a trajectory that stays finite) and the metrics of SPEC §7
(``metric.*.band``). Any parameter column it does not read at all must hold
its default (see :func:`simulate`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsmc.core import layout as L
from quadsmc.scenario.specs import SPECS, column

__all__ = [
    "Vehicle", "Channel", "Model", "simulate", "initial_state", "disturbances",
    "plant_rhs", "observer_rhs", "differentiator_rhs", "augmented_rhs",
    "rk4_step", "control_law", "allocate", "apply_rotors", "rotor_lag",
    "splitmix64", "uniform", "normal", "measurement_noise", "Wind", "wind_at",
]

#: Index of the input that drives each channel (roll→U2, pitch→U3, yaw→U4,
#: alt→U1) in an inputs array ordered U1..U4 (SPEC §5).
INPUT_OF_CHANNEL = (1, 2, 3, 0)
#: Number of measured plant states: output and rate of each channel (SPEC §10).
N_MEAS = 2 * L.N_CH


# ---------------------------------------------------------------------------
# Counter-based random numbers (SPEC §10)
# ---------------------------------------------------------------------------
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TWO_M53 = 2.0 ** -53


def splitmix64(z: np.ndarray) -> np.ndarray:
    """The SplitMix64 finaliser on uint64 arrays (wrapping arithmetic).

    ``z ← (z ⊕ z>>30)·0xBF58476D1CE4E5B9``, ``z ← (z ⊕ z>>27)·0x94D049BB133111EB``,
    ``z ← z ⊕ z>>31``.
    """
    z = np.asarray(z, dtype=np.uint64)
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform(seed, stream, counter) -> np.ndarray:
    """``U(seed, s, k)`` in (0, 1), a float64 array (SPEC §10).

    ``h = mix(mix((seed + 1)·γ + s) ⊕ ((k + 1)·γ))`` in uint64 arithmetic, then
    ``U = ((h >> 11) + 1)·2⁻⁵³·(1 − 2⁻⁵³)``.

    Parameters
    ----------
    seed, stream, counter : array_like of non-negative integers
        Broadcast together; converted to uint64.
    """
    seed = np.atleast_1d(np.asarray(seed, dtype=np.uint64))
    stream = np.atleast_1d(np.asarray(stream, dtype=np.uint64))
    counter = np.atleast_1d(np.asarray(counter, dtype=np.uint64))
    with np.errstate(over="ignore"):
        one = np.uint64(1)
        h = splitmix64(splitmix64((seed + one) * _GAMMA + stream) ^ ((counter + one) * _GAMMA))
    top = ((h >> np.uint64(11)) + np.uint64(1)).astype(np.float64)   # 1 .. 2**53, exact
    return top * _TWO_M53 * (1.0 - _TWO_M53)


def normal(seed, stream, counter) -> np.ndarray:
    """Standard normal ``G(seed, s, k)`` (SPEC §10): stream s is one half of
    the Box–Muller pair i = s // 2, ``r·cos θ`` for even s and ``r·sin θ`` for
    odd s, with ``r = √(−2 ln U(seed, 2i, k))`` and ``θ = 2π U(seed, 2i + 1, k)``."""
    stream = np.asarray(stream, dtype=np.uint64)
    pair = stream // np.uint64(2)
    u1 = uniform(seed, np.uint64(2) * pair, counter)
    u2 = uniform(seed, np.uint64(2) * pair + np.uint64(1), counter)
    r = np.sqrt(-2.0 * np.log(u1))
    theta = 2.0 * np.pi * u2
    return np.where(stream % np.uint64(2) == 0, r * np.cos(theta), r * np.sin(theta))


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Vehicle:
    """Rigid-body and rotor constants of SPEC §1, arrays of shape ``(N,)``.

    The reference holds two: the plant's (true, with the model-error scales of
    SPEC §10) and the controller's (nominal, straight from ``vehicle.*``).

    Attributes
    ----------
    g, m : ndarray
        Gravity (m/s²) and mass (kg).
    a1, a2, a3, a4, a5, b1, b2, b3 : ndarray
        ``a1 = (Iyy − Izz)/Ixx``, ``a2 = Jr/Ixx``, ``a3 = (Izz − Ixx)/Iyy``,
        ``a4 = Jr/Iyy``, ``a5 = (Ixx − Iyy)/Izz`` (1), ``b1 = l/Ixx``,
        ``b2 = l/Iyy`` (1/(kg·m)), ``b3 = 1/Izz`` (1/(kg·m²)).
    k, b : ndarray
        Rotor thrust (N·s²) and drag (N·m·s²) coefficients.
    """

    g: np.ndarray
    m: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    a3: np.ndarray
    a4: np.ndarray
    a5: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    b3: np.ndarray
    k: np.ndarray
    b: np.ndarray

    @classmethod
    def from_constants(cls, g, m, ixx, iyy, izz, jr, arm, k, b) -> Vehicle:
        """From mass (kg), inertias (kg·m²), rotor inertia Jr (kg·m²), arm
        length l (m) and the rotor coefficients k, b."""
        return cls(g=g, m=m, a1=(iyy - izz) / ixx, a2=jr / ixx, a3=(izz - ixx) / iyy,
                   a4=jr / iyy, a5=(ixx - iyy) / izz, b1=arm / ixx, b2=arm / iyy,
                   b3=1.0 / izz, k=k, b=b)


@dataclass(frozen=True)
class Channel:
    """One channel's disturbance, observer, differentiator, law and noise
    parameters. Every field is an array of shape ``(N,)`` unless stated.

    Attributes
    ----------
    tau, omega, phase : ndarray
        Mismatched disturbance ``τ sin(ω t + φ)`` (SPEC §2); τ in the unit of
        the channel's rate, ω in rad/s, φ in rad.
    tau2, omega2, phase2 : ndarray
        Its second harmonic ``τ2 sin(ω2 t + φ2)`` (SPEC §10), same units.
    step, step_time : ndarray
        A step ``+step`` added to d once ``t ≥ step_time`` (unit of the rate; s).
    tone_amp : ndarray
        Amplitude ``a = σ·√(2/8)`` of each band-limited noise tone (unit of the rate).
    tone_w, tone_p : ndarray (8, N)
        Tone frequencies (rad/s) and phases (rad), SPEC §10.
    m_amp, m_omega, m_phase : ndarray
        Matched disturbance ``m = m_amp sin(m_omega t + m_phase)`` on the
        input row (SPEC §1, §10), m_amp in the unit of the acceleration.
    omega_obs : ndarray
        Frequency the observer assumes, rad/s (SPEC §2–3).
    k1, k2 : ndarray
        Observer gains K = [k1, k2]ᵀ (SPEC §3).
    lam0, lam1 : ndarray
        Levant differentiator gains λ0, λ1 (SPEC §4).
    beta, p, q, L, phi : ndarray
        Sliding-surface gain β, exponents p, q, switching gain L and boundary
        layer Φ (SPEC §5; Φ in the unit of the output).
    lsmc_c : ndarray
        Slope c of the linear surface (1/s), ``control.kind = linear_smc``.
    kp, ki, kd, imax : ndarray
        PID gains (1/s², 1/s³, 1/s) and the integral clamp (unit of the
        output times s), ``control.kind = pid``.
    sigma_pos, sigma_vel : ndarray
        Standard deviation of the measurement noise on the output (rad or m)
        and on the rate (rad/s or m/s).
    ref : ndarray
        Set-point of the channel's output (rad, or m for altitude): the base
        r0 of the reference r(t) (SPEC §11).
    ref_kind, ref_amp, ref_rate, ref_omega, ref_start, ref_duration : ndarray
        Shape of r(t) (index into ``layout.REF_KINDS``), its amplitude A, ramp
        rate, sine frequency ω (rad/s), start time and quintic duration T (s).
    """

    tau: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    tau2: np.ndarray
    omega2: np.ndarray
    phase2: np.ndarray
    step: np.ndarray
    step_time: np.ndarray
    tone_amp: np.ndarray
    tone_w: np.ndarray
    tone_p: np.ndarray
    m_amp: np.ndarray
    m_omega: np.ndarray
    m_phase: np.ndarray
    omega_obs: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    lam0: np.ndarray
    lam1: np.ndarray
    beta: np.ndarray
    p: np.ndarray
    q: np.ndarray
    L: np.ndarray
    phi: np.ndarray
    lsmc_c: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    imax: np.ndarray
    sigma_pos: np.ndarray
    sigma_vel: np.ndarray
    ref: np.ndarray
    ref_kind: np.ndarray
    ref_amp: np.ndarray
    ref_rate: np.ndarray
    ref_omega: np.ndarray
    ref_start: np.ndarray
    ref_duration: np.ndarray


def _tone_stream(j: int, k: int) -> int:
    """Generator stream of tone k of channel j's disturbance noise (SPEC §10)."""
    return 1000 + 16 * j + k


@dataclass(frozen=True)
class Position:
    """The outer x–y loop of SPEC §12, arrays of shape ``(N,)``.

    on : bool (``control.position``); kp, kd : PD gains (1/s², 1/s);
    max_tilt : rad; wf : command-filter natural frequency, rad/s; path : index
    into ``layout.PATHS``; x0, y0 : origin (m); radius (m), period (s),
    climb (m/s).
    """

    on: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    max_tilt: np.ndarray
    wf: np.ndarray
    path: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    radius: np.ndarray
    period: np.ndarray
    climb: np.ndarray


@dataclass(frozen=True)
class Filter:
    """One Dryden shaping filter advanced exactly over a step (SPEC §14), for
    N rows: ``x_{n+1} = Phi x_n + Lq g``, output ``C x``, stationary start
    ``x_0 = Lp g``. Arrays ``(N, k, k)`` and ``(N, k)``, k = 1 (u) or 2 (v, w)."""

    Phi: np.ndarray
    Lq: np.ndarray
    Lp: np.ndarray
    C: np.ndarray

    @classmethod
    def dryden(cls, order: int, sigma, length, speed, dt, on) -> Filter:
        """From the transfer function σ √(2T/·) ... of SPEC §14 in the state
        coordinates the spec fixes: u: dx = −x/T dt + σ √(2/T) dW, output x;
        v, w: the controllable canonical form of 1/(s + a)² (x2 = ẋ1), output
        σ √T (a² x1 + √3 a x2), a = 1/T. Phi = expm(A dt) and the step's
        noise covariance Q by Van Loan's block exponential, the stationary
        covariance P by the Lyapunov equation A P + P Aᵀ + B Bᵀ = 0; rows
        that are off get zeros."""
        from scipy.linalg import cholesky, expm, solve_continuous_lyapunov
        n = len(sigma)
        k = order
        Phi, Lq, Lp, C = (np.zeros((n, k, k)), np.zeros((n, k, k)), np.zeros((n, k, k)),
                          np.zeros((n, k)))
        for i in np.flatnonzero(on):
            t = length[i] / speed[i]
            a = 1.0 / t
            if k == 1:
                A, B, c = np.array([[-a]]), np.array([[sigma[i] * np.sqrt(2.0 * a)]]), [1.0]
            else:
                A = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
                B = np.array([[0.0], [1.0]])
                c = sigma[i] * np.sqrt(t) * np.array([a * a, np.sqrt(3.0) * a])
            M = np.zeros((2 * k, 2 * k))
            M[:k, :k] = -A
            M[:k, k:] = B @ B.T
            M[k:, k:] = A.T
            E = expm(M * dt[i])
            Phi[i] = E[k:, k:].T
            Q = Phi[i] @ E[:k, k:]
            Lq[i] = cholesky(0.5 * (Q + Q.T), lower=True)
            P = solve_continuous_lyapunov(A, -B @ B.T)
            Lp[i] = cholesky(0.5 * (P + P.T), lower=True)
            C[i] = c
        return cls(Phi=Phi, Lq=Lq, Lp=Lp, C=C)


@dataclass(frozen=True)
class Wind:
    """The air's velocity (SPEC §14), arrays ``(N,)``: the mean wind (speed
    along its direction, vertical), the three Dryden filters u, v, w (in the
    mean wind's axes), the 1-cosine gust (vector, start, duration)."""

    speed: np.ndarray
    vertical: np.ndarray
    cos_dir: np.ndarray
    sin_dir: np.ndarray
    filters: tuple[Filter, Filter, Filter]
    gust: np.ndarray          # (3, N): x, y, z peak
    gust_start: np.ndarray
    gust_duration: np.ndarray

    @classmethod
    def from_table(cls, col, dt) -> Wind:
        v = col("wind.airspeed")
        sig = [col("wind.sigma_u"), col("wind.sigma_v"), col("wind.sigma_w")]
        length = [col("wind.length_u"), col("wind.length_v"), col("wind.length_w")]
        on = (sig[0] > 0) | (sig[1] > 0) | (sig[2] > 0)
        filters = (Filter.dryden(1, sig[0], length[0], v, dt, on),
                   Filter.dryden(2, sig[1], length[1], v, dt, on),
                   Filter.dryden(2, sig[2], length[2], v, dt, on))
        d, amp = col("wind.direction"), col("wind.gust.amplitude")
        gd = col("wind.gust.direction")
        return cls(speed=col("wind.speed"), vertical=col("wind.vertical"), cos_dir=np.cos(d),
                   sin_dir=np.sin(d), filters=filters,
                   gust=np.stack([amp * np.cos(gd), amp * np.sin(gd), col("wind.gust.vertical")]),
                   gust_start=col("wind.gust.start"), gust_duration=col("wind.gust.duration"))


#: generator streams of the turbulence's five normals per step (SPEC §14)
TURB_STREAMS = (3000, 3001, 3002, 3003, 3004)


def _turb_normals(seed, counter) -> list[np.ndarray]:
    """The five normals of ``counter`` (SPEC §14): streams 3000..3003 at the
    counter; the fifth is one half of stream pair 3004/3005 at counter // 2,
    the cos half (3004) at an even counter, the sin half (3005) at an odd one."""
    last = TURB_STREAMS[4] + counter % 2
    return [normal(seed, s, counter) for s in TURB_STREAMS[:4]] + [normal(seed, last, counter // 2)]


def turbulence_start(wind: Wind, seed) -> list[np.ndarray]:
    """The filters' states at t_0, ``[(N, 1), (N, 2), (N, 2)]``, from the
    stationary law with the normals of counter 0."""
    g = _turb_normals(seed, 0)
    parts = [g[:1], g[1:3], g[3:5]]
    return [np.einsum("nij,jn->ni", f.Lp, np.stack(p)) for f, p in zip(wind.filters, parts)]


def turbulence_step(wind: Wind, seed, counter, x):
    """The filters' states one step on, with the normals of ``counter``."""
    g = _turb_normals(seed, counter)
    parts = [g[:1], g[1:3], g[3:5]]
    return [np.einsum("nij,nj->ni", f.Phi, xi) + np.einsum("nij,jn->ni", f.Lq, np.stack(p))
            for f, xi, p in zip(wind.filters, x, parts)]


def turbulence_output(wind: Wind, x) -> list[np.ndarray]:
    """(u, v, w) of the filters' states, each ``(N,)``."""
    return [np.einsum("ni,ni->n", f.C, xi) for f, xi in zip(wind.filters, x)]


def wind_at(wind: Wind, t: float, turb) -> np.ndarray:
    """The air's velocity in the world frame at time t, ``(3, N)``, from the
    turbulence (u, v, w) at that time (``turb``)."""
    tau = t - wind.gust_start
    with np.errstate(all="ignore"):
        shape = np.where((tau >= 0) & (tau <= wind.gust_duration),
                         0.5 * (1.0 - np.cos(2.0 * np.pi / wind.gust_duration * tau)), 0.0)
    along, across, up = wind.speed + turb[0], turb[1], wind.vertical + turb[2]
    return np.stack([along * wind.cos_dir - across * wind.sin_dir + wind.gust[0] * shape,
                     along * wind.sin_dir + across * wind.cos_dir + wind.gust[1] * shape,
                     up + wind.gust[2] * shape])


@dataclass(frozen=True)
class Model:
    """All parameters of N samples, arrays of shape ``(N,)``.

    Attributes
    ----------
    plant, nominal : Vehicle
        The true vehicle (model-error scales applied) and the one the
        controller and the rotor allocation believe in.
    w_lo, w_hi : ndarray
        Bounds on the squared rotor speeds, rad²/s²:
        ``[max(0, omega_min²), omega_max²]``.
    lag : ndarray
        Motor-lag factor ``λ = exp(−dt/τ)`` per step (0 when τ = 0: no lag).
    drag : ndarray of bool
        Translational drag on (``plant.drag``).
    drag_x, drag_y, drag_z : ndarray
        Drag coefficients Ax, Ay, Az, kg/s.
    switching, derivative, kind : ndarray of int
        Mode numbers (``layout.SWITCHING``, ``layout.DERIVATIVE``,
        ``layout.CONTROLLERS``).
    every : ndarray of int
        Control update period K in steps.
    delay : ndarray of bool
        One-update command delay on.
    seed : ndarray of uint64
        ``noise.seed``.
    channels : tuple of Channel
        roll, pitch, yaw, alt.
    position : Position
        The outer x–y loop (SPEC §12).
    """

    plant: Vehicle
    nominal: Vehicle
    w_lo: np.ndarray
    w_hi: np.ndarray
    lag: np.ndarray
    drag: np.ndarray
    drag_x: np.ndarray
    drag_y: np.ndarray
    drag_z: np.ndarray
    switching: np.ndarray
    derivative: np.ndarray
    kind: np.ndarray
    every: np.ndarray
    delay: np.ndarray
    seed: np.ndarray
    channels: tuple[Channel, ...]
    position: Position
    wind: Wind

    @classmethod
    def from_table(cls, table: np.ndarray, read: set[str] | None = None) -> Model:
        """Read a resolved parameter table of shape ``(N, P)`` (see
        :func:`quadsmc.scenario.params.make_table`).

        ``read``, if given, collects the name of every column read (so that
        :func:`simulate` can refuse columns the reference ignores).
        """
        def col(name):
            if read is not None:
                read.add(name)
            return np.ascontiguousarray(table[:, column(name)], dtype=np.float64)

        g, m = col("vehicle.gravity"), col("vehicle.mass")
        ixx, iyy, izz = col("vehicle.ixx"), col("vehicle.iyy"), col("vehicle.izz")
        jr, arm = col("vehicle.rotor_inertia"), col("vehicle.arm_length")
        k, b = col("vehicle.thrust_coeff"), col("vehicle.drag_coeff")
        nominal = Vehicle.from_constants(g, m, ixx, iyy, izz, jr, arm, k, b)
        plant = Vehicle.from_constants(
            g, m * col("plant.mass_scale"), ixx * col("plant.ixx_scale"),
            iyy * col("plant.iyy_scale"), izz * col("plant.izz_scale"), jr, arm,
            k * col("plant.thrust_scale"), b * col("plant.torque_scale"))
        w_min, w_max = col("rotor.omega_min"), col("rotor.omega_max")
        dt, tau_m = col("sim.dt"), col("rotor.time_constant")
        with np.errstate(divide="ignore"):
            lag = np.where(tau_m > 0.0, np.exp(-dt / tau_m), 0.0)
        seed = col("noise.seed").astype(np.uint64)
        sig = {"angle": col("noise.angle_std"), "rate": col("noise.rate_std"),
               "alt": col("noise.alt_std"), "vz": col("noise.vz_std")}
        channels = []
        for j, ch in enumerate(L.CHANNELS):
            streams = np.array([_tone_stream(j, t) for t in range(L.N_NOISE_TONES)])
            bandwidth = col(f"dist.{ch}.noise_bandwidth")
            tone_w = bandwidth * uniform(seed[None, :], streams[:, None], 0)
            tone_p = 2.0 * np.pi * uniform(seed[None, :], streams[:, None], 1)
            channels.append(Channel(
                tau=col(f"dist.{ch}.amplitude"), omega=col(f"dist.{ch}.frequency"),
                phase=col(f"dist.{ch}.phase"),
                tau2=col(f"dist.{ch}.amplitude2"), omega2=col(f"dist.{ch}.frequency2"),
                phase2=col(f"dist.{ch}.phase2"),
                step=col(f"dist.{ch}.step"), step_time=col(f"dist.{ch}.step_time"),
                tone_amp=col(f"dist.{ch}.noise_std") * np.sqrt(2.0 / L.N_NOISE_TONES),
                tone_w=tone_w, tone_p=tone_p,
                m_amp=col(f"dist.{ch}.matched_amplitude"),
                m_omega=col(f"dist.{ch}.matched_frequency"),
                m_phase=col(f"dist.{ch}.matched_phase"),
                omega_obs=col(f"dist.{ch}.observer_frequency"),
                k1=col(f"gain.{ch}.k1"), k2=col(f"gain.{ch}.k2"),
                lam0=col(f"gain.{ch}.lambda0"), lam1=col(f"gain.{ch}.lambda1"),
                beta=col(f"gain.{ch}.beta"), p=col(f"gain.{ch}.p"),
                q=col(f"gain.{ch}.q"), L=col(f"gain.{ch}.L"),
                phi=col(f"gain.{ch}.boundary_layer"),
                lsmc_c=col(f"gain.{ch}.lsmc_c"),
                kp=col(f"gain.{ch}.pid_kp"), ki=col(f"gain.{ch}.pid_ki"),
                kd=col(f"gain.{ch}.pid_kd"), imax=col(f"gain.{ch}.pid_imax"),
                sigma_pos=sig["alt"] if ch == "alt" else sig["angle"],
                sigma_vel=sig["vz"] if ch == "alt" else sig["rate"],
                ref=col(f"ref.{ch}"), ref_kind=col(f"ref.{ch}.kind").astype(np.int64),
                ref_amp=col(f"ref.{ch}.amplitude"), ref_rate=col(f"ref.{ch}.rate"),
                ref_omega=col(f"ref.{ch}.frequency"), ref_start=col(f"ref.{ch}.start"),
                ref_duration=col(f"ref.{ch}.duration"),
            ))
        return cls(
            plant=plant, nominal=nominal,
            w_lo=np.maximum(0.0, w_min * w_min), w_hi=w_max * w_max, lag=lag,
            drag=col("plant.drag") == 1.0, drag_x=col("vehicle.drag_x"),
            drag_y=col("vehicle.drag_y"), drag_z=col("vehicle.drag_z"),
            switching=col("control.switching").astype(np.int64),
            derivative=col("control.derivative").astype(np.int64),
            kind=col("control.kind").astype(np.int64),
            every=col("control.every").astype(np.int64),
            delay=col("control.delay") == 1.0,
            seed=seed, channels=tuple(channels),
            position=Position(
                on=col("control.position") == 1.0, kp=col("control.position_kp"),
                kd=col("control.position_kd"), max_tilt=col("control.max_tilt"),
                wf=col("control.filter_bandwidth"), path=col("ref.path").astype(np.int64),
                x0=col("ref.x"), y0=col("ref.y"), radius=col("ref.path.radius"),
                period=col("ref.path.period"), climb=col("ref.path.climb_rate")),
            wind=Wind.from_table(col, dt),
        )


# ---------------------------------------------------------------------------
# Measurement (SPEC §10)
# ---------------------------------------------------------------------------
def measurement_noise(model: Model, update: np.ndarray) -> np.ndarray:
    """Noise added to the measured outputs and rates at an update; ``(8, N)``.

    Row ``2j`` is ``σ_pos·G(seed, 2j, k)``, row ``2j + 1`` is
    ``σ_vel·G(seed, 2j + 1, k)`` with k the update index (per sample); a σ of
    0 gives exactly 0 (rad, rad/s; m, m/s for altitude).
    """
    noise = np.empty((N_MEAS, model.seed.shape[0]))
    for j, ch in enumerate(model.channels):
        for row, sigma in ((2 * j, ch.sigma_pos), (2 * j + 1, ch.sigma_vel)):
            noise[row] = np.where(sigma == 0.0, 0.0,
                                  sigma * normal(model.seed, row, update))
    return noise


def measured(y: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The first eight plant states (each channel's output and rate) as the
    controller and observer see them: ``x + n``; shape ``(8, N)``."""
    return y[:N_MEAS] + noise


# ---------------------------------------------------------------------------
# Initial state (SPEC §3, §4, §6)
# ---------------------------------------------------------------------------
def initial_state(table: np.ndarray, model: Model) -> np.ndarray:
    """The augmented state at t = 0, shape ``(28, N)``.

    Plant from the ``init.*`` columns; observer ``z(0) = −K x1(0)`` so that
    ξ̂(0) = 0 (SPEC §3); differentiator ``r0(0) = d̂(0)``, ``r1(0) = 0`` (§4).
    Both use the true initial state (measurement noise starts at update 0).
    """
    n = table.shape[0]
    y = np.zeros((L.N_STATE, n))
    for i, name in enumerate(L.STATE_NAMES):
        y[i] = table[:, column("init." + name)]
    for j, ch in enumerate(model.channels):
        x1 = y[2 * j]
        y[L.OBS + 2 * j] = -ch.k1 * x1
        y[L.OBS + 2 * j + 1] = -ch.k2 * x1
        y[L.DIF + 2 * j] = _dhat(y, x1, ch, j)
        y[L.DIF + 2 * j + 1] = 0.0
    return y


# ---------------------------------------------------------------------------
# Disturbances (SPEC §2, §10)
# ---------------------------------------------------------------------------
def disturbances(t: float, model: Model) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """True disturbances at time ``t`` (s).

    Returns
    -------
    d : list of 4 ndarray (N,)
        Mismatched disturbance on the kinematic rows:
        ``τ sin(ω t + φ) + τ2 sin(ω2 t + φ2) + step·[t ≥ step_time]
        + Σ_k a sin(w_k t + p_k)`` (unit of the channel's rate).
    m : list of 4 ndarray (N,) or float
        Matched ``m_j`` on the input rows (the float 0.0 where a channel's
        matched amplitude is zero in every sample).
    """
    d: list = []
    for ch in model.channels:
        dj = ch.tau * np.sin(ch.omega * t + ch.phase)
        dj = dj + ch.tau2 * np.sin(ch.omega2 * t + ch.phase2)
        dj = dj + np.where(t >= ch.step_time, ch.step, 0.0)
        for w, p in zip(ch.tone_w, ch.tone_p):
            dj = dj + ch.tone_amp * np.sin(w * t + p)
        d.append(dj)
    m: list = [ch.m_amp * np.sin(ch.m_omega * t + ch.m_phase) if np.any(ch.m_amp != 0.0)
         else 0.0 for ch in model.channels]
    return d, m


# ---------------------------------------------------------------------------
# Right-hand sides (SPEC §1, §3, §4)
# ---------------------------------------------------------------------------
def plant_rhs(t: float, y: np.ndarray, model: Model, U: np.ndarray,
              omega_r: np.ndarray, wind: np.ndarray | None = None) -> np.ndarray:
    """Paper eq. 7 with disturbances and drag (SPEC §1, §10); returns ``(12, N)``.

    Uses the plant's (true) vehicle and the true state.

    Parameters
    ----------
    t : float
        Time, s (for the disturbances).
    y : ndarray (28, N)
        Augmented state; only the 12 plant states are read.
    model : Model
    U : ndarray (4, N)
        Applied inputs U1 [N], U2, U3, U4 [N·m], held over the step.
    omega_r : ndarray (N,)
        Ωr = Ω2 + Ω4 − Ω1 − Ω3 of the applied speeds, rad/s.
    wind : ndarray (3, N), optional
        The air's velocity x, y, z at t (SPEC §14); none: still air.
    """
    v = model.plant
    phi, phid, theta, thetad, psi, psid = y[0], y[1], y[2], y[3], y[4], y[5]
    u1, u2, u3, u4 = U
    d, m = disturbances(t, model)
    thrust = u1 / v.m
    dy = np.empty((L.N_PLANT, y.shape[1]))
    dy[L.X_PHI] = phid + d[0]
    dy[L.X_PHID] = v.a1 * thetad * psid - v.a2 * thetad * omega_r + v.b1 * u2 + m[0]
    dy[L.X_THETA] = thetad + d[1]
    dy[L.X_THETAD] = v.a3 * phid * psid + v.a4 * phid * omega_r + v.b2 * u3 + m[1]
    dy[L.X_PSI] = psid + d[2]
    dy[L.X_PSID] = v.a5 * phid * thetad + v.b3 * u4 + m[2]
    dy[L.X_Z] = y[L.X_ZD] + d[3]
    cphi, sphi, sth, cpsi, spsi = np.cos(phi), np.sin(phi), np.sin(theta), np.cos(psi), np.sin(psi)
    dy[L.X_ZD] = -v.g + cphi * np.cos(theta) * thrust + m[3]
    dy[L.X_X] = y[L.X_XD]
    dy[L.X_XD] = (cphi * sth * cpsi + sphi * spsi) * thrust
    dy[L.X_Y] = y[L.X_YD]
    dy[L.X_YD] = (cphi * sth * spsi - sphi * cpsi) * thrust
    # translational drag on the air-relative velocity −A·(v − v_wind)/m_plant
    # (subtracting an exact 0.0 where it is off)
    air = np.zeros((3, y.shape[1])) if wind is None else wind
    for row, a, wc in ((L.X_XD, model.drag_x, air[0]), (L.X_YD, model.drag_y, air[1]),
                       (L.X_ZD, model.drag_z, air[2])):
        dy[row] = dy[row] - np.where(model.drag, a * (y[row] - wc) / v.m, 0.0)
    return dy


def _dhat(y: np.ndarray, x1: np.ndarray, ch: Channel, j: int) -> np.ndarray:
    """d̂_j = C ξ̂ = C (z + K x1) = z0 + k1 x1 (SPEC §3), shape (N,); x1 as
    measured."""
    return y[L.OBS + 2 * j] + ch.k1 * x1


def observer_rhs(y: np.ndarray, xm: np.ndarray, model: Model) -> np.ndarray:
    """Chen's harmonic disturbance observer (SPEC §3); returns ``(8, N)``.

    Per channel ``ż = (A − K C) z + A K x1 − K (C K x1 + x2)`` with
    ``A = [[0, ω], [−ω, 0]]``, ``C = [1, 0]``, ``K = [k1, k2]ᵀ``, ω the
    observer's assumed frequency and x1, x2 the measured output and rate
    (``xm``, shape (8, N)).
    """
    dz = np.empty((L.N_OBS, y.shape[1]))
    for j, ch in enumerate(model.channels):
        w, k1, k2 = ch.omega_obs, ch.k1, ch.k2
        x1, x2 = xm[2 * j], xm[2 * j + 1]
        z0, z1 = y[L.OBS + 2 * j], y[L.OBS + 2 * j + 1]
        # (A − K C) z = [[−k1, ω], [−ω − k2, 0]] z
        akc_z0 = -k1 * z0 + w * z1
        akc_z1 = (-w - k2) * z0
        # A K x1 = [ω k2 x1, −ω k1 x1]
        ak_x0 = w * k2 * x1
        ak_x1 = -w * k1 * x1
        # C K x1 + x2 = k1 x1 + x2, the observer's model of ẋ1 without d
        inner = k1 * x1 + x2
        dz[2 * j] = akc_z0 + ak_x0 - k1 * inner
        dz[2 * j + 1] = akc_z1 + ak_x1 - k2 * inner
    return dz


def _levant_v0(r0: np.ndarray, r1: np.ndarray, f: np.ndarray,
               lam0: np.ndarray) -> np.ndarray:
    """v0 = −λ0 |r0 − f|^(1/2) sign(r0 − f) + r1 (SPEC §4), shape (N,)."""
    e = r0 - f
    return -lam0 * np.sqrt(np.abs(e)) * np.sign(e) + r1


def differentiator_rhs(y: np.ndarray, xm: np.ndarray, model: Model) -> np.ndarray:
    """Levant's first-order differentiator on f = d̂ (SPEC §4); ``(8, N)``.

    ``ṙ0 = v0``, ``ṙ1 = −λ1 sign(r0 − f)``, with d̂ computed from the
    (stage) observer state and the measured output ``xm[2j]``.
    """
    dr = np.empty((L.N_DIF, y.shape[1]))
    for j, ch in enumerate(model.channels):
        f = _dhat(y, xm[2 * j], ch, j)
        r0, r1 = y[L.DIF + 2 * j], y[L.DIF + 2 * j + 1]
        dr[2 * j] = _levant_v0(r0, r1, f, ch.lam0)
        dr[2 * j + 1] = -ch.lam1 * np.sign(r0 - f)
    return dr


def augmented_rhs(t: float, y: np.ndarray, model: Model, U: np.ndarray,
                  omega_r: np.ndarray, noise: np.ndarray,
                  wind: np.ndarray | None = None) -> np.ndarray:
    """ẏ of the 28-state closed loop with U, Ωr and the measurement noise
    ``noise`` (8, N) held, the air at ``wind`` (3, N); ``(28, N)``."""
    xm = measured(y, noise)
    return np.concatenate([plant_rhs(t, y, model, U, omega_r, wind),
                           observer_rhs(y, xm, model), differentiator_rhs(y, xm, model)])


def rk4_step(t: float, y: np.ndarray, model: Model, U: np.ndarray,
             omega_r: np.ndarray, noise: np.ndarray, dt: float,
             winds=(None, None, None)) -> np.ndarray:
    """One classic RK4 step from t to t + dt (SPEC §6); returns the new ``(28, N)``.

    U, Ωr and the measurement noise are constant over the step (ZOH); the
    disturbances are evaluated at the stage times t, t + dt/2, t + dt/2, t + dt;
    ``winds`` is the air's velocity (3, N) at t, t + dt/2 and t + dt (SPEC §14).
    """
    h = 0.5 * dt
    w0, wh, w1 = winds
    k1 = augmented_rhs(t, y, model, U, omega_r, noise, w0)
    k2 = augmented_rhs(t + h, y + h * k1, model, U, omega_r, noise, wh)
    k3 = augmented_rhs(t + h, y + h * k2, model, U, omega_r, noise, wh)
    k4 = augmented_rhs(t + dt, y + dt * k3, model, U, omega_r, noise, w1)
    return y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ---------------------------------------------------------------------------
# Control laws (SPEC §5, §10)
# ---------------------------------------------------------------------------
def _sig(v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """sig^a(v) = sign(v) |v|^a (general power)."""
    return np.sign(v) * np.abs(v) ** a


def _switch(s: np.ndarray, ch: Channel, mode: np.ndarray) -> np.ndarray:
    """sw(s): sign(s), sat(s/Φ) or tanh(s/Φ), chosen per sample by ``mode``."""
    return np.select(
        [mode == L.SW_SIGN, mode == L.SW_SAT],
        [np.sign(s), np.clip(s / ch.phi, -1.0, 1.0)],
        default=np.tanh(s / ch.phi))


def _dhat_rate(y: np.ndarray, x1: np.ndarray, ch: Channel, j: int,
               dhat: np.ndarray, mode: np.ndarray) -> np.ndarray:
    """The law's estimate of dd̂/dt, chosen per sample by ``mode`` (SPEC §4).

    Levant: v0 of the current differentiator state with f = d̂; model:
    ``C A ξ̂ = ω ξ̂_2 = ω (z1 + k2 x1)``; zero: 0. x1 is the measured output.
    """
    levant = _levant_v0(y[L.DIF + 2 * j], y[L.DIF + 2 * j + 1], dhat, ch.lam0)
    model_rate = ch.omega_obs * (y[L.OBS + 2 * j + 1] + ch.k2 * x1)
    return np.select([mode == L.DER_LEVANT, mode == L.DER_MODEL],
                     [levant, model_rate], default=0.0)


#: σ(x) = 10x³ − 15x⁴ + 6x⁵ of the quintic reference, highest power first
_QUINTIC = np.array([6.0, -15.0, 10.0, 0.0, 0.0, 0.0])


def reference_signal(ch: Channel, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, ṙ, r̈) of a channel's reference at time ``t`` (SPEC §11), per sample.

    With τ = t − start: constant r0; step r0 + A·[τ ≥ 0] (no feed-forward);
    ramp r0 + rate·max(τ, 0); sine r0 + A sin(ωτ); quintic r0 + A σ(τ/T) with
    σ the rest-to-rest quintic, held at σ(0) = 0 before and σ(1) = 1 after.
    """
    tau = t - ch.ref_start
    on = tau >= 0.0
    x = np.clip(tau / ch.ref_duration, 0.0, 1.0)
    d1, d2 = np.polyder(_QUINTIC, 1), np.polyder(_QUINTIC, 2)
    moving = (tau > 0.0) & (tau < ch.ref_duration)
    quintic = (np.polyval(_QUINTIC, x),
               np.where(moving, np.polyval(d1, x) / ch.ref_duration, 0.0),
               np.where(moving, np.polyval(d2, x) / ch.ref_duration ** 2, 0.0))
    w = ch.ref_omega
    zero = np.zeros_like(tau)
    shapes = {   # kind: (r − r0, ṙ, r̈)
        L.RK_CONSTANT: (zero, zero, zero),
        L.RK_STEP: (np.where(on, ch.ref_amp, 0.0), zero, zero),
        L.RK_RAMP: (ch.ref_rate * np.maximum(tau, 0.0), np.where(on, ch.ref_rate, 0.0), zero),
        L.RK_SINE: (ch.ref_amp * np.sin(w * tau), ch.ref_amp * w * np.cos(w * tau),
                    -ch.ref_amp * w * w * np.sin(w * tau)),
        L.RK_QUINTIC: tuple(ch.ref_amp * q for q in quintic),
    }
    out = [np.zeros_like(tau) for _ in range(3)]
    for kind, parts in shapes.items():
        for o, part in zip(out, parts):
            np.copyto(o, part, where=ch.ref_kind == kind)
    return ch.ref + out[0], out[1], out[2]


def path_signal(pos: Position, t: float) -> tuple[np.ndarray, ...]:
    """(x_r, ẋ_r, ẍ_r, y_r, ẏ_r, ÿ_r) of the x–y path at t (SPEC §12)."""
    R = pos.radius
    w = 2.0 * np.pi / pos.period
    c, s = np.cos(w * t), np.sin(w * t)
    c2, s2 = np.cos(2.0 * w * t), np.sin(2.0 * w * t)
    zero = np.zeros_like(R)
    # waypoints: corners of the square, one rest-to-rest quintic per leg
    leg = pos.period / 4.0
    k = np.floor(t / leg)
    frac = t / leg - k
    side = np.mod(k, 4.0)
    d1, d2 = np.polyder(_QUINTIC, 1), np.polyder(_QUINTIC, 2)
    q = (np.polyval(_QUINTIC, frac), np.polyval(d1, frac) / leg, np.polyval(d2, frac) / leg ** 2)
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    side_i = side.astype(np.int64)
    a, b = corners[side_i], corners[side_i + 1]     # leg from corner a to corner b
    wp = [R * (a[:, i] + (b[:, i] - a[:, i]) * q[0]) for i in (0, 1)]
    wpd = [R * (b[:, i] - a[:, i]) * q[1] for i in (0, 1)]
    wpdd = [R * (b[:, i] - a[:, i]) * q[2] for i in (0, 1)]
    shapes = {   # path: (x − x0, ẋ, ẍ, y − y0, ẏ, ÿ)
        L.PATH_HOVER: (zero,) * 6,
        L.PATH_CIRCLE: (R * (c - 1.0), -R * w * s, -R * w * w * c, R * s, R * w * c, -R * w * w * s),
        L.PATH_FIGURE8: (R * s, R * w * c, -R * w * w * s,
                         0.5 * R * s2, R * w * c2, -2.0 * R * w * w * s2),
        L.PATH_WAYPOINTS: (wp[0], wpd[0], wpdd[0], wp[1], wpd[1], wpdd[1]),
    }
    shapes[L.PATH_HELIX] = shapes[L.PATH_CIRCLE]
    out = [np.zeros_like(R) for _ in range(6)]
    for path, parts in shapes.items():
        for o, part in zip(out, parts):
            np.copyto(o, part, where=pos.path == path)
    out[0] += pos.x0
    out[3] += pos.y0
    return tuple(out)


def tilt_commands(pos: Position, y: np.ndarray, psi: np.ndarray, g: np.ndarray,
                  path: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The position loop's roll and pitch commands (SPEC §12): the PD with
    acceleration feed-forward on the true x, y, and the thrust direction that
    gives that horizontal acceleration at the measured yaw ψ."""
    xr, xrd, xrdd, yr, yrd, yrdd = path
    ax = xrdd + pos.kp * (xr - y[L.X_X]) + pos.kd * (xrd - y[L.X_XD])
    ay = yrdd + pos.kp * (yr - y[L.X_Y]) + pos.kd * (yrd - y[L.X_YD])
    theta = np.arctan((ax * np.cos(psi) + ay * np.sin(psi)) / g)
    phi = np.arctan(np.cos(theta) * (ax * np.sin(psi) - ay * np.cos(psi)) / g)
    return np.clip(phi, -pos.max_tilt, pos.max_tilt), np.clip(theta, -pos.max_tilt, pos.max_tilt)


def filter_step(state: np.ndarray, u: np.ndarray, wf: np.ndarray, h: float) -> np.ndarray:
    """One step of the critically damped command filters (SPEC §12), exact for
    a held input: (ε, v), ε = x − u, times e^{Ah} of A = [[0, 1], [−ω², −2ω]],
    which is e^{−ωh} (I + (A + ωI) h) since (A + ωI)² = 0."""
    out = state.copy()
    decay = np.exp(-wf * h)
    for i in range(2):
        eps, v = state[2 * i] - u[i], state[2 * i + 1]
        out[2 * i] = u[i] + decay * ((1.0 + wf * h) * eps + h * v)
        out[2 * i + 1] = decay * (-wf * wf * h * eps + (1.0 - wf * h) * v)
    return out


def _model_terms(model: Model, xm: np.ndarray, omega_r_prev: np.ndarray):
    """a(x) and b(x) of each channel, ẋ2 = a + b u (SPEC §5): nominal
    constants, measured state, the previous step's Ωr."""
    v = model.nominal
    phi, phid, theta, thetad, psid = xm[L.X_PHI], xm[L.X_PHID], xm[L.X_THETA], \
        xm[L.X_THETAD], xm[L.X_PSID]
    a = (v.a1 * thetad * psid - v.a2 * thetad * omega_r_prev,
         v.a3 * phid * psid + v.a4 * phid * omega_r_prev,
         v.a5 * phid * thetad,
         -v.g)
    b = (v.b1, v.b2, v.b3, np.cos(phi) * np.cos(theta) / v.m)
    return a, b


def control_law(y: np.ndarray, xm: np.ndarray, model: Model,
                omega_r_prev: np.ndarray, integral: np.ndarray, t: float = 0.0,
                refs: list | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The controller of each sample's ``control.kind`` at one update, time t
    (``refs``: the channels' (r, ṙ, r̈) when the position loop sets them).

    Every kind sees the measured outputs and rates ``xm`` and the nominal
    vehicle; per channel the reference (r, ṙ, r̈) at t (SPEC §11),
    ``e1 = x1 − r``, ``e2 = x2 − ṙ`` and (§5) ``a``, ``b``:

    * ``do_ntsmc`` (SPEC §5, §11), with ``v = e2 + d̂``::

          s = e1 + (1/β) sig^(p/q)(v)
          u = −(1/b) [ a + β (q/p) sig^(2 − p/q)(v) + ḋ̂ − r̈ + L sw(s) ]

    * ``ntsmc_no_observer``: the same with d̂ = 0 and ḋ̂ = 0;
    * ``linear_smc``: ``s = c e1 + v``, ``u = −(1/b) [a + c v + ḋ̂ − r̈ + L sw(s)]``;
    * ``pid``: ``ν = r̈ − (kp e1 + ki I + kd e2)``, ``u = (ν − a0)/b`` with
      a0 = −g for altitude and 0 for the angles; s is reported as e1, d̂ as 0.

    Parameters
    ----------
    y : ndarray (28, N)
        Augmented state at the update time (observer and differentiator read).
    xm : ndarray (8, N)
        Measured outputs and rates (:func:`measured`).
    model : Model
    omega_r_prev : ndarray (N,)
        Ωr of the rotor speeds applied during the previous step, rad/s.
    integral : ndarray (4, N)
        PID integrals I of e1 (unit of the output times s).

    Returns
    -------
    U : ndarray (4, N)
        Commanded U1 [N], U2, U3, U4 [N·m] (before the rotor map).
    s : ndarray (4, N)
        Sliding variables (PID: e1), channel order roll, pitch, yaw, alt.
    dhat : ndarray (4, N)
        The law's disturbance estimates d̂ (0 for ntsmc_no_observer and pid).
    e1 : ndarray (4, N)
        Measured tracking errors.
    """
    v = model.nominal
    a, b = _model_terms(model, xm, omega_r_prev)
    a0 = (0.0, 0.0, 0.0, -v.g)
    kind = model.kind
    n = y.shape[1]
    U = np.empty((4, n))
    s_all = np.empty((L.N_CH, n))
    dhat_all = np.empty((L.N_CH, n))
    e1_all = np.empty((L.N_CH, n))
    for j, ch in enumerate(model.channels):
        x1, x2 = xm[2 * j], xm[2 * j + 1]
        r, rd, rdd = reference_signal(ch, t) if refs is None else refs[j]
        e1 = x1 - r
        e2 = x2 - rd
        no_do = kind == L.K_NTSMC_NO_DO
        dhat = np.where(no_do, 0.0, _dhat(y, x1, ch, j))
        dhat_rate = np.where(no_do, 0.0,
                             _dhat_rate(y, x1, ch, j, dhat, model.derivative))
        vel = e2 + dhat
        # nonsingular terminal sliding mode (do_ntsmc, ntsmc_no_observer)
        pq = ch.p / ch.q
        s_nt = e1 + _sig(vel, pq) / ch.beta
        u_nt = -(a[j] + ch.beta * (ch.q / ch.p) * _sig(vel, 2.0 - pq) + dhat_rate - rdd
                 + ch.L * _switch(s_nt, ch, model.switching)) / b[j]
        # linear sliding mode
        s_lin = ch.lsmc_c * e1 + vel
        u_lin = -(a[j] + ch.lsmc_c * vel + dhat_rate - rdd
                  + ch.L * _switch(s_lin, ch, model.switching)) / b[j]
        # PID
        nu = rdd - (ch.kp * e1 + ch.ki * integral[j] + ch.kd * e2)
        u_pid = (nu - a0[j]) / b[j]
        is_lin, is_pid = kind == L.K_LINEAR_SMC, kind == L.K_PID
        U[INPUT_OF_CHANNEL[j]] = np.select([is_lin, is_pid], [u_lin, u_pid], default=u_nt)
        s_all[j] = np.select([is_lin, is_pid], [s_lin, e1], default=s_nt)
        dhat_all[j] = np.where(is_pid, 0.0, dhat)
        e1_all[j] = e1
    return U, s_all, dhat_all, e1_all


def user_law_control(y: np.ndarray, xm: np.ndarray, model: Model, omega_r_prev: np.ndarray,
                     t: float, refs: list, law, params: np.ndarray, state: np.ndarray,
                     period: float, sat: np.ndarray, observer: bool = True):
    """A channel law of the quadsmc.laws interface (SPEC §13) at one update,
    in NumPy: ``law(j, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat,
    p, z) -> (u, s, z_new)`` on arrays over the samples, with ``p`` (k, N)
    the channel's parameters and ``z`` (m, N) its state; a and b as
    :func:`control_law` forms them (nominal constants, measured state).

    ``params`` (N, 4·k), channel by channel; ``state`` (4, m, N). Returns the
    commanded U (4, N), s (4, N), the reported d̂ (4, N) and the new state."""
    a, b = _model_terms(model, xm, omega_r_prev)
    zero = 0.0 * xm[L.X_PHI]          # a law gets every term as an array: the constant ones too
    a = (*a[:3], a[3] + zero)
    b = (*(x + zero for x in b[:3]), b[3])
    n = y.shape[1]
    k = params.shape[1] // L.N_CH
    U = np.empty((4, n))
    s_all = np.empty((L.N_CH, n))
    dhat_all = np.empty((L.N_CH, n))
    new = np.empty_like(state)
    for j, ch in enumerate(model.channels):
        x1, x2 = xm[2 * j], xm[2 * j + 1]
        r, rd, rdd = refs[j]
        dhat = _dhat(y, x1, ch, j)
        rate = _dhat_rate(y, x1, ch, j, dhat, model.derivative)
        u, s, z = law(j, t, period, x1, x2, r, rd, rdd, dhat, rate, a[j], b[j], sat,
                      params[:, j * k:(j + 1) * k].T, state[j])
        U[INPUT_OF_CHANNEL[j]] = u
        s_all[j] = s
        dhat_all[j] = dhat if observer else 0.0
        new[j] = np.asarray(z, dtype=np.float64).reshape(state[j].shape)
    return U, s_all, dhat_all, new


def _imax(model: Model) -> np.ndarray:
    """The PID integral clamps of the four channels, ``(4, N)``."""
    return np.stack([ch.imax for ch in model.channels])


# ---------------------------------------------------------------------------
# Rotors (SPEC §1, §10)
# ---------------------------------------------------------------------------
def allocate(U_cmd: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Commanded U → clipped squared rotor speeds, with the nominal k, b.

    Inverts ``U1 = kΣw``, ``U2 = k(w4 − w2)``, ``U3 = k(w3 − w1)``,
    ``U4 = b(w2 + w4 − w1 − w3)`` for ``w_i = Ω_i²`` and clips each w to
    ``[max(0, Ω_min²), Ω_max²]``.

    Parameters
    ----------
    U_cmd : ndarray (4, N)
        Commanded U1 [N], U2, U3, U4 [N·m].
    model : Model

    Returns
    -------
    w : ndarray (4, N)
        Clipped squared speeds w1..w4, rad²/s².
    clipped : ndarray of bool (N,)
        Whether any rotor was clipped.
    """
    u1, u2, u3, u4 = U_cmd
    k, b = model.nominal.k, model.nominal.b
    total = u1 / k                    # w1 + w2 + w3 + w4
    diff = u4 / b                     # (w2 + w4) − (w1 + w3)
    even = (total + diff) / 2.0       # w2 + w4
    odd = (total - diff) / 2.0        # w1 + w3
    w = np.stack([(odd - u3 / k) / 2.0, (even - u2 / k) / 2.0,
                  (odd + u3 / k) / 2.0, (even + u2 / k) / 2.0])
    clipped = np.asarray(((w < model.w_lo) | (w > model.w_hi)).any(axis=0))
    return np.minimum(np.maximum(w, model.w_lo), model.w_hi), clipped


def rotor_lag(speed: np.ndarray, speed_cmd: np.ndarray, model: Model) -> np.ndarray:
    """One step of the first-order motor lag (SPEC §10):
    ``Ω ← Ω_cmd + λ (Ω − Ω_cmd)``, rad/s, shape (4, N)."""
    return speed_cmd + model.lag * (speed - speed_cmd)


def apply_rotors(w_cmd: np.ndarray, speed: np.ndarray, model: Model
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Applied rotor speeds → applied U and Ωr with the plant's k, b.

    Parameters
    ----------
    w_cmd : ndarray (4, N)
        Commanded (clipped) squared speeds, rad²/s²; used as the applied ones
        where there is no motor lag.
    speed : ndarray (4, N)
        Applied speeds Ω1..Ω4, rad/s (``√w_cmd`` where there is no lag).
    model : Model

    Returns
    -------
    U : ndarray (4, N)
        Applied inputs U1 [N], U2, U3, U4 [N·m].
    omega_r : ndarray (N,)
        Ωr = Ω2 + Ω4 − Ω1 − Ω3 of the applied speeds, rad/s.
    """
    w1, w2, w3, w4 = np.where(model.lag > 0.0, speed * speed, w_cmd)
    k, b = model.plant.k, model.plant.b
    U = np.stack([k * (w1 + w2 + w3 + w4), k * (w4 - w2), k * (w3 - w1),
                  b * (w2 + w4 - w1 - w3)])
    omega_r = speed[1] + speed[3] - speed[0] - speed[2]
    return U, omega_r


# ---------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------
#: Columns that never change a finite trajectory: divergence bounds, metric
#: bands, and the observer pole (it acts only through the resolved k1, k2).
_INERT = ("sim.max_angle", "sim.max_alt_error", "metric.*.band", "metric.thrust_weight_limit",
          "gain.*.observer_pole", "vehicle.preset", "wind.w20", "wind.altitude",
          "wind.gust.length")


def _inert_columns() -> set[str]:
    names: set[str] = set()
    for pattern in _INERT:
        names.update(pattern.replace("*", ch) for ch in L.CHANNELS)
    return names


def _check_modelled(table: np.ndarray, read: set[str]) -> None:
    """Refuse rows that set a parameter the reference does not read: every
    column that is neither read nor inert must hold its documented default
    (today every column is one or the other; this guards new columns)."""
    known = read | _inert_columns() | {"sim.horizon"}
    for i, name in enumerate(L.PARAM_NAMES):
        if name in known:
            continue
        default = SPECS[name].default
        values = table[:, i]
        same = np.isnan(values) if np.isnan(default) else values == default
        if not same.all():
            raise ValueError(
                f"{name}: the reference does not model this parameter and needs "
                f"it at its default {default!r}; got {values[~same][0]!r}")


def _shared(table: np.ndarray, name: str) -> float:
    values = table[:, column(name)]
    if not np.all(values == values[0]):
        raise ValueError(f"{name}: the reference needs one value shared by every "
                         f"row; got {np.unique(values)[:5]}...")
    return float(values[0])


def simulate(table: np.ndarray, record_every: int = 1,
             n_steps: int | None = None, law=None) -> dict[str, np.ndarray]:
    """Run the closed loop of every row of ``table`` with fixed-step RK4.

    Per step n (``t = n·dt``), for the rows whose update falls on it
    (``n % K == 0``, update index ``k = n // K``): draw the measurement noise
    of update k, evaluate the law on the measured state, allocate the command
    through the nominal k, b and clip it; with ``control.delay`` hold it back
    one update (update 0 applies its own); for PID, integrate e1 unless the
    previous update's command was clipped. Then, every row: move the applied
    speeds toward the held command (motor lag), form the applied U and Ωr,
    record, and take one RK4 step.

    Parameters
    ----------
    table : ndarray (N, P)
        Resolved, validated parameter table (:func:`quadsmc.scenario.params.make_table`).
        Every row must share ``sim.dt`` (and ``sim.horizon`` when ``n_steps``
        is not given); every other parameter may differ by row.
    record_every : int, optional
        Record at steps 0, record_every, 2·record_every, ... ≤ n_steps.
    n_steps : int, optional
        Number of steps; default ``round(sim.horizon / sim.dt)``.
    law : (function, params, state size, observer), optional
        A channel law of the quadsmc.laws interface in NumPy
        (:func:`user_law_control`) instead of ``control.kind``'s; params
        (N, 4·k); its state starts at 0 and is kept at each update.

    Returns
    -------
    dict
        ``t`` (R,) record times, s; ``state`` (N, R, 28) the augmented (true)
        state at the record times; ``U`` (N, R, 4) applied U1..U4 of the step
        starting there; ``d`` (N, R, 4) true mismatched disturbance; ``dhat``,
        ``s`` (N, R, 4) the law's estimate and sliding variable of the latest
        update (channels roll, pitch, yaw, alt); ``r`` (N, R, 4) the
        reference r(t) (SPEC §11); ``final_state`` (N, 28) the
        state after the last step.

    Raises
    ------
    ValueError
        For a table of the wrong shape, rows with different ``sim.dt`` or
        ``sim.horizon``, or a parameter the reference does not model away from
        its default.

    Notes
    -----
    Divergence is not detected: a sample that blows up carries non-finite
    values to the end (floating-point warnings are silenced).
    """
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != L.N_PARAMS:
        raise ValueError(f"table must have shape (N, {L.N_PARAMS}); got {table.shape}")
    if int(record_every) != record_every or record_every < 1:
        raise ValueError(f"record_every must be a positive integer; got {record_every}")
    record_every = int(record_every)
    read: set[str] = set(f"init.{s}" for s in L.STATE_NAMES)
    model = Model.from_table(table, read)
    _check_modelled(table, read)
    dt = _shared(table, "sim.dt")
    if n_steps is None:
        n_steps = int(round(_shared(table, "sim.horizon") / dt))
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer; got {n_steps}")
    n_steps = int(n_steps)

    n = table.shape[0]
    n_rec = n_steps // record_every + 1
    out = {
        "t": np.empty(n_rec),
        "state": np.empty((n, n_rec, L.N_STATE)),
        "U": np.empty((n, n_rec, 4)),
        "d": np.empty((n, n_rec, L.N_CH)),
        "dhat": np.empty((n, n_rec, L.N_CH)),
        "s": np.empty((n, n_rec, L.N_CH)),
        "r": np.empty((n, n_rec, L.N_CH)),
        "pref": np.empty((n, n_rec, 2)),
        "wind": np.empty((n, n_rec, 3)),
    }
    K = model.every
    with np.errstate(all="ignore"):
        y = initial_state(table, model)
        omega_r_prev = np.zeros(n)          # rotors equal before the first step
        noise = np.zeros((N_MEAS, n))       # held from the latest update
        integral = np.zeros((L.N_CH, n))    # PID integrals
        clipped_prev = np.zeros(n, bool)    # was the previous update's command clipped?
        w_cmd = np.zeros((4, n))            # squared-speed command in force (held)
        w_pending = np.zeros((4, n))        # the latest computed command (for the delay)
        s_held = np.zeros((L.N_CH, n))
        dhat_held = np.zeros((L.N_CH, n))
        speed = np.zeros((4, n))            # applied rotor speeds, rad/s
        pos = model.position
        filters = np.zeros((4, n))          # φ_f, φ̇_f, θ_f, θ̇_f: level, at rest
        tilt = np.zeros((2, n))             # the filters' inputs, held from the latest update
        wind = model.wind
        turb = turbulence_start(wind, model.seed)   # Dryden filter states at t_n
        law_state = np.zeros((L.N_CH, law[2] if law else 0, n))   # a user law's state
        for step in range(n_steps + 1):
            t = step * dt
            upd = step % K == 0
            refs = [list(reference_signal(ch, t)) for ch in model.channels]
            path = path_signal(pos, t)
            if step > 0:
                filters = filter_step(filters, tilt, pos.wf, dt)
            if upd.any():
                k = step // K
                noise = np.where(upd, measurement_noise(model, k), noise)
                xm = measured(y, noise)
                cmd = tilt_commands(pos, y, xm[L.X_PSI], model.plant.g, path)
                tilt = np.where(upd & pos.on, np.stack(cmd), tilt)
            for i in range(2):   # roll, pitch follow the filters
                x, v = filters[2 * i], filters[2 * i + 1]
                acc = pos.wf ** 2 * (tilt[i] - x) - 2.0 * pos.wf * v
                refs[i] = [np.where(pos.on, a, b) for a, b in zip((x, v, acc), refs[i])]
            helix = pos.on & (pos.path == L.PATH_HELIX)
            refs[3][0] = np.where(helix, refs[3][0] + pos.climb * t, refs[3][0])
            refs[3][1] = np.where(helix, refs[3][1] + pos.climb, refs[3][1])
            if upd.any():
                if law is None:
                    U_cmd, s, dhat, e1 = control_law(y, xm, model, omega_r_prev, integral, t,
                                                     refs)
                else:
                    U_cmd, s, dhat, z_new = user_law_control(
                        y, xm, model, omega_r_prev, t, refs, law[0], law[1], law_state,
                        K * dt, clipped_prev, law[3])
                    law_state = np.where(upd, z_new, law_state)
                    e1 = np.zeros((L.N_CH, n))   # no PID integral under a user law
                w_new, clipped = allocate(U_cmd, model)
                # PID integral with anti-windup: after the law, unless the
                # previous update's command was clipped (SPEC §10)
                grown = np.clip(integral + e1 * K * dt, -_imax(model), _imax(model))
                integral = np.where(upd & ~clipped_prev, grown, integral)
                clipped_prev = np.where(upd, clipped, clipped_prev)
                # one-update delay: apply the previous update's command
                apply_now = np.where(model.delay & (k > 0), w_pending, w_new)
                w_cmd = np.where(upd, apply_now, w_cmd)
                w_pending = np.where(upd, w_new, w_pending)
                s_held = np.where(upd, s, s_held)
                dhat_held = np.where(upd, dhat, dhat_held)
            speed_cmd = np.sqrt(w_cmd)
            speed = speed_cmd if step == 0 else rotor_lag(speed, speed_cmd, model)
            U, omega_r = apply_rotors(w_cmd, speed, model)
            # the turbulence at t_n and t_{n+1} (linear in between), the gust at each stage time
            turb_next = turbulence_step(wind, model.seed, step + 1, turb)
            u0, u1 = turbulence_output(wind, turb), turbulence_output(wind, turb_next)
            winds = (wind_at(wind, t, u0),
                     wind_at(wind, t + 0.5 * dt, [0.5 * (a + b) for a, b in zip(u0, u1)]),
                     wind_at(wind, t + dt, u1))
            turb = turb_next
            if step % record_every == 0:
                r = step // record_every
                out["t"][r] = t
                out["state"][:, r] = y.T
                out["U"][:, r] = U.T
                out["d"][:, r] = np.stack(disturbances(t, model)[0], axis=1)
                out["dhat"][:, r] = dhat_held.T
                out["s"][:, r] = s_held.T
                out["r"][:, r] = np.stack([ref[0] for ref in refs], axis=1)
                out["pref"][:, r] = np.stack([path[0], path[3]], axis=1)
                out["wind"][:, r] = winds[0].T
            if step == n_steps:
                break
            y = rk4_step(t, y, model, U, omega_r, noise, dt, winds)
            omega_r_prev = omega_r
    out["final_state"] = np.ascontiguousarray(y.T)
    return out

