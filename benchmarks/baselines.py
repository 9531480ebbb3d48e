"""The rows of the speed table: the quadsmc kernel and the baselines it is
measured against, each a function that runs one workload and reports its time,
its memory and the final plant state of the samples it was asked to return.

Every row runs the same closed loop (SPEC.md §1–6: 28-state augmented system,
classic RK4, dt = 1 ms, control held over each step):

* ``blocked`` — :func:`quadsmc.core.blocked.run_batch_blocked`, the
  lane-blocked sweep driver every sweep runs on, 1 or 2 threads (metrics);
* ``traced``  — :func:`quadsmc.core.blocked.run_traced`, its one-lane form
  that records trajectories (one lane per sample, one step per call; here it
  records steps 0 and N only, which gives the final state the checks use);
* ``numpy``   — :func:`quadsmc.oracle.simulate`, a plain NumPy batch RK4
  vectorised over samples (records only the first and last step);
* ``scipy``   — per sample, the control updated every dt by the reference's
  own law, allocation and rotor map (no noise, lag or delay: the benchmark
  configurations have none), and each interval integrated by ``solve_ivp`` (RK45)
  on the reference's right-hand side;
* ``jax``     — a ``jit(vmap(lax.scan))`` transcription of the same loop in
  float64, one sample per vmapped lane.

Memory is the rise of the process's resident-set high-water mark during the
timed call (``/proc/self/clear_refs`` resets it before the call), so it counts
every allocator — NumPy's, numba's, XLA's — alike. Each row runs in its own
process (see ``benchmarks.run``), so rows do not share caches or heaps.
"""
from __future__ import annotations

import os
import time

import numpy as np

from quadsmc.core import layout as L
from quadsmc.engine.runner import n_steps_of as _steps_per_row
from quadsmc.scenario.params import make_table
from quadsmc.scenario.specs import column

# --------------------------------------------------------------------------
# the workload
# --------------------------------------------------------------------------
#: Switching law and derivative source of each configuration (SPEC §4, §5).
CONFIGS = {
    "paper": {"control.switching": L.SW_SIGN, "control.derivative": L.DER_LEVANT},
    "smooth": {"control.switching": L.SW_TANH, "control.derivative": L.DER_MODEL},
}


def bench_table(n: int, horizon: float, config: str = "paper", seed: int = 2018) -> np.ndarray:
    """A Monte-Carlo table: the paper scenario with random disturbances.

    Amplitudes U(0.1, 1) and phases U(−π, π) on every channel. Each parameter
    draws from its own stream, so row i is the same for every n > i (the
    check of a baseline run on fewer samples uses the same rows).
    """
    over = {"sim.horizon": horizon, **CONFIGS[config]}
    for k, ch in enumerate(L.CHANNELS):
        over[f"dist.{ch}.amplitude"] = np.random.default_rng([seed, k, 0]).uniform(0.1, 1.0, n)
        over[f"dist.{ch}.phase"] = np.random.default_rng([seed, k, 1]).uniform(-np.pi, np.pi, n)
    return make_table(n, over)


def n_steps_of(table: np.ndarray) -> int:
    """Steps of the benchmark table (every row has the same horizon and dt)."""
    return int(_steps_per_row(table[:1])[0])


