"""The lane-blocked kernel (core/blocked.py) against the scalar one (core/batch.py).

* smooth switching (tanh, model derivative): the same metrics to 1e-10 relative;
* the paper's sign switching: within the spread that the scalar kernel itself
  shows when one input is moved by one ulp (sign switching chatters, and a
  chattering loop amplifies rounding differences; the blocked kernel's sin, cos
  and cbrt differ from libm's by an ulp or two);
* bit for bit the same row alone, inside a batch of 64, on 1 or 2 threads;
* divergence flagged at the same time; the libm fallbacks beyond TRIG_LIMIT;
  rows using extensions the blocked kernel lacks go to the scalar kernel.

Horizons are short; every kernel compiles (or loads from numba's cache) once
per module through the ``kernels`` fixture.
"""
import numba
import numpy as np
import pytest

from quadsmc.core import layout as L
from quadsmc.core.batch import run_batch
from quadsmc.core.blocked import LANES, TRIG_LIMIT, run_batch_blocked, supported
from quadsmc.params import make_table

SMOOTH = {"control.switching": "tanh", "control.derivative": "model"}


def scalar_metrics(table):
    n = len(table)
    m = np.empty((n, L.N_METRICS))
    run_batch(table, m, np.full(n, -1, dtype=np.int64), 1, np.empty((1, 1, L.N_TRACE)),
              np.zeros(1, dtype=np.int64))
    return m


def blocked_metrics(table):
    m = np.empty((len(table), L.N_METRICS))
    return run_batch_blocked(table, m)


@pytest.fixture(scope="module")
def kernels():
    """Compile (or load) both kernels once, on a table that takes every path."""
    table = make_table(2, {"sim.horizon": 0.002, "control.switching": [0, 2],
                           "gain.roll.p": [5.0, 7.0], "gain.roll.q": [3.0, 5.0],
                           "dist.roll.matched_amplitude": [0.0, 1.0]})
    scalar_metrics(table)
    blocked_metrics(table)
    yield
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


@pytest.fixture
def rng():
    """This module's own generator (not the session's), so that its tables do
    not depend on which other tests ran first."""
    return np.random.default_rng(20180707)


