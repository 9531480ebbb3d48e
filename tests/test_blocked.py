"""The lane-blocked driver (core/blocked.py): bit-reproducibility, packing,
grouping, divergence and the libm fix-ups.

* bit for bit the same row alone, inside a batch of 64, on 1 or 2 threads, at
  any position, and the same as the trace driver (its one-lane form) gives;
* lanes packed between phases keep their bits and their option loops;
* divergence flagged where the trajectory leaves its bounds; arguments beyond
  TRIG_LIMIT handled by libm (checked against the NumPy reference).

The agreement of the equations with SPEC is tested against the independent
reference in test_oracle.py and test_oracle_options.py. Horizons are
short; every run here is on the session's one specialisation
(conftest.SESSION_PATHS: every option loop compiled in, the per-block flags
deciding which run), which the ``kernels`` fixture compiles or loads once.
The same comparison with each row on its own specialisation (22 of them for
the 64-row table, each a compile on a cold cache) is in the slow tier.
"""
import numba
import numpy as np
import pytest
from conftest import SESSION_PATHS

from quadsmc import oracle as reference
from quadsmc.core import layout as L
from quadsmc.core.blocked import LANES, N_PATHS, run_batch_blocked, run_traced
from quadsmc.core.fmath import TRIG_LIMIT
from quadsmc.scenario.params import make_table

SMOOTH = {"control.switching": "tanh", "control.derivative": "model"}