# --------------------------------------------------------------------------
# measurement helpers
# --------------------------------------------------------------------------
def _status_kb(field: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


class PeakMemory:
    """Rise of the resident-set high-water mark (MB) over a ``with`` block.

    Linux only; ``mb`` is None where ``/proc/self/clear_refs`` is unavailable.
    """

    def __enter__(self):
        self.ok = False
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")          # reset VmHWM to the current RSS
            self.ok = True
        except OSError:
            pass
        self.start = _status_kb("VmRSS")
        return self

    def __exit__(self, *exc):
        peak = _status_kb("VmHWM")
        self.mb = (peak - self.start) / 1024.0 if self.ok and peak and self.start else None
        return False


def _result(name, n_samples, n_steps, seconds, peak_mb, compile_s, final, note=""):
    return {
        "name": name, "n_samples": int(n_samples), "n_steps": int(n_steps),
        "seconds": float(seconds),
        "ns_per_sample_step": float(seconds / (n_samples * n_steps) * 1e9),
        "peak_mb": peak_mb, "compile_s": compile_s, "note": note,
        "final": np.asarray(final, dtype=np.float64).tolist(),
    }


# --------------------------------------------------------------------------
# quadsmc: the sweep driver and the trace driver
# --------------------------------------------------------------------------
def _traced(table: np.ndarray):
    """``run_traced`` on ``table``, recording only steps 0 and N (two records
    per row, negligible work): (final plant states (N, 12), metrics (N, M))."""
    from quadsmc.core.blocked import run_traced
    n, n_steps = table.shape[0], n_steps_of(table)
    traces = np.zeros((n, 2, L.N_TRACE))
    n_records = np.zeros(n, dtype=np.int64)
    metrics = np.zeros((n, L.N_METRICS))
    run_traced(table, n_steps, traces, n_records, metrics)
    return traces[:, 1, L.T_STATE:L.T_STATE + L.N_PLANT], metrics


def kernel_final_states(table: np.ndarray) -> np.ndarray:
    """Final plant states (N, 12) from the trace driver (the same equations and
    bits as the sweep driver, which records no state)."""
    final, metrics = _traced(table)
    if (metrics[:, L.M_DIVERGED] != 0).any():
        raise RuntimeError("a benchmark sample diverged; the check would be meaningless")
    return final


def _best_of(repeats: int, make, call):
    """Best wall time and largest peak-memory rise of ``repeats`` runs of
    ``call(*make())`` (the outputs ``make`` allocates are not timed), and the
    last run's outputs."""
    best, peak = np.inf, None
    for _ in range(repeats):
        outs = make()
        with PeakMemory() as mem:
            t0 = time.perf_counter()
            call(*outs)
            elapsed = time.perf_counter() - t0
        best = min(best, elapsed)
        peak = mem.mb if peak is None or (mem.mb is not None and mem.mb > peak) else peak
    return best, peak, outs


#: how the sweep driver runs on several threads (quadsmc/engine/threads.py)
THREADS = "Python threads over nogil kernels"


def _threads_name(threads: int) -> str:
    return f"{threads} thread{'s' if threads > 1 else ''}"


def run_traced_row(table: np.ndarray, threads: int, repeats: int, n_check: int) -> dict:
    """Time ``quadsmc.core.blocked.run_traced`` (one lane per sample, one
    step per call of the step function; records steps 0 and N only): what a
    traced row of ``run_table`` / ``simulate`` costs per sample-step.

    Returns the first ``n_check`` final states (the baselines' check) and
    metric rows (compared bit for bit with the sweep driver's)."""
    import numba

    from quadsmc.core.blocked import run_traced
    numba.set_num_threads(threads)
    t0 = time.perf_counter()
    _traced(table[:1].copy())                     # compile or load from cache
    cache_load_s = time.perf_counter() - t0
    n, n_steps = table.shape[0], n_steps_of(table)
    best, peak, (metrics, traces, n_records) = _best_of(
        repeats,
        lambda: (np.zeros((n, L.N_METRICS)), np.zeros((n, 2, L.N_TRACE)),
                 np.zeros(n, dtype=np.int64)),
        lambda m, tr, nr: run_traced(table, n_steps, tr, nr, m))
    k = min(n_check, n)
    out = _result(f"quadsmc trace driver, {_threads_name(threads)}", n, n_steps, best, peak,
                  None, traces[:k, 1, L.T_STATE:L.T_STATE + L.N_PLANT],
                  note=f"best of {repeats}; one lane per sample, records steps 0 and N; "
                       f"first call (cache load) {cache_load_s:.2f} s")
    out["threading_layer"] = THREADS
    out["diverged"] = int(metrics[:, L.M_DIVERGED].sum())
    out["metrics_head"] = metrics[:k].tolist()
    return out


def run_blocked(table: np.ndarray, threads: int, repeats: int, n_check: int) -> dict:
    """Time ``quadsmc.core.blocked.run_batch_blocked``, the sweep driver
    (metrics only, no traces). Returns the first ``n_check`` metric rows, which
    must equal the trace driver's bit for bit."""
    import numba

    from quadsmc.core.blocked import run_batch_blocked
    numba.set_num_threads(threads)
    t0 = time.perf_counter()
    run_batch_blocked(table[:1].copy(), np.zeros((1, L.N_METRICS)))
    cache_load_s = time.perf_counter() - t0
    n, n_steps = table.shape[0], n_steps_of(table)
    best, peak, (metrics,) = _best_of(repeats, lambda: (np.zeros((n, L.N_METRICS)),),
                                      lambda m: run_batch_blocked(table, m))
    out = _result(f"quadsmc sweep driver, {_threads_name(threads)}", n, n_steps, best, peak,
                  None, [], note=f"best of {repeats}; metrics only; first call (cache load) "
                                 f"{cache_load_s:.2f} s")
    del out["final"]
    out["threading_layer"] = THREADS
    out["diverged"] = int(metrics[:, L.M_DIVERGED].sum())
    out["metrics_head"] = metrics[:n_check].tolist()
    return out


def cold_compile_seconds(which: str = "blocked") -> float:
    """First-call time of ``run_batch_blocked`` (``which="blocked"``) or
    ``run_traced`` (``"traced"``) on a one-row, one-step table with an empty
    numba cache: this process must have been started with ``NUMBA_CACHE_DIR``
    set to an empty directory. Import time is not counted."""
    import numba  # noqa: F401

    from quadsmc.core.blocked import run_batch_blocked
    table = make_table(1, {"sim.horizon": 1e-3})
    t0 = time.perf_counter()
    if which == "blocked":
        run_batch_blocked(table, np.zeros((1, L.N_METRICS)))
    elif which == "traced":
        _traced(table)
    else:
        raise ValueError(f"unknown driver {which!r}")
    return time.perf_counter() - t0


# --------------------------------------------------------------------------
# NumPy: the reference, vectorised over samples
# --------------------------------------------------------------------------
def run_numpy(table: np.ndarray, n_check: int, note: str = "") -> dict:
    """Time :func:`quadsmc.oracle.simulate` (records at steps 0 and N only)."""
    from quadsmc import oracle as reference
    n, n_steps = table.shape[0], n_steps_of(table)
    reference.simulate(table[:2], n_steps=2)      # first-call imports, outside the timing
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        out = reference.simulate(table, record_every=n_steps)
        elapsed = time.perf_counter() - t0
    return _result("NumPy batch RK4 (reference)", n, n_steps, elapsed, mem.mb, None,
                   out["final_state"][:n_check, :L.N_PLANT], note=note)


# --------------------------------------------------------------------------
# SciPy: solve_ivp per sample and control interval
# --------------------------------------------------------------------------
def run_scipy(table: np.ndarray, rtol: float = 1e-10, atol: float = 1e-12) -> dict:
    """Per sample: ZOH control every dt (reference law and rotor map), each
    interval [t_n, t_n + dt] integrated by ``solve_ivp(method="RK45")`` on the
    reference's 28-state right-hand side with U and Ωr held."""
    from scipy.integrate import solve_ivp

    from quadsmc import oracle as reference
    n, n_steps = table.shape[0], n_steps_of(table)
    dt = float(table[0, column("sim.dt")])
    finals = []
    n_rhs = 0
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        for i in range(n):
            row = table[i:i + 1]
            model = reference.Model.from_table(row)
            y = reference.initial_state(row, model)[:, 0]
            omega_r_prev = np.zeros(1)
            noise = np.zeros((reference.N_MEAS, 1))       # the configurations have none
            integral = np.zeros((L.N_CH, 1))              # PID only; not these configurations
            for step in range(n_steps):
                t = step * dt
                u_cmd, _, _, _ = reference.control_law(y[:, None], reference.measured(
                    y[:, None], noise), model, omega_r_prev, integral)
                w_cmd, _ = reference.allocate(u_cmd, model)
                u, omega_r = reference.apply_rotors(w_cmd, np.sqrt(w_cmd), model)

                def rhs(tt, yy, u=u, omega_r=omega_r, model=model, noise=noise):
                    return reference.augmented_rhs(tt, yy[:, None], model, u, omega_r,
                                                   noise)[:, 0]

                sol = solve_ivp(rhs, (t, (step + 1) * dt), y, method="RK45",
                                rtol=rtol, atol=atol)
                n_rhs += sol.nfev
                y = sol.y[:, -1]
                omega_r_prev = omega_r
            finals.append(y[:L.N_PLANT])
        elapsed = time.perf_counter() - t0
    return _result("SciPy solve_ivp RK45 per sample", n, n_steps, elapsed, mem.mb, None, finals,
                   note=f"rtol {rtol:g}, atol {atol:g}; {n_rhs / (n * n_steps):.1f} rhs calls per step")


# --------------------------------------------------------------------------
# JAX: jit(vmap(lax.scan)) of the same loop
# --------------------------------------------------------------------------
def jax_closed_loop(n_steps: int, dt: float):
    """A jitted ``(N, P) table -> (N, 28) final state`` function.

    A third transcription of SPEC §1–5, per sample (scalars and per-channel
    (4,) vectors), vmapped over rows and scanned over steps; the conventions
    are those of :mod:`quadsmc.oracle` (Ωr of the previous step in the law,
    t_n = n·dt, disturbances at the RK4 stage times, general powers).
    """
    import jax
    import jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)

    def col(row, name):
        return row[column(name)]

    def per_channel(row, field):
        return jnp.stack([row[column(field.format(ch=ch))] for ch in L.CHANNELS])

    def parameters(row):
        ixx, iyy, izz = col(row, "vehicle.ixx"), col(row, "vehicle.iyy"), col(row, "vehicle.izz")
        jr, arm = col(row, "vehicle.rotor_inertia"), col(row, "vehicle.arm_length")
        w_min, w_max = col(row, "rotor.omega_min"), col(row, "rotor.omega_max")
        f = {name: per_channel(row, field) for name, field in (
            ("tau", "dist.{ch}.amplitude"), ("omega", "dist.{ch}.frequency"),
            ("phase", "dist.{ch}.phase"), ("m_amp", "dist.{ch}.matched_amplitude"),
            ("m_omega", "dist.{ch}.matched_frequency"), ("m_phase", "dist.{ch}.matched_phase"),
            ("w_obs", "dist.{ch}.observer_frequency"), ("k1", "gain.{ch}.k1"),
            ("k2", "gain.{ch}.k2"), ("lam0", "gain.{ch}.lambda0"), ("lam1", "gain.{ch}.lambda1"),
            ("beta", "gain.{ch}.beta"), ("p", "gain.{ch}.p"), ("q", "gain.{ch}.q"),
            ("L", "gain.{ch}.L"), ("phi", "gain.{ch}.boundary_layer"), ("ref", "ref.{ch}"))}
        f.update(
            g=col(row, "vehicle.gravity"), m=col(row, "vehicle.mass"),
            a1=(iyy - izz) / ixx, a2=jr / ixx, a3=(izz - ixx) / iyy, a4=jr / iyy,
            a5=(ixx - iyy) / izz, b1=arm / ixx, b2=arm / iyy, b3=1.0 / izz,
            k=col(row, "vehicle.thrust_coeff"), b=col(row, "vehicle.drag_coeff"),
            w_lo=jnp.maximum(0.0, w_min * w_min), w_hi=w_max * w_max,
            sw=col(row, "control.switching"), der=col(row, "control.derivative"))
        return f

    def channels(y):
        """x1, x2, z0, z1, r0, r1 of the four channels, each (4,)."""
        return (y[0:2 * L.N_CH:2], y[1:2 * L.N_CH:2], y[L.OBS:L.DIF:2], y[L.OBS + 1:L.DIF:2],
                y[L.DIF::2], y[L.DIF + 1::2])

    def interleave(a, b):
        return jnp.stack([a, b], axis=1).reshape(-1)

    def levant_v0(r0, r1, f, lam0):
        e = r0 - f
        return -lam0 * jnp.sqrt(jnp.abs(e)) * jnp.sign(e) + r1

    def rhs(t, y, P, u, omega_r):
        phi, phid, theta, thetad, psi, psid = y[0], y[1], y[2], y[3], y[4], y[5]
        d = P["tau"] * jnp.sin(P["omega"] * t + P["phase"])
        md = P["m_amp"] * jnp.sin(P["m_omega"] * t + P["m_phase"])
        thrust = u[0] / P["m"]
        cphi, sphi, cth, sth = jnp.cos(phi), jnp.sin(phi), jnp.cos(theta), jnp.sin(theta)
        cpsi, spsi = jnp.cos(psi), jnp.sin(psi)
        plant = jnp.stack([
            phid + d[0],
            P["a1"] * thetad * psid - P["a2"] * thetad * omega_r + P["b1"] * u[1] + md[0],
            thetad + d[1],
            P["a3"] * phid * psid + P["a4"] * phid * omega_r + P["b2"] * u[2] + md[1],
            psid + d[2],
            P["a5"] * phid * thetad + P["b3"] * u[3] + md[2],
            y[L.X_ZD] + d[3],
            -P["g"] + cphi * cth * thrust + md[3],
            y[L.X_XD],
            (cphi * sth * cpsi + sphi * spsi) * thrust,
            y[L.X_YD],
            (cphi * sth * spsi - sphi * cpsi) * thrust,
        ])
        x1, x2, z0, z1, r0, r1 = channels(y)
        k1, k2, w = P["k1"], P["k2"], P["w_obs"]
        inner = k1 * x1 + x2
        dz0 = -k1 * z0 + w * z1 + w * k2 * x1 - k1 * inner
        dz1 = (-w - k2) * z0 - w * k1 * x1 - k2 * inner
        f = z0 + k1 * x1
        dr0 = levant_v0(r0, r1, f, P["lam0"])
        dr1 = -P["lam1"] * jnp.sign(r0 - f)
        return jnp.concatenate([plant, interleave(dz0, dz1), interleave(dr0, dr1)])

    def sig(v, a):
        return jnp.sign(v) * jnp.abs(v) ** a

    def law(y, P, omega_r_prev):
        phi, phid, theta, thetad, psid = y[0], y[1], y[2], y[3], y[5]
        x1, x2, z0, z1, r0, r1 = channels(y)
        dhat = z0 + P["k1"] * x1
        rate = jnp.where(P["der"] == L.DER_LEVANT, levant_v0(r0, r1, dhat, P["lam0"]),
                         jnp.where(P["der"] == L.DER_MODEL, P["w_obs"] * (z1 + P["k2"] * x1), 0.0))
        v = x2 + dhat
        pq = P["p"] / P["q"]
        s = (x1 - P["ref"]) + sig(v, pq) / P["beta"]
        sw = jnp.where(P["sw"] == L.SW_SIGN, jnp.sign(s),
                       jnp.where(P["sw"] == L.SW_SAT, jnp.clip(s / P["phi"], -1.0, 1.0),
                                 jnp.tanh(s / P["phi"])))
        a = jnp.stack([P["a1"] * thetad * psid - P["a2"] * thetad * omega_r_prev,
                       P["a3"] * phid * psid + P["a4"] * phid * omega_r_prev,
                       P["a5"] * phid * thetad, -P["g"]])
        b = jnp.stack([P["b1"], P["b2"], P["b3"], jnp.cos(phi) * jnp.cos(theta) / P["m"]])
        u = -(a + P["beta"] * (P["q"] / P["p"]) * sig(v, 2.0 - pq) + rate + P["L"] * sw) / b
        return jnp.stack([u[3], u[0], u[1], u[2]])      # U1..U4 (alt drives U1)

    def rotors(u, P):
        k, b = P["k"], P["b"]
        total, diff = u[0] / k, u[3] / b
        even, odd = (total + diff) / 2.0, (total - diff) / 2.0
        w = jnp.stack([(odd - u[2] / k) / 2.0, (even - u[1] / k) / 2.0,
                       (odd + u[2] / k) / 2.0, (even + u[1] / k) / 2.0])
        w = jnp.minimum(jnp.maximum(w, P["w_lo"]), P["w_hi"])
        applied = jnp.stack([k * (w[0] + w[1] + w[2] + w[3]), k * (w[3] - w[1]),
                             k * (w[2] - w[0]), b * (w[1] + w[3] - w[0] - w[2])])
        sq = jnp.sqrt(w)
        return applied, sq[1] + sq[3] - sq[0] - sq[2]

    def simulate_one(row):
        P = parameters(row)
        plant = jnp.stack([row[column("init." + s)] for s in L.STATE_NAMES])
        x1 = plant[0:2 * L.N_CH:2]
        z0, z1 = -P["k1"] * x1, -P["k2"] * x1
        y0 = jnp.concatenate([plant, interleave(z0, z1),
                              interleave(z0 + P["k1"] * x1, jnp.zeros(L.N_CH))])

        def step(carry, n):
            y, omega_r_prev = carry
            t = n * dt
            u, omega_r = rotors(law(y, P, omega_r_prev), P)
            h = 0.5 * dt
            k1 = rhs(t, y, P, u, omega_r)
            k2 = rhs(t + h, y + h * k1, P, u, omega_r)
            k3 = rhs(t + h, y + h * k2, P, u, omega_r)
            k4 = rhs(t + dt, y + dt * k3, P, u, omega_r)
            return (y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), omega_r), None

        (y, _), _ = jax.lax.scan(step, (y0, jnp.zeros(())),
                                 jnp.arange(n_steps, dtype=jnp.float64))
        return y

    return jax.jit(jax.vmap(simulate_one))


