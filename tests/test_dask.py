"""The Dask backend on a real LocalCluster of worker processes (no mocks;
the slow tier), and on a cluster of threads in this process (the fast tier)."""
import os
import signal
import sys

import distributed
import pandas as pd
import pytest
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import UserError
from quadsmc.cli import app
from quadsmc.study.builtin import amplitude
from quadsmc.study.cluster import DaskExecutor
from quadsmc.study.sweep import run_sweep, sweep

runner = CliRunner()


def defn(n=120):
    return amplitude(n=n, seed=5, base={"sim.horizon": 3.0})


@pytest.fixture(scope="module")
def local_result():
    return sweep(defn(), chunk_size=50)


def test_a_cluster_in_this_process_equals_the_local_backend_bit_for_bit(tmp_path):
    """The fast tier's form of the next test: a scheduler and a worker of
    threads in this process, reached through --scheduler as any cluster is,
    with a shorter horizon; the same checks."""
    distributed = pytest.importorskip("distributed")
    d = amplitude(n=40, seed=5, base={"sim.horizon": 0.3})
    local = sweep(d, chunk_size=20)
    out, one = tmp_path / "ds", tmp_path / "one.parquet"
    common = ["amplitude", "--n", "40", "--seed", "5", "--set", "sim.horizon=0.3",
              "--backend", "dask", "--quiet"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster):
        # the client above is this thread's default client: the executor's
        # as_completed takes its event loop from it, and the executor's own
        # client, made in a helper thread, is not one (without it --scheduler
        # fails with "No clients found")
        at = ["--scheduler", cluster.scheduler_address]
        r = runner.invoke(app, [*common, *at, "--chunk-size", "10", "--out", str(out)],
                          catch_exceptions=False)
        assert r.exit_code == 0, r.output
        r1 = runner.invoke(app, [*common, *at, "--chunk-size", "20", "--single-file",
                                 "--out", str(one)], catch_exceptions=False)
        assert r1.exit_code == 0 and one.is_file(), r1.output
    assert out.is_dir() and len(list(out.glob("part-*.parquet"))) == 4
    df, meta = result_files.read_results(out)
    assert meta["complete"] is True
    pd.testing.assert_frame_equal(df, local)
    r = runner.invoke(app, ["summarize", str(out), "--json"], catch_exceptions=False)
    assert r.exit_code == 0 and '"n": 40' in r.output
    pd.testing.assert_frame_equal(result_files.read_results(one)[0], local)


@pytest.mark.slow
def test_local_cluster_equals_local_backend_bit_for_bit(tmp_path, local_result):
    out = tmp_path / "ds"
    r = runner.invoke(app, ["amplitude", "--n", "120", "--seed", "5", "--set", "sim.horizon=3",
                            "--backend", "dask", "--workers", "2", "--chunk-size", "20",
                            "--out", str(out), "--quiet"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert out.is_dir() and len(list(out.glob("part-*.parquet"))) == 6
    df, meta = result_files.read_results(out)
    assert meta["complete"] is True
    pd.testing.assert_frame_equal(df, local_result)
    # summarize reads the dataset directory like a file
    r = runner.invoke(app, ["summarize", str(out), "--json"], catch_exceptions=False)
    assert r.exit_code == 0 and '"n": 120' in r.output
    # and --single-file gives one Parquet file with the same rows
    one = tmp_path / "one.parquet"
    r = runner.invoke(app, ["amplitude", "--n", "120", "--seed", "5", "--set", "sim.horizon=3",
                            "--backend", "dask", "--workers", "2", "--chunk-size", "40",
                            "--single-file", "--out", str(one), "--quiet"],
                      catch_exceptions=False)
    assert r.exit_code == 0 and one.is_file()
    pd.testing.assert_frame_equal(result_files.read_results(one)[0], local_result)


@pytest.mark.slow
def test_worker_killed_mid_sweep_costs_only_its_chunks(tmp_path):
    d = amplitude(n=160, seed=9, base={"sim.horizon": 20.0})
    ex = DaskExecutor(d, workers=2)
    killed = []

    def killing(todo, compute):
        for k, item in enumerate(ex(todo, compute)):
            if k == 0:
                # a library sweep does not make its client the process's default
                with pytest.raises(ValueError, match="No clients found"):
                    distributed.default_client()
                pid = sorted(ex.worker_pids().values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            yield item

    out = tmp_path / "ds"
    res = run_sweep(d, out, chunk_size=10, executor=killing, single_file=False)
    assert killed and res.complete
    df, _ = result_files.read_results(out)
    assert list(df["sample_id"]) == list(range(160))       # each sample exactly once
    ref = sweep(d, chunk_size=80)
    pd.testing.assert_frame_equal(df, ref)


@pytest.mark.slow
def test_resume_after_the_client_stopped_part_way(tmp_path, local_result):
    d = defn()
    out = tmp_path / "ds"
    ex = DaskExecutor(d, workers=2)

    def stop_after_two(todo, compute):
        for k, item in enumerate(ex(todo, compute)):
            if k == 2:
                raise KeyboardInterrupt     # the client goes away; the generator closes it
            yield item

    with pytest.raises(KeyboardInterrupt) as info:
        run_sweep(d, out, chunk_size=20, executor=stop_after_two, single_file=False)
    assert info.value.args[0].n_done == 40
    partial, meta = result_files.read_results(out)
    assert len(partial) == 40 and meta["complete"] is False
    res = run_sweep(d, out, chunk_size=20, resume=True, single_file=False,
                    executor=DaskExecutor(d, workers=2))
    assert res.complete
    df, meta = result_files.read_results(out)
    assert meta["complete"] is True
    pd.testing.assert_frame_equal(df, local_result)


def test_without_dask_the_message_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(UserError, match=r"pip install 'quadsmc\[dask\]'"):
        DaskExecutor(defn())
    r = runner.invoke(app, ["amplitude", "--n", "4", "--backend", "dask"])
    assert r.exit_code == 2 and "quadsmc[dask]" in r.output


def test_backend_option_errors():
    for args, frag in [(["--backend", "spark"], "'spark' is not one of 'local', 'dask'"),
                       (["--workers", "2"], "go with --backend dask"),
                       (["--backend", "dask", "--workers", "2", "--scheduler", "tcp://x:1"],
                        "give one")]:
        r = runner.invoke(app, ["amplitude", "--n", "4", *args])
        assert r.exit_code == 2 and frag in r.output, (args, r.output)
