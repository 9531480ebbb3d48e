"""The batch driver: every row's metrics are independent of its neighbours and
of the thread count, bit for bit; divergence stops a sample, never the batch."""
import numpy as np
import pytest

from quadsmc import make_table, run_table
from quadsmc.core import layout as L


def random_table(rng, n, horizon=1.0):
    over = {"sim.horizon": horizon}
    for ch in L.CHANNELS:
        over[f"dist.{ch}.amplitude"] = rng.uniform(0, 3, n)
        over[f"dist.{ch}.frequency"] = rng.uniform(0.2, 3, n)
        over[f"dist.{ch}.phase"] = rng.uniform(-np.pi, np.pi, n)
        over[f"gain.{ch}.L"] = rng.uniform(0.5, 5, n)
        over[f"gain.{ch}.beta"] = rng.uniform(0.5, 5, n)
        over[f"gain.{ch}.observer_pole"] = rng.uniform(2, 10, n)
    over["control.switching"] = rng.integers(0, 3, n)
    over["control.derivative"] = rng.integers(0, 3, n)
    over["gain.roll.p"] = rng.choice([5.0, 7.0], n)  # 7/5 exercises the pow path
    over["gain.roll.q"] = np.where(over["gain.roll.p"] == 7.0, 5.0, 3.0)
    return make_table(n, over)


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_equals_one_at_a_time(rng, threads):
    table = random_table(rng, 64)
    batch = run_table(table, n_threads=threads).metrics
    for i in range(len(table)):
        alone = run_table(table[i:i + 1], n_threads=1).metrics[0]
        np.testing.assert_array_equal(batch[i], alone, err_msg=f"row {i}")
    assert np.isfinite(batch[:, L.M_CH + L.M_MAX_E]).all()


def test_thread_count_does_not_change_results(rng):
    table = random_table(rng, 40)
    one = run_table(table, n_threads=1).metrics
    two = run_table(table, n_threads=2).metrics
    np.testing.assert_array_equal(one, two)


def test_divergence_is_flagged_and_does_not_stop_the_batch():
    # row 1 cannot hold altitude against a 40 m/s heave disturbance: the thrust
    # cannot go below zero, so z runs away past the 5 m bound.
    table = make_table(3, {"sim.horizon": 4.0, "sim.max_alt_error": 5.0,
                           "dist.alt.amplitude": [0.5, 40.0, 0.5]})
    res = run_table(table)
    m = res.metrics
    assert m[1, L.M_DIVERGED] == 1.0
    assert 0.0 < m[1, L.M_T_DIV] < 4.0
    assert m[1, L.M_T_END] < m[1, L.M_T_DIV]
    assert np.isnan(m[1, L.M_CH + 3 * L.M_CH_STRIDE + L.M_SETTLE])
    for i in (0, 2):
        assert m[i, L.M_DIVERGED] == 0.0 and np.isnan(m[i, L.M_T_DIV])
        assert m[i, L.M_T_END] == pytest.approx(4.0)
    np.testing.assert_array_equal(m[0], m[2])
    assert res.status(1).name == "DIVERGED"


def test_non_finite_state_is_divergence():
    """A gain that blows the state up to inf/NaN is caught, not propagated."""
    table = make_table(1, {"sim.horizon": 2.0, "gain.*.L": 1e30})   # the value budget's largest
    m = run_table(table).metrics[0]
    assert m[L.M_DIVERGED] == 1.0 and m[L.M_T_DIV] <= 2.0


def test_metrics_match_a_recorded_trace():
    """The online accumulators against the same quantities from the trace."""
    table = make_table(1, {"sim.horizon": 3.0, "control.switching": "tanh",
                           "dist.roll.amplitude": 1.5})
    res = run_table(table, trace_rows=[0], every=1)
    tr = res.traces[0]
    m = dict(zip(L.METRIC_NAMES, res.metrics[0]))
    n = len(tr) - 1
    late = np.arange(n + 1) >= n // 2
    for j, ch in enumerate(L.CHANNELS):
        e = tr[:, L.T_STATE + 2 * j] - table[0, L.ch_col(j, L.F_REF)]
        u = tr[:, L.T_U + (j + 1) % 4]
        dtl = tr[:, L.T_D + j] - tr[:, L.T_DHAT + j]
        assert m[f"max_abs_e_{ch}"] == pytest.approx(np.abs(e).max(), rel=1e-12)
        assert m[f"rms_e_{ch}"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)
        assert m[f"rms_e_late_{ch}"] == pytest.approx(np.sqrt(np.mean(e[late] ** 2)), rel=1e-12)
        assert m[f"rms_dtilde_late_{ch}"] == pytest.approx(
            np.sqrt(np.mean(dtl[late] ** 2)), rel=1e-9, abs=1e-15)
        assert m[f"max_abs_u_{ch}"] == pytest.approx(np.abs(u).max(), rel=1e-12)
        assert m[f"rms_u_{ch}"] == pytest.approx(np.sqrt(np.mean(u ** 2)), rel=1e-12)
        assert m[f"tv_u_{ch}"] == pytest.approx(np.abs(np.diff(u)).sum() / 3.0, rel=1e-12)
        assert m[f"final_abs_e_{ch}"] == pytest.approx(abs(e[-1]), rel=1e-12)
        band = table[0, L.ch_col(j, L.F_BAND)]
        out = np.flatnonzero(np.abs(e) >= band)
        expect = 0.0 if out.size == 0 else (out[-1] + 1) * 1e-3
        if out.size and out[-1] == n:
            assert np.isnan(m[f"settle_time_{ch}"])
        else:
            assert m[f"settle_time_{ch}"] == pytest.approx(expect, abs=1e-12)
