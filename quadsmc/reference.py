"""Plain-NumPy reference of the closed loop, written from SPEC.md §1–5.

This module exists so that tests can catch the numba kernel's mistakes: it
transcribes the specification a second time, independently of
:mod:`quadsmc.core` (whose functions it neither imports nor copies; it takes
only column indices and names from :mod:`quadsmc.params` and
:mod:`quadsmc.core.layout`). Speed is secondary; clarity is the point. Every
quantity is a NumPy array over the samples, shape ``(N,)``; the augmented state
is held as ``(28, N)`` so that ``y[i]`` is one state over all samples.

Conventions shared with the kernel (they are part of the contract):

* time ``t_n = n * dt``, computed, never accumulated;
* at each step the control law is evaluated on ``y_n`` and held over the step
  (zero-order hold); the commanded U is mapped to squared rotor speeds, clipped,
  and the *applied* U and Ωr are recomputed from the clipped speeds;
* the law at step n uses the Ωr of the speeds applied during step n − 1
  (Ωr = 0 before the first step); the plant integrates step n with the new Ωr;
* one classic RK4 step per control update, stage times t, t + dt/2, t + dt/2,
  t + dt, over all 28 states (plant, observer, differentiator);
* ``sign(0) = 0``; general powers ``|v|**(p/q)`` (no cube-root shortcut).

Augmented state layout (``quadsmc.core.layout``): 12 plant states
``φ, φ̇, θ, θ̇, ψ, ψ̇, z, ż, x, ẋ, y, ẏ``; observer ``z0, z1`` per channel;
differentiator ``r0, r1`` per channel; channel order roll, pitch, yaw, alt.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import layout as L
from .params import SPECS, column

__all__ = [
    "Channel", "Model", "simulate", "initial_state", "disturbances",
    "plant_rhs", "observer_rhs", "differentiator_rhs", "augmented_rhs",
    "rk4_step", "control_law", "apply_rotors",
]

#: Index of the input that drives each channel (roll→U2, pitch→U3, yaw→U4,
#: alt→U1) in an inputs array ordered U1..U4 (SPEC §5).
INPUT_OF_CHANNEL = (1, 2, 3, 0)


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Channel:
    """One channel's disturbance, observer, differentiator and law parameters.

    Every field is an array of shape ``(N,)``.

    Attributes
    ----------
    tau, omega, phase : ndarray
        Mismatched disturbance ``d = tau sin(omega t + phase)`` (SPEC §2);
        tau in the unit of the channel's rate, omega in rad/s, phase in rad.
    m_amp, m_omega, m_phase : ndarray
        Matched disturbance ``m = m_amp sin(m_omega t + m_phase)`` on the
        input row (SPEC §1 extension), m_amp in the unit of the acceleration.
    omega_obs : ndarray
        Frequency the observer assumes, rad/s (SPEC §2–3).
    k1, k2 : ndarray
        Observer gains K = [k1, k2]ᵀ (SPEC §3).
    lam0, lam1 : ndarray
        Levant differentiator gains λ0, λ1 (SPEC §4).
    beta, p, q, L, phi : ndarray
        Sliding-surface gain β, exponents p, q, switching gain L and boundary
        layer Φ (SPEC §5).
    ref : ndarray
        Set-point of the channel's output (rad, or m for altitude).
    """

    tau: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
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
    ref: np.ndarray


@dataclass(frozen=True)
class Model:
    """Vehicle, rotor and mode parameters of N samples, arrays of shape ``(N,)``.

    Attributes
    ----------
    g, m : ndarray
        Gravity (m/s²) and mass (kg).
    a1, a2, a3, a4, a5, b1, b2, b3 : ndarray
        Plant coefficients of SPEC §1: ``a1 = (Iyy − Izz)/Ixx``,
        ``a2 = Jr/Ixx``, ``a3 = (Izz − Ixx)/Iyy``, ``a4 = Jr/Iyy``,
        ``a5 = (Ixx − Iyy)/Izz``, ``b1 = l/Ixx``, ``b2 = l/Iyy``, ``b3 = 1/Izz``.
    k, b : ndarray
        Rotor thrust (N·s²) and drag (N·m·s²) coefficients.
    w_lo, w_hi : ndarray
        Bounds on the squared rotor speeds, rad²/s²:
        ``[max(0, omega_min²), omega_max²]``.
    switching, derivative : ndarray
        Mode numbers (``layout.SWITCHING``, ``layout.DERIVATIVE``).
    channels : tuple of Channel
        roll, pitch, yaw, alt.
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
    w_lo: np.ndarray
    w_hi: np.ndarray
    switching: np.ndarray
    derivative: np.ndarray
    channels: tuple[Channel, ...]

    @classmethod
    def from_table(cls, table: np.ndarray) -> "Model":
        """Read a resolved parameter table of shape ``(N, P)`` (see
        :func:`quadsmc.params.make_table`)."""
        def col(name):
            return np.ascontiguousarray(table[:, column(name)], dtype=np.float64)

        ixx, iyy, izz = col("vehicle.ixx"), col("vehicle.iyy"), col("vehicle.izz")
        jr, arm = col("vehicle.rotor_inertia"), col("vehicle.arm_length")
        w_min, w_max = col("rotor.omega_min"), col("rotor.omega_max")
        channels = []
        for ch in L.CHANNELS:
            channels.append(Channel(
                tau=col(f"dist.{ch}.amplitude"), omega=col(f"dist.{ch}.frequency"),
                phase=col(f"dist.{ch}.phase"),
                m_amp=col(f"dist.{ch}.matched_amplitude"),
                m_omega=col(f"dist.{ch}.matched_frequency"),
                m_phase=col(f"dist.{ch}.matched_phase"),
                omega_obs=col(f"dist.{ch}.observer_frequency"),
                k1=col(f"gain.{ch}.k1"), k2=col(f"gain.{ch}.k2"),
                lam0=col(f"gain.{ch}.lambda0"), lam1=col(f"gain.{ch}.lambda1"),
                beta=col(f"gain.{ch}.beta"), p=col(f"gain.{ch}.p"),
                q=col(f"gain.{ch}.q"), L=col(f"gain.{ch}.L"),
                phi=col(f"gain.{ch}.boundary_layer"), ref=col(f"ref.{ch}"),
            ))
        return cls(
            g=col("vehicle.gravity"), m=col("vehicle.mass"),
            a1=(iyy - izz) / ixx, a2=jr / ixx, a3=(izz - ixx) / iyy, a4=jr / iyy,
            a5=(ixx - iyy) / izz, b1=arm / ixx, b2=arm / iyy, b3=1.0 / izz,
            k=col("vehicle.thrust_coeff"), b=col("vehicle.drag_coeff"),
            w_lo=np.maximum(0.0, w_min * w_min), w_hi=w_max * w_max,
            switching=col("control.switching"), derivative=col("control.derivative"),
            channels=tuple(channels),
        )