def rel_diff(a, b):
    """|a − b| / max(|a|, |b|), 0 where both are equal or both NaN."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.abs(a - b) / np.maximum(np.abs(a), np.abs(b))
    r[(a == b) | (np.isnan(a) & np.isnan(b))] = 0.0
    return r


def assert_close(blocked, scalar, rtol, what):
    assert np.array_equal(np.isnan(blocked), np.isnan(scalar)), f"{what}: NaN pattern differs"
    r = rel_diff(blocked, scalar)
    i, k = np.unravel_index(np.argmax(r), r.shape)
    assert r[i, k] <= rtol, (f"{what}: row {i} {L.METRIC_NAMES[k]} blocked {blocked[i, k]!r} "
                             f"scalar {scalar[i, k]!r} (rel {r[i, k]:.2e} > {rtol:.0e})")


def random_table(rng, n, horizon, gains=True, **fixed):
    """Random disturbances and initial states; random gains too unless ``gains``
    is false (some random gain sets make even tanh switching chatter: their
    metrics move by 1e-5 when init.z moves by one ulp)."""
    over = {"sim.horizon": horizon}
    for ch in L.CHANNELS:
        over[f"dist.{ch}.amplitude"] = rng.uniform(0, 2, n)
        over[f"dist.{ch}.frequency"] = rng.uniform(0.2, 3, n)
        over[f"dist.{ch}.phase"] = rng.uniform(-np.pi, np.pi, n)
        if gains:
            over[f"gain.{ch}.L"] = rng.uniform(0.5, 5, n)
            over[f"gain.{ch}.beta"] = rng.uniform(0.5, 5, n)
            over[f"gain.{ch}.observer_pole"] = rng.uniform(2, 10, n)
    over["init.phi"] = rng.uniform(-0.2, 0.2, n)
    over["init.psi"] = rng.uniform(-1, 1, n)
    over["init.z"] = rng.uniform(8, 12, n)
    over["gain.roll.p"] = rng.choice([5.0, 7.0], n)  # 7/5 exercises the pow path
    over["gain.roll.q"] = np.where(over["gain.roll.p"] == 7.0, 5.0, 3.0)
    over.update(fixed)
    return make_table(n, over)


# -- (a) agreement with the scalar kernel --------------------------------------
def ulp_spread(table):
    """Per row, how far the scalar kernel's own metrics move (the largest
    relative change over all metrics) when one input moves by one ulp — init.z,
    init.phi, init.psi, the mass, every disturbance phase or every amplitude:
    what rounding alone does to this closed loop."""
    base = scalar_metrics(table)
    spread = np.zeros(len(table))
    probes = [[L.P_INIT + L.X_Z], [L.P_INIT + L.X_PHI], [L.P_INIT + L.X_PSI], [L.P_MASS],
              [L.ch_col(j, L.F_PHASE) for j in range(L.N_CH)],
              [L.ch_col(j, L.F_AMP) for j in range(L.N_CH)]]
    for cols in probes:
        moved = table.copy()
        moved[:, cols] = np.nextafter(moved[:, cols], np.inf)
        spread = np.maximum(spread, rel_diff(scalar_metrics(moved), base).max(axis=1))
    return spread


def test_paper_scenario_smooth_agrees_to_1e10(kernels):
    table = make_table(2, {**SMOOTH, "sim.horizon": 3.0, "plant.drag": [0, 1]})
    assert_close(blocked_metrics(table), scalar_metrics(table), 1e-10, "paper, tanh")


def test_smooth_switching_agrees_to_1e10(kernels, rng):
    """Random disturbances, initial states and extensions with tanh switching.

    Most rows agree to 1e-10. A few do not, and neither does the scalar kernel
    with itself: tanh switching with Φ = 0.05 still chatters for some
    disturbances, and then tv_u and rms_u move by up to 1e-2 when one input
    moves by one ulp (ulp_spread). Those rows are held to 100 times that."""
    n = 48
    table = random_table(rng, n, 1.0, gains=False, **SMOOTH,
                         **{"dist.pitch.matched_amplitude": rng.choice([0.0, 0.0, 0.0, 1.5], n),
                            "dist.yaw.step": rng.choice([0.0, 0.3], n),
                            "dist.yaw.step_time": 0.4, "plant.drag": rng.integers(0, 2, n),
                            "plant.mass_scale": rng.uniform(0.9, 1.1, n),
                            "plant.thrust_scale": rng.uniform(0.95, 1.05, n)})
    assert supported(table).all()
    blocked, scalar = blocked_metrics(table), scalar_metrics(table)
    assert np.array_equal(np.isnan(blocked), np.isnan(scalar))
    spread = ulp_spread(table)
    tol = np.maximum(1e-10, 100.0 * spread)
    r = rel_diff(blocked, scalar).max(axis=1)
    bad = np.flatnonzero(r > tol)
    assert not bad.size, [(i, r[i], spread[i]) for i in bad]
    assert (spread <= 1e-12).mean() > 0.6, "the 1e-10 bound must hold for most rows"
    np.testing.assert_array_less(r[spread <= 1e-12], 1e-10)


# -- (b) bit-reproducibility -------------------------------------------------------
def mixed_table(rng, n):
    """Every mode, both power paths, matched/step/drag on some rows, a row that
    diverges, one whose yaw is beyond TRIG_LIMIT, and rows the blocked kernel
    hands to the scalar one (PID, control.every = 2)."""
    table = random_table(rng, n, 0.3, **{
        "control.switching": rng.integers(0, 3, n),
        "control.derivative": rng.integers(0, 3, n),
        "dist.roll.matched_amplitude": rng.choice([0.0, 0.0, 1.0], n),
        "dist.alt.step": rng.choice([0.0, 0.5], n), "dist.alt.step_time": 0.1,
        "plant.drag": rng.integers(0, 2, n)})
    table[3, L.ch_col(3, L.F_AMP)] = 400.0                       # diverges
    table[3, L.P_MAX_ALT_ERR] = 1.0
    table[5, L.P_INIT + L.X_PSI] = table[5, L.ch_col(2, L.F_REF)] = 2 * TRIG_LIMIT
    table[7, L.P_KIND] = L.K_PID
    table[11, L.P_EVERY] = 2.0
    return table


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_of_64_equals_each_row_alone_bit_for_bit(kernels, rng, threads):
    table = mixed_table(rng, 64)
    assert not supported(table)[[7, 11]].any()
    numba.set_num_threads(1)
    alone = np.array([blocked_metrics(table[i:i + 1])[0] for i in range(len(table))])
    numba.set_num_threads(threads)
    batch = blocked_metrics(table)
    for i in range(len(table)):
        np.testing.assert_array_equal(batch[i], alone[i], err_msg=f"row {i}")
    assert batch[3, L.M_DIVERGED] == 1.0 and batch[5, L.M_DIVERGED] == 0.0
    # a row's place in its block does not matter either
    perm = rng.permutation(len(table))
    np.testing.assert_array_equal(blocked_metrics(table[perm]), batch[perm])


def test_padding_and_grouping(kernels):
    """N not a multiple of LANES, and rows of two horizons and two steps."""
    table = make_table(LANES + 3, {**SMOOTH, "sim.horizon": [0.2] * LANES + [0.1, 0.2, 0.2],
                                   "sim.dt": [1e-3] * (LANES + 1) + [5e-4, 1e-3]})
    assert_close(blocked_metrics(table), scalar_metrics(table), 1e-10, "groups")
    with pytest.raises(ValueError):
        run_batch_blocked(table, np.empty((2, L.N_METRICS)))


# -- (b2) packing the live lanes between phases ------------------------------------
def test_packing_moves_each_live_lane_whole_and_finishes_the_dead(kernels):
    """_compact on three blocks with lanes marked dead: the live ones end up in
    ceil(live / LANES) blocks, each with its whole column of the work array
    and its table row, and every dead lane's metric row is written from its
    own column."""
    from quadsmc.core import blocked as B
    n = 3 * LANES
    table = make_table(n, {"sim.horizon": 1.0, "init.z": np.linspace(8.0, 12.0, n)})
    W = np.zeros((3, B.N_ROWS * LANES))
    slot = np.empty(n, dtype=np.int64)
    alive = np.empty(3, dtype=np.int64)
    modes = np.zeros((3, 4), dtype=np.int64)
    B._init_blocks(table, np.arange(n, dtype=np.int64), W, slot, alive, modes)
    dead = np.zeros(n, bool)
    dead[rng_dead := [0, 3, 4, 9, 15, 17, 20, 21, 22, 30]] = True    # 10 dead, 38 live
    for s in rng_dead:
        W[s // LANES, B.R_ALIVE * LANES + s % LANES] = 0.0
        W[s // LANES, B.R_NDIV * LANES + s % LANES] = 100.0 + s
    before = {s: W[s // LANES].reshape(B.N_ROWS, LANES)[:, s % LANES].copy() for s in range(n)}
    metrics = np.full((n, L.N_METRICS), -7.0)
    nb = B._compact(W, 3, 1000, slot, alive, modes, metrics, False)
    assert nb == 3 and alive[:3].sum() == 38            # 38 live lanes need 3 blocks
    nb = B._compact(W, 3, 1000, slot, alive, modes, metrics, False)
    assert nb == 3
    # kill 7 more in the first two blocks: 31 live lanes fit in 2 blocks
    more = [s for s in range(2 * LANES) if slot[s] >= 0][:7]
    for s in more:
        W[s // LANES, B.R_ALIVE * LANES + s % LANES] = 0.0
        W[s // LANES, B.R_NDIV * LANES + s % LANES] = 200.0
    killed = {int(slot[s]) for s in more}
    for r in killed:
        before[r] = None
    nb = B._compact(W, 3, 1000, slot, alive, modes, metrics, False)
    assert nb == 2 and alive[:2].sum() == 31
    live = sorted(int(r) for r in slot[:2 * LANES] if r >= 0)
    assert live == sorted(set(range(n)) - set(rng_dead) - killed)
    for s in range(2 * LANES):
        if slot[s] >= 0:
            np.testing.assert_array_equal(W[s // LANES].reshape(B.N_ROWS, LANES)[:, s % LANES],
                                          before[int(slot[s])], err_msg=f"row {slot[s]}")
    for r in rng_dead:
        assert metrics[r, L.M_DIVERGED] == 1.0 and metrics[r, L.M_T_DIV] == (100.0 + r) * 1e-3
    for r in killed:
        assert metrics[r, L.M_T_DIV] == pytest.approx(0.2)
    assert (metrics[live] == -7.0).all()                 # the live are not finished yet


def test_lanes_packed_across_phases_keep_their_bits(kernels, rng):
    """The amplitude study's mix, 1.5 s (seven phases), and three rows that
    diverge at once: about half of the rows diverge, in three phases or more,
    so live lanes move between blocks; every row's metrics are those it gets
    alone, in any order."""
    from quadsmc.core.blocked import PHASE
    n = 3 * LANES + 5
    table = make_table(n, {"sim.horizon": 1.5, **{f"dist.{ch}.amplitude": rng.uniform(0, 12, n)
                                                  for ch in L.CHANNELS}})
    table[[2, 20, 40], L.ch_col(3, L.F_AMP)] = 120.0        # these diverge in the first steps
    assert round(1.5 / 1e-3) > 4 * PHASE
    batch = blocked_metrics(table)
    phases = np.unique(batch[batch[:, L.M_DIVERGED] == 1.0, L.M_T_DIV] // (PHASE * 1e-3))
    assert len(phases) >= 3, phases
    assert 0.2 < batch[:, L.M_DIVERGED].mean() < 0.8
    alone = np.array([blocked_metrics(table[i:i + 1])[0] for i in range(n)])
    np.testing.assert_array_equal(batch, alone)
    perm = rng.permutation(n)
    np.testing.assert_array_equal(blocked_metrics(table[perm]), batch[perm])
    scalar = scalar_metrics(table)
    np.testing.assert_array_equal(batch[:, L.M_DIVERGED], scalar[:, L.M_DIVERGED])


def test_moved_lanes_keep_their_fixups(kernels, rng):
    """37 rows that diverge within the first phase, then 16 that hold and use
    every per-block path: tanh and sat switching, the model derivative, p/q =
    7/5 (pow), a matched disturbance, a step after the first phase, a yaw
    beyond TRIG_LIMIT (libm fallback). The 16 sit in blocks 2 and 3, so after
    the first phase all of them move into block 0, whose first lanes had none
    of these modes: its fix-ups must follow the lanes that arrive."""
    from quadsmc.core.blocked import PHASE
    n_dead, n = 37, 37 + LANES
    table = random_table(rng, n, 1.0, gains=False, **{"gain.roll.p": 5.0, "gain.roll.q": 3.0})
    table[:n_dead, L.ch_col(3, L.F_AMP)] = 120.0      # against a 2 m bound: gone in a few steps
    table[:n_dead, L.P_MAX_ALT_ERR] = 2.0
    live = np.arange(n_dead, n)
    table[live[:3], L.P_SWITCHING] = [L.SW_TANH, L.SW_TANH, L.SW_SAT]
    table[live[3], L.P_DERIVATIVE] = L.DER_MODEL
    table[live[4:6], L.ch_col(0, L.F_P)] = 7.0
    table[live[4:6], L.ch_col(0, L.F_Q)] = 5.0
    table[live[6:8], L.ch_col(1, L.F_MAMP)] = 1.0
    table[live[8:10], L.ch_col(0, L.F_STEP)] = 0.5
    table[live[8:10], L.ch_col(0, L.F_STEP_T)] = 0.6
    table[live[10], L.P_INIT + L.X_PSI] = table[live[10], L.ch_col(2, L.F_REF)] = 2 * TRIG_LIMIT
    batch = blocked_metrics(table)
    assert (batch[:n_dead, L.M_DIVERGED] == 1.0).all()
    assert (batch[:n_dead, L.M_T_DIV] < PHASE * 1e-3).all()
    assert (batch[live, L.M_DIVERGED] == 0.0).all()
    alone = np.array([blocked_metrics(table[i:i + 1])[0] for i in live])
    np.testing.assert_array_equal(batch[live], alone)
    # and the paths made a difference: the same rows without them differ
    plain = table[live].copy()
    plain[:, L.P_SWITCHING] = L.SW_SIGN
    assert not np.array_equal(blocked_metrics(plain)[:3], alone[:3])


# -- (c) divergence and the fallbacks ----------------------------------------------
@pytest.mark.parametrize("switching", ["sign", "tanh"])
def test_divergence_flagged_at_the_scalar_kernels_time(kernels, switching):
    # a huge altitude disturbance against a 2 m bound, and a roll kicked out of
    # a tight sim.max_angle; both diverge after a few steps
    alt = make_table(3, {"sim.horizon": 1.0, "control.switching": switching,
                         "dist.alt.amplitude": [30.0, 60.0, 120.0], "sim.max_alt_error": 2.0})
    roll = make_table(3, {"sim.horizon": 1.0, "control.switching": switching,
                          "sim.max_angle": 0.2, "init.phi": [0.19, 0.199, 0.1999],
                          "init.phi_dot": [3.0, 1.0, 0.5]})
    for table in (alt, roll):
        blocked, scalar = blocked_metrics(table), scalar_metrics(table)
        assert (scalar[:, L.M_DIVERGED] == 1.0).all()
        np.testing.assert_array_equal(blocked[:, L.M_DIVERGED], scalar[:, L.M_DIVERGED])
        np.testing.assert_array_equal(blocked[:, L.M_T_DIV], scalar[:, L.M_T_DIV])
        np.testing.assert_array_equal(blocked[:, L.M_T_END], scalar[:, L.M_T_END])
        assert np.isnan(blocked[:, L.M_CH + L.M_SETTLE]).all()


def test_beyond_trig_limit_uses_libm(kernels):
    """A yaw held at 2e6 rad (the attitude fallback, every step) and disturbance
    phases past TRIG_LIMIT (the disturbance fix-up). 1e-9: at |ω t + φ| ~ 5e6
    the stage-time arguments themselves carry rounding errors of 1e-10."""
    table = make_table(3, {**SMOOTH, "sim.horizon": 0.5,
                           "init.psi": [2e6, 0.0, 0.0], "ref.yaw": [2e6, 0.0, 0.0],
                           "dist.roll.phase": [0.0, 3e6, -5e6]})
    assert_close(blocked_metrics(table), scalar_metrics(table), 1e-9, "trig limit")


def test_unsupported_rows_run_on_the_scalar_kernel(kernels):
    table = make_table(3, {"sim.horizon": 0.2, "control.kind": [3, 1, 0],
                           "dist.roll.amplitude2": [0.0, 0.0, 0.5]})
    assert not supported(table).any()
    np.testing.assert_array_equal(blocked_metrics(table), scalar_metrics(table))


# ---------------------------------------------------------------------------
# every extension either runs in the vector code or is sent to the scalar one
# ---------------------------------------------------------------------------
EXTENSIONS = [
    {"plant.drag": "on", "init.x_dot": 1.0}, {"plant.mass_scale": 1.1},
    {"plant.ixx_scale": 1.2, "plant.izz_scale": 0.9}, {"plant.thrust_scale": 0.95},
    {"plant.torque_scale": 1.05}, {"dist.roll.step": 0.3, "dist.roll.step_time": 0.4},
    {"dist.pitch.matched_amplitude": 0.5}, {"rotor.omega_max": 540.0},
    {"rotor.omega_min": 560.0}, {"dist.yaw.observer_frequency": 1.3},
    {"control.kind": "linear_smc"}, {"control.kind": "pid"},
    {"control.kind": "ntsmc_no_observer"}, {"control.every": 3}, {"control.delay": "on"},
    {"rotor.time_constant": 0.02}, {"noise.angle_std": 1e-4}, {"noise.vz_std": 1e-3},
    {"dist.alt.amplitude2": 0.2}, {"dist.roll.noise_std": 0.1},
    {"gain.roll.p": 7, "gain.roll.q": 5}, {"sim.max_alt_error": 4.0},
]


@pytest.mark.parametrize("over", EXTENSIONS, ids=lambda o: ",".join(o))
def test_no_extension_is_silently_ignored(over):
    """Each option, on a smooth configuration, gives the blocked kernel the
    scalar kernel's metrics (to 1e-6) — whether the vector code implements it
    or hands the row over. An option the vector code neither implements nor
    rejects in ``supported`` would show up here as a gross difference."""
    from quadsmc.core.batch import run_batch
    table = make_table(1, {"sim.horizon": 1.0, "control.switching": "tanh",
                           "control.derivative": "model", **over})
    ms = np.empty((1, L.N_METRICS))
    run_batch(table, ms, np.full(1, -1, np.int64), 1, np.empty((1, 1, L.N_TRACE)),
              np.zeros(1, np.int64))
    mb = run_batch_blocked(table, np.empty((1, L.N_METRICS)))
    base = make_table(1, {"sim.horizon": 1.0, "control.switching": "tanh",
                          "control.derivative": "model"})
    m0 = run_batch_blocked(base, np.empty((1, L.N_METRICS)))
    np.testing.assert_allclose(mb, ms, rtol=1e-6, atol=1e-12)
    assert not np.array_equal(mb, m0, equal_nan=True), "the option changed nothing"