def run_jax(table: np.ndarray, n_check: int, note: str = "") -> dict:
    """Compile (trace + lower + XLA compile, timed apart) and run the JAX loop."""
    import jax
    n, n_steps = table.shape[0], n_steps_of(table)
    dt = float(table[0, column("sim.dt")])
    fn = jax_closed_loop(n_steps, dt)
    x = jax.device_put(table)
    t0 = time.perf_counter()
    compiled = fn.lower(x).compile()
    compile_s = time.perf_counter() - t0
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        final = compiled(x).block_until_ready()
        elapsed = time.perf_counter() - t0
    final = np.asarray(final)
    return _result(f"JAX {jax.__version__} jit+vmap+scan", n, n_steps, elapsed, mem.mb, compile_s,
                   final[:n_check, :L.N_PLANT], note=note)


def jax_available() -> str | None:
    """None if ``import jax`` works, else the reason it does not."""
    try:
        import jax  # noqa: F401
    except Exception as exc:  # any import failure means: skip the row, say why
        return f"{type(exc).__name__}: {exc}"
    return None


def machine() -> dict:
    """CPU model, core counts and library versions of this run."""
    import platform

    import numba
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {
        "cpu": cpu, "logical_cpus": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
    }
    try:
        import scipy
        info["scipy"] = scipy.__version__
    except ImportError:
        info["scipy"] = None
    try:
        import jax
        info["jax"] = jax.__version__
    except Exception:
        info["jax"] = None
    return info