# ---------------------------------------------------------------------------
# Initial state (SPEC §3, §4, §6)
# ---------------------------------------------------------------------------
def initial_state(table: np.ndarray, model: Model) -> np.ndarray:
    """The augmented state at t = 0, shape ``(28, N)``.

    Plant from the ``init.*`` columns; observer ``z(0) = −K x1(0)`` so that
    ξ̂(0) = 0 (SPEC §3); differentiator ``r0(0) = d̂(0)``, ``r1(0) = 0`` (§4).
    """
    n = table.shape[0]
    y = np.zeros((L.N_STATE, n))
    for i, name in enumerate(L.STATE_NAMES):
        y[i] = table[:, column("init." + name)]
    for j, ch in enumerate(model.channels):
        x1 = y[2 * j]
        y[L.OBS + 2 * j] = -ch.k1 * x1
        y[L.OBS + 2 * j + 1] = -ch.k2 * x1
        y[L.DIF + 2 * j] = _dhat(y, ch, j)
        y[L.DIF + 2 * j + 1] = 0.0
    return y


# ---------------------------------------------------------------------------
# Disturbances (SPEC §2; matched ones: §1 extension)
# ---------------------------------------------------------------------------
def disturbances(t: float, model: Model) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """True disturbances at time ``t`` (s).

    Returns
    -------
    d : list of 4 ndarray (N,)
        Mismatched ``d_j = τ_j sin(ω_j t + φ_j)`` on the kinematic rows.
    m : list of 4 ndarray (N,) or float
        Matched ``m_j`` on the input rows (the float 0.0 where a channel's
        matched amplitude is zero in every sample).
    """
    d = [ch.tau * np.sin(ch.omega * t + ch.phase) for ch in model.channels]
    m = [ch.m_amp * np.sin(ch.m_omega * t + ch.m_phase) if np.any(ch.m_amp != 0.0)
         else 0.0 for ch in model.channels]
    return d, m