def traced_metrics(table, every=1, paths=SESSION_PATHS):
    """Metrics of every row through the trace driver (and the traces)."""
    n = len(table)
    steps = np.rint(table[:, L.P_HORIZON] / table[:, L.P_DT]).astype(int)
    traces = np.zeros((n, int(steps.max()) // every + 1, L.N_TRACE))
    n_rec = np.zeros(n, dtype=np.int64)
    m = np.empty((n, L.N_METRICS))
    run_traced(table, every, traces, n_rec, m, paths=paths)
    return m, [traces[i, :n_rec[i]] for i in range(n)]


def blocked_metrics(table, paths=SESSION_PATHS):
    """Metrics of every row through the sweep driver; ``paths=None`` is the
    driver's default, the table's own option loops only."""
    m = np.empty((len(table), L.N_METRICS))
    return run_batch_blocked(table, m, paths=paths)


@pytest.fixture(scope="module")
def kernels():
    """Compile (or load) both drivers once on the session's mask, on a table
    that takes several paths."""
    table = make_table(2, {"sim.horizon": 0.002, "control.switching": [0, 2],
                           "gain.roll.p": [5.0, 7.0], "gain.roll.q": [3.0, 5.0],
                           "dist.roll.matched_amplitude": [0.0, 1.0]})
    traced_metrics(table)
    blocked_metrics(table)
    yield
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


@pytest.fixture
def rng():
    """This module's own generator (not the session's), so that its tables do
    not depend on which other tests ran first."""
    return np.random.default_rng(20180707)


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


# -- (b) bit-reproducibility -------------------------------------------------------
def mixed_table(rng, n):
    """Every mode, both power paths, matched/step/drag on some rows, a row that
    diverges, one whose yaw is beyond TRIG_LIMIT, every controller kind, the
    control timing options, measurement and disturbance noise, a motor lag."""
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
    table[8, L.P_KIND] = L.K_LINEAR_SMC
    table[9, L.P_KIND] = L.K_NTSMC_NO_DO
    table[11, L.P_EVERY] = 2.0
    table[12, L.P_DELAY] = 1.0
    table[13, L.P_TAU_M] = 0.02
    table[14, L.P_NOISE_ANGLE] = 1e-4
    table[15, L.ch_col(0, L.F_NOISE_STD)] = 0.2
    table[16, L.ch_col(1, L.F_AMP2)] = 0.3
    return table


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_of_64_equals_each_row_alone_bit_for_bit(kernels, rng, threads):
    table = mixed_table(rng, 64)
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
    # and the trace driver, the same step function on one lane, gives the same bits
    np.testing.assert_array_equal(traced_metrics(table)[0], batch)


@pytest.mark.slow
def test_each_row_on_its_own_specialisation_equals_the_batch(kernels, rng):
    """The 64-row table of the test above with the drivers' default masks: each
    row alone on the option loops it uses (22 specialisations, each compiled on
    a cold cache), the batch on their union, the trace driver on each row's
    own: the same bits as on the session's all-loop specialisation."""
    table = mixed_table(rng, 64)
    numba.set_num_threads(1)
    alone = np.array([blocked_metrics(table[i:i + 1], paths=None)[0] for i in range(len(table))])
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    batch = blocked_metrics(table, paths=None)
    np.testing.assert_array_equal(batch, alone)
    np.testing.assert_array_equal(blocked_metrics(table), batch)
    own = np.array([traced_metrics(table[i:i + 1], paths=None)[0][0] for i in range(len(table))])
    np.testing.assert_array_equal(own, batch)


def test_padding_and_grouping(kernels):
    """N not a multiple of LANES, and rows of two horizons and two steps."""
    table = make_table(LANES + 3, {**SMOOTH, "sim.horizon": [0.2] * LANES + [0.1, 0.2, 0.2],
                                   "sim.dt": [1e-3] * (LANES + 1) + [5e-4, 1e-3]})
    blocked = blocked_metrics(table)
    np.testing.assert_array_equal(blocked, traced_metrics(table)[0])
    assert blocked[LANES, L.M_T_END] == pytest.approx(0.1)
    assert blocked[LANES + 1, L.M_T_END] == pytest.approx(0.2)
    assert not np.isnan(blocked[:, L.M_CH + L.M_RMS_E]).any()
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
    modes = np.zeros((3, N_PATHS), dtype=np.int64)
    B._init_blocks(table, np.arange(n, dtype=np.int64), W, slot, alive, modes)
    dead = np.zeros(n, bool)
    dead[rng_dead := [0, 3, 4, 9, 15, 17, 20, 21, 22, 30]] = True    # 10 dead, 38 live
    for s in rng_dead:
        W[s // LANES, L.R_ALIVE * LANES + s % LANES] = 0.0
        W[s // LANES, L.R_NDIV * LANES + s % LANES] = 100.0 + s
    before = {s: W[s // LANES].reshape(B.N_ROWS, LANES)[:, s % LANES].copy() for s in range(n)}
    metrics = np.full((n, L.N_METRICS), -7.0)
    nb = B._compact(W, 3, 1000, slot, alive, modes, metrics, False)
    assert nb == 3 and alive[:3].sum() == 38            # 38 live lanes need 3 blocks
    nb = B._compact(W, 3, 1000, slot, alive, modes, metrics, False)
    assert nb == 3
    # kill 7 more in the first two blocks: 31 live lanes fit in 2 blocks
    more = [s for s in range(2 * LANES) if slot[s] >= 0][:7]
    for s in more:
        W[s // LANES, L.R_ALIVE * LANES + s % LANES] = 0.0
        W[s // LANES, L.R_NDIV * LANES + s % LANES] = 200.0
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


def test_moved_lanes_keep_their_fixups(kernels, rng):
    """37 rows that diverge within the first phase, then 16 that hold and use
    every block-level path: tanh and sat switching, the model derivative, p/q =
    7/5 (pow), a matched disturbance, a step after the first phase, a yaw
    beyond TRIG_LIMIT (libm fix-up), measurement noise, a second harmonic,
    disturbance noise. The 16 sit in blocks 2 and 3, so after the first phase
    all of them move into block 0, whose first lanes had none of these
    modes: its option loops must follow the lanes that arrive."""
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
    table[live[11], L.P_NOISE_RATE] = 1e-3
    table[live[12], L.ch_col(2, L.F_AMP2)] = 0.4
    table[live[13], L.ch_col(3, L.F_NOISE_STD)] = 0.2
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
def test_divergence_flagged_where_the_trajectory_leaves_its_bounds(kernels, switching):
    # a huge altitude disturbance against a 6 m bound (z starts 5 m off), and a
    # roll kicked out of a tight sim.max_angle; both diverge after a few steps
    alt = make_table(3, {"sim.horizon": 1.0, "control.switching": switching,
                         "dist.alt.amplitude": [30.0, 60.0, 120.0], "sim.max_alt_error": 6.0})
    roll = make_table(3, {"sim.horizon": 1.0, "control.switching": switching,
                          "sim.max_angle": 0.2, "init.phi": [0.19, 0.199, 0.1999],
                          "init.phi_dot": [3.0, 1.0, 0.5]})
    for table, leaves in ((alt, lambda tr: np.abs(tr[:, L.T_STATE + L.X_Z] - 10.0) > 6.0),
                          (roll, lambda tr: np.abs(tr[:, L.T_STATE + L.X_PHI]) >= 0.2)):
        blocked = blocked_metrics(table)
        traced, traces = traced_metrics(table)
        np.testing.assert_array_equal(blocked, traced)
        assert (blocked[:, L.M_DIVERGED] == 1.0).all()
        assert np.isnan(blocked[:, L.M_CH + L.M_SETTLE]).all()
        for i, tr in enumerate(traces):
            # every recorded state is inside the bounds; the step after the
            # last one left them, at t_diverged = (records) · dt
            assert not leaves(tr).any()
            assert blocked[i, L.M_T_DIV] == pytest.approx(len(tr) * 1e-3)
            assert blocked[i, L.M_T_END] == pytest.approx((len(tr) - 1) * 1e-3)


def test_beyond_trig_limit_uses_libm(kernels):
    """A yaw held at 2e6 rad (the attitude fix-up, every stage) and disturbance
    phases past TRIG_LIMIT (the disturbance fix-up), against the NumPy
    reference. 1e-9: at |ω t + φ| ~ 5e6 the stage-time arguments themselves
    carry rounding errors of 1e-10."""
    table = make_table(3, {**SMOOTH, "sim.horizon": 0.5,
                           "init.psi": [2e6, 0.0, 0.0], "ref.yaw": [2e6, 0.0, 0.0],
                           "dist.roll.phase": [0.0, 3e6, -5e6]})
    _, traces = traced_metrics(table)
    ref = reference.simulate(table)
    for i in range(3):
        k = [L.T_STATE + s for s in range(L.N_PLANT)]
        np.testing.assert_allclose(traces[i][:, k], ref["state"][i, :, :L.N_PLANT], rtol=1e-9,
                                   atol=1e-9, err_msg=f"row {i}")
        np.testing.assert_allclose(traces[i][:, L.T_D:L.T_D + L.N_CH], ref["d"][i], rtol=1e-9,
                                   atol=1e-12, err_msg=f"row {i}")