# ---------------------------------------------------------------------------
# Right-hand sides (SPEC §1, §3, §4)
# ---------------------------------------------------------------------------
def plant_rhs(t: float, y: np.ndarray, model: Model, U: np.ndarray,
              omega_r: np.ndarray) -> np.ndarray:
    """Paper eq. 7 with disturbances (SPEC §1); returns ``(12, N)``.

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
    """
    phi, phid, theta, thetad, psi, psid = y[0], y[1], y[2], y[3], y[4], y[5]
    u1, u2, u3, u4 = U
    d, m = disturbances(t, model)
    thrust = u1 / model.m
    dy = np.empty((L.N_PLANT, y.shape[1]))
    dy[L.X_PHI] = phid + d[0]
    dy[L.X_PHID] = (model.a1 * thetad * psid - model.a2 * thetad * omega_r
                    + model.b1 * u2 + m[0])
    dy[L.X_THETA] = thetad + d[1]
    dy[L.X_THETAD] = (model.a3 * phid * psid + model.a4 * phid * omega_r
                      + model.b2 * u3 + m[1])
    dy[L.X_PSI] = psid + d[2]
    dy[L.X_PSID] = model.a5 * phid * thetad + model.b3 * u4 + m[2]
    dy[L.X_Z] = y[L.X_ZD] + d[3]
    cphi, sphi, sth, cpsi, spsi = np.cos(phi), np.sin(phi), np.sin(theta), np.cos(psi), np.sin(psi)
    dy[L.X_ZD] = -model.g + cphi * np.cos(theta) * thrust + m[3]
    dy[L.X_X] = y[L.X_XD]
    dy[L.X_XD] = (cphi * sth * cpsi + sphi * spsi) * thrust
    dy[L.X_Y] = y[L.X_YD]
    dy[L.X_YD] = (cphi * sth * spsi - sphi * cpsi) * thrust
    return dy


def _dhat(y: np.ndarray, ch: Channel, j: int) -> np.ndarray:
    """d̂_j = C ξ̂ = C (z + K x1) = z0 + k1 x1 (SPEC §3), shape (N,)."""
    return y[L.OBS + 2 * j] + ch.k1 * y[2 * j]


def observer_rhs(y: np.ndarray, model: Model) -> np.ndarray:
    """Chen's harmonic disturbance observer (SPEC §3); returns ``(8, N)``.

    Per channel ``ż = (A − K C) z + A K x1 − K (C K x1 + x2)`` with
    ``A = [[0, ω], [−ω, 0]]``, ``C = [1, 0]``, ``K = [k1, k2]ᵀ`` and ω the
    observer's assumed frequency.
    """
    dz = np.empty((L.N_OBS, y.shape[1]))
    for j, ch in enumerate(model.channels):
        w, k1, k2 = ch.omega_obs, ch.k1, ch.k2
        x1, x2 = y[2 * j], y[2 * j + 1]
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


def differentiator_rhs(y: np.ndarray, model: Model) -> np.ndarray:
    """Levant's first-order differentiator on f = d̂ (SPEC §4); ``(8, N)``.

    ``ṙ0 = v0``, ``ṙ1 = −λ1 sign(r0 − f)``, with d̂ computed from the
    (stage) state ``y`` itself.
    """
    dr = np.empty((L.N_DIF, y.shape[1]))
    for j, ch in enumerate(model.channels):
        f = _dhat(y, ch, j)
        r0, r1 = y[L.DIF + 2 * j], y[L.DIF + 2 * j + 1]
        dr[2 * j] = _levant_v0(r0, r1, f, ch.lam0)
        dr[2 * j + 1] = -ch.lam1 * np.sign(r0 - f)
    return dr


def augmented_rhs(t: float, y: np.ndarray, model: Model, U: np.ndarray,
                  omega_r: np.ndarray) -> np.ndarray:
    """ẏ of the 28-state closed loop with U and Ωr held; ``(28, N)``."""
    return np.concatenate([plant_rhs(t, y, model, U, omega_r),
                           observer_rhs(y, model), differentiator_rhs(y, model)])


def rk4_step(t: float, y: np.ndarray, model: Model, U: np.ndarray,
             omega_r: np.ndarray, dt: float) -> np.ndarray:
    """One classic RK4 step from t to t + dt (SPEC §6); returns the new ``(28, N)``.

    U and Ωr are constant over the step (ZOH); the disturbances are evaluated
    at the stage times t, t + dt/2, t + dt/2, t + dt.
    """
    h = 0.5 * dt
    k1 = augmented_rhs(t, y, model, U, omega_r)
    k2 = augmented_rhs(t + h, y + h * k1, model, U, omega_r)
    k3 = augmented_rhs(t + h, y + h * k2, model, U, omega_r)
    k4 = augmented_rhs(t + dt, y + dt * k3, model, U, omega_r)
    return y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ---------------------------------------------------------------------------
# Control law (SPEC §5)
# ---------------------------------------------------------------------------
def _sig(v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """sig^a(v) = sign(v) |v|^a."""
    return np.sign(v) * np.abs(v) ** a


def _switch(s: np.ndarray, ch: Channel, mode: np.ndarray) -> np.ndarray:
    """sw(s): sign(s), sat(s/Φ) or tanh(s/Φ), chosen per sample by ``mode``."""
    return np.select(
        [mode == L.SW_SIGN, mode == L.SW_SAT],
        [np.sign(s), np.clip(s / ch.phi, -1.0, 1.0)],
        default=np.tanh(s / ch.phi))


def _dhat_rate(y: np.ndarray, ch: Channel, j: int, dhat: np.ndarray,
               mode: np.ndarray) -> np.ndarray:
    """The law's estimate of dd̂/dt, chosen per sample by ``mode`` (SPEC §4).

    Levant: v0 of the current differentiator state with f = d̂; model:
    ``C A ξ̂ = ω ξ̂_2 = ω (z1 + k2 x1)``; zero: 0.
    """
    levant = _levant_v0(y[L.DIF + 2 * j], y[L.DIF + 2 * j + 1], dhat, ch.lam0)
    model_rate = ch.omega_obs * (y[L.OBS + 2 * j + 1] + ch.k2 * y[2 * j])
    return np.select([mode == L.DER_LEVANT, mode == L.DER_MODEL],
                     [levant, model_rate], default=0.0)


def control_law(y: np.ndarray, model: Model, omega_r_prev: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DO-based nonsingular terminal sliding-mode law (SPEC §5) at one instant.

    Per channel, with ``e1 = x1 − ref`` and ``v = x2 + d̂``::

        s = e1 + (1/β) sig^(p/q)(v)
        u = −(1/b) [ a + β (q/p) sig^(2 − p/q)(v) + ḋ̂ + L sw(s) ]

    Parameters
    ----------
    y : ndarray (28, N)
        Augmented state at the update time.
    model : Model
    omega_r_prev : ndarray (N,)
        Ωr of the rotor speeds applied until now, rad/s.

    Returns
    -------
    U : ndarray (4, N)
        Commanded U1 [N], U2, U3, U4 [N·m] (before the rotor map).
    s : ndarray (4, N)
        Sliding variables, channel order roll, pitch, yaw, alt.
    dhat : ndarray (4, N)
        Disturbance estimates d̂ (unit of the channel's rate).
    """
    phi, phid, theta, thetad, psid = y[L.X_PHI], y[L.X_PHID], y[L.X_THETA], \
        y[L.X_THETAD], y[L.X_PSID]
    # a(x) and b(x) per channel (SPEC §5)
    a = (model.a1 * thetad * psid - model.a2 * thetad * omega_r_prev,
         model.a3 * phid * psid + model.a4 * phid * omega_r_prev,
         model.a5 * phid * thetad,
         -model.g)
    b = (model.b1, model.b2, model.b3, np.cos(phi) * np.cos(theta) / model.m)
    n = y.shape[1]
    U = np.empty((4, n))
    s_all = np.empty((L.N_CH, n))
    dhat_all = np.empty((L.N_CH, n))
    for j, ch in enumerate(model.channels):
        x1, x2 = y[2 * j], y[2 * j + 1]
        dhat = _dhat(y, ch, j)
        dhat_rate = _dhat_rate(y, ch, j, dhat, model.derivative)
        v = x2 + dhat
        pq = ch.p / ch.q
        s = (x1 - ch.ref) + _sig(v, pq) / ch.beta
        u = -(a[j] + ch.beta * (ch.q / ch.p) * _sig(v, 2.0 - pq) + dhat_rate
              + ch.L * _switch(s, ch, model.switching)) / b[j]
        U[INPUT_OF_CHANNEL[j]] = u
        s_all[j] = s
        dhat_all[j] = dhat
    return U, s_all, dhat_all


# ---------------------------------------------------------------------------
# Rotor map (SPEC §1)
# ---------------------------------------------------------------------------
def apply_rotors(U_cmd: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Commanded U → squared speeds → clip → applied U and Ωr.

    Inverts ``U1 = kΣw``, ``U2 = k(w4 − w2)``, ``U3 = k(w3 − w1)``,
    ``U4 = b(w2 + w4 − w1 − w3)`` for ``w_i = Ω_i²``, clips each w to
    ``[max(0, Ω_min²), Ω_max²]`` and maps the clipped speeds forward again.

    Parameters
    ----------
    U_cmd : ndarray (4, N)
        Commanded U1 [N], U2, U3, U4 [N·m].
    model : Model

    Returns
    -------
    U : ndarray (4, N)
        Applied inputs.
    omega_r : ndarray (N,)
        Ωr = Ω2 + Ω4 − Ω1 − Ω3 of the clipped speeds, rad/s.
    """
    u1, u2, u3, u4 = U_cmd
    k, b = model.k, model.b
    total = u1 / k                    # w1 + w2 + w3 + w4
    diff = u4 / b                     # (w2 + w4) − (w1 + w3)
    even = (total + diff) / 2.0       # w2 + w4
    odd = (total - diff) / 2.0        # w1 + w3
    w4 = (even + u2 / k) / 2.0
    w2 = (even - u2 / k) / 2.0
    w3 = (odd + u3 / k) / 2.0
    w1 = (odd - u3 / k) / 2.0
    w1, w2, w3, w4 = (np.minimum(np.maximum(w, model.w_lo), model.w_hi)
                      for w in (w1, w2, w3, w4))
    U = np.stack([k * (w1 + w2 + w3 + w4), k * (w4 - w2), k * (w3 - w1),
                  b * (w2 + w4 - w1 - w3)])
    omega_r = np.sqrt(w2) + np.sqrt(w4) - np.sqrt(w1) - np.sqrt(w3)
    return U, omega_r


# ---------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------
#: Columns that never change the trajectory (divergence bounds, metric bands;
#: the observer pole only through the resolved k1, k2).
_INERT = ("sim.max_angle", "sim.max_alt_error", "metric.*.band", "gain.*.observer_pole")


def _read_columns() -> set[str]:
    names = {"sim.dt", "sim.horizon", "vehicle.gravity", "vehicle.mass",
             "vehicle.arm_length", "vehicle.thrust_coeff", "vehicle.drag_coeff",
             "vehicle.rotor_inertia", "vehicle.ixx", "vehicle.iyy", "vehicle.izz",
             "rotor.omega_min", "rotor.omega_max", "control.switching",
             "control.derivative"}
    names.update("init." + s for s in L.STATE_NAMES)
    for ch in L.CHANNELS:
        names.update(f.format(ch=ch) for f in (
            "dist.{ch}.amplitude", "dist.{ch}.frequency", "dist.{ch}.phase",
            "dist.{ch}.matched_amplitude", "dist.{ch}.matched_frequency",
            "dist.{ch}.matched_phase", "dist.{ch}.observer_frequency",
            "gain.{ch}.k1", "gain.{ch}.k2", "gain.{ch}.lambda0", "gain.{ch}.lambda1",
            "gain.{ch}.beta", "gain.{ch}.p", "gain.{ch}.q", "gain.{ch}.L",
            "gain.{ch}.boundary_layer", "ref.{ch}"))
        names.update(pattern.replace("*", ch) for pattern in _INERT)
    return names | set(_INERT)


def _check_modelled(table: np.ndarray) -> None:
    """Refuse rows that switch on anything outside SPEC §1–5 (the robustness
    extensions of the parameter table): every column the reference does not
    read must hold its documented default."""
    read = _read_columns()
    for i, name in enumerate(L.PARAM_NAMES):
        if name in read:
            continue
        default = SPECS[name].default
        values = table[:, i]
        same = np.isnan(values) if np.isnan(default) else values == default
        if not same.all():
            raise ValueError(
                f"{name}: the reference models SPEC.md §1–5 only and needs this "
                f"parameter at its default {default!r}; got {values[~same][0]!r}")


def _shared(table: np.ndarray, name: str) -> float:
    values = table[:, column(name)]
    if not np.all(values == values[0]):
        raise ValueError(f"{name}: the reference needs one value shared by every "
                         f"row; got {np.unique(values)[:5]}...")
    return float(values[0])


def simulate(table: np.ndarray, record_every: int = 1,
             n_steps: int | None = None) -> dict[str, np.ndarray]:
    """Run the closed loop of every row of ``table`` with fixed-step RK4.

    Parameters
    ----------
    table : ndarray (N, P)
        Resolved, validated parameter table (:func:`quadsmc.params.make_table`).
        Every row must share ``sim.dt`` (and ``sim.horizon`` when ``n_steps``
        is not given); parameters outside SPEC §1–5 (controller kind, delays,
        noise, model error, ...) must be at their defaults.
    record_every : int, optional
        Record at steps 0, record_every, 2·record_every, ... ≤ n_steps.
    n_steps : int, optional
        Number of steps; default ``round(sim.horizon / sim.dt)``.

    Returns
    -------
    dict
        ``t`` (R,) record times, s; ``state`` (N, R, 28) the augmented state at
        the record times; ``U`` (N, R, 4) applied U1..U4 of the step starting
        there; ``d``, ``dhat``, ``s`` (N, R, 4) true disturbance, its estimate
        and the sliding variable (channels roll, pitch, yaw, alt);
        ``final_state`` (N, 28) the state after the last step.

    Raises
    ------
    ValueError
        For a table of the wrong shape, rows with different ``sim.dt`` or
        ``sim.horizon``, or an extension parameter away from its default.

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
    _check_modelled(table)
    dt = _shared(table, "sim.dt")
    if n_steps is None:
        n_steps = int(round(_shared(table, "sim.horizon") / dt))
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer; got {n_steps}")
    n_steps = int(n_steps)

    model = Model.from_table(table)
    n = table.shape[0]
    n_rec = n_steps // record_every + 1
    out = {
        "t": np.empty(n_rec),
        "state": np.empty((n, n_rec, L.N_STATE)),
        "U": np.empty((n, n_rec, 4)),
        "d": np.empty((n, n_rec, L.N_CH)),
        "dhat": np.empty((n, n_rec, L.N_CH)),
        "s": np.empty((n, n_rec, L.N_CH)),
    }
    with np.errstate(all="ignore"):
        y = initial_state(table, model)
        omega_r_prev = np.zeros(n)      # rotors equal before the first step
        for step in range(n_steps + 1):
            t = step * dt
            U_cmd, s, dhat = control_law(y, model, omega_r_prev)
            U, omega_r = apply_rotors(U_cmd, model)
            if step % record_every == 0:
                r = step // record_every
                out["t"][r] = t
                out["state"][:, r] = y.T
                out["U"][:, r] = U.T
                out["d"][:, r] = np.stack(disturbances(t, model)[0], axis=1)
                out["dhat"][:, r] = dhat.T
                out["s"][:, r] = s.T
            if step == n_steps:
                break
            y = rk4_step(t, y, model, U, omega_r, dt)
            omega_r_prev = omega_r
    out["final_state"] = np.ascontiguousarray(y.T)
    return out

