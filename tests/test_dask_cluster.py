"""``--backend dask --scheduler`` against real processes on 127.0.0.1.

The cluster tests (slow tier) start a ``dask scheduler`` and two
``dask worker`` processes from this venv, run sweeps through the real
``quadsweep`` command and compare the result bit for bit with the same sweep
run locally, also after a worker was killed mid-run (tests/test_dask.py covers
the in-process LocalCluster). The refusal tests point ``--scheduler`` at a
closed port, at servers that answer garbage and at one that says nothing: one
line on stderr, exit code 2, within SCHEDULER_TIMEOUT of wall time, nothing on
disk. Every subprocess has a timeout; the cluster's process groups are killed
at the end of the module whatever happened.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

import quadsmc.results.files as result_files
from quadsmc.core import layout as L
from quadsmc.limits import SCHEDULER_TIMEOUT

BIN = Path(sys.executable).parent
DASK, QUADSWEEP = BIN / "dask", BIN / "quadsweep"
ENV = {**os.environ, "NO_COLOR": "1", "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
#: one sweep, run locally and on the cluster (one numba thread per process)
SWEEP = ("amplitude", "--seed", "3", "--chunk-size", "5", "--threads", "1", "-q")


def quadsweep(*args, cwd, timeout=300.0):
    """The real command in a subprocess: (CompletedProcess, wall seconds)."""
    t0 = time.monotonic()
    p = subprocess.run([str(QUADSWEEP), *map(str, args)], cwd=cwd, env=ENV, text=True,
                       capture_output=True, timeout=timeout)
    return p, time.monotonic() - t0


def spawn(args, log: Path, cwd: Path) -> subprocess.Popen:
    """A process in its own group (killed whole: a worker's nanny and its
    worker process), its output in ``log``."""
    with open(log, "wb") as f:
        return subprocess.Popen([str(a) for a in args], cwd=cwd, env=ENV, stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True)


def kill_group(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


def assert_same_bits(got, want):
    """Every column equal; every float64 column (each metric, each
    parameter) equal in its raw bits, NaNs and signed zeros included."""
    (df, meta), (ref, _) = got, want
    assert meta["complete"] is True and meta["n_done"] == len(ref)
    assert list(df.columns) == list(ref.columns) and len(df) == len(ref)
    assert list(df["sample_id"]) == list(range(len(ref)))       # each sample once
    floats = [c for c in ref.columns if ref[c].dtype == np.float64]
    assert set(L.METRIC_NAMES) - {"diverged", "feasible"} <= set(floats)
    for c in ref.columns:
        a, b = df[c].to_numpy(), ref[c].to_numpy()
        if c in floats:
            assert df[c].dtype == np.float64, c
            assert np.array_equal(a.view(np.int64), b.view(np.int64)), c
        else:
            assert np.array_equal(a, b), c


class Cluster:
    def __init__(self, root: Path):
        self.root, self.procs, self.workers = root, [], []
        self.address = self.client = None

    def start(self, n_workers: int):
        # dask[distributed], in the test extra, installs it beside this Python
        assert DASK.is_file(), f"{DASK}: no dask command in this environment"
        sched_file = self.root / "scheduler.json"
        sched = spawn([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                       "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                       "--scheduler-file", sched_file], self.root / "scheduler.log", self.root)
        self.procs.append(sched)
        deadline = time.monotonic() + 60
        while self.address is None:
            assert sched.poll() is None, (self.root / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler wrote no address in 60 s"
            with contextlib.suppress(OSError, ValueError, KeyError):
                self.address = json.loads(sched_file.read_text())["address"]
            time.sleep(0.2)
        for _ in range(n_workers):
            self.add_worker()
        import distributed
        self.client = distributed.Client(self.address, timeout="30s", set_as_default=False)
        self.client.wait_for_workers(n_workers, timeout=120)

    def add_worker(self, *extra) -> subprocess.Popen:
        k = len(self.procs)
        w = spawn([DASK, "worker", self.address, "--nthreads", "1", "--nworkers", "1",
                   "--no-dashboard", "--name", f"w{k}", *extra], self.root / f"worker{k}.log",
                  self.root)
        self.procs.append(w)
        self.workers.append(w)
        return w

    def n_workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def cached_digests(self) -> set:
        """The sweeps whose tasks ran on the workers (their per-worker cache)."""
        got = self.client.run(eval, "list(__import__('quadsmc.study.cluster', fromlist=['_'])"
                                    "._WORKER_CACHE)")
        return {d for digests in got.values() for d in digests}

    def stop(self):
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close(timeout=10)
        for p in reversed(self.procs):
            kill_group(p)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        c.start(n_workers=2)
        yield c
    finally:
        c.stop()


@pytest.mark.slow
def test_sweep_on_a_real_cluster_equals_the_local_run_bit_for_bit(cluster, tmp_path):
    local = tmp_path / "local.parquet"
    # locally first: it compiles (or loads) the kernels the workers then load
    p, _ = quadsweep(*SWEEP, "--n", 40, "--out", local, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "ds"
    p, _ = quadsweep(*SWEEP, "--n", 40, "--backend", "dask", "--scheduler", cluster.address,
                     "--out", out, cwd=tmp_path)
    assert (p.returncode, p.stdout, p.stderr) == (0, "", "")
    assert len(list(out.glob("part-*.parquet"))) == 8
    got = result_files.read_results(out)
    assert_same_bits(got, result_files.read_results(local))
    assert got[1]["sweep_digest"] in cluster.cached_digests()    # the workers ran it


@pytest.mark.slow
@pytest.mark.parametrize("preload, fragment", [
    ("import sys\nsys.modules['quadsmc'] = None   # import quadsmc fails\n",
     "cannot import quadsmc (ModuleNotFoundError: "),
    ("import quadsmc\nquadsmc.__version__ = '0.0.0+other'\n",
     "runs quadsmc 0.0.0+other, this is "),
], ids=["no-quadsmc", "other-version"])
def test_a_worker_without_this_quadsmc_is_refused_before_anything_is_written(
        cluster, tmp_path, preload, fragment):
    blocker = tmp_path / "preload_worker.py"
    blocker.write_text(preload)
    bad = cluster.add_worker("--preload", blocker)
    try:
        n = len(cluster.workers)
        cluster.client.wait_for_workers(n, timeout=120)
        out = tmp_path / "x.parquet"
        p, _ = quadsweep(*SWEEP, "--n", 10, "--backend", "dask", "--scheduler", cluster.address,
                         "--single-file", "--out", out, cwd=tmp_path)
        lines = p.stderr.splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert lines[0].startswith(f"error: --scheduler {cluster.address}: worker tcp://")
        assert fragment in lines[0] and "docs/cluster.md" in lines[0]
        assert sorted(x.name for x in tmp_path.iterdir()) == ["preload_worker.py"]
    finally:
        kill_group(bad)
        cluster.workers.remove(bad)
    deadline = time.monotonic() + 60
    while cluster.n_workers() > len(cluster.workers):     # the scheduler saw it go
        assert time.monotonic() < deadline
        time.sleep(0.2)


@pytest.mark.slow
def test_a_worker_killed_mid_run_leaves_the_result_complete_and_the_same(cluster, tmp_path):
    n, chunks = 200, 40
    local = tmp_path / "local.parquet"
    p, _ = quadsweep(*SWEEP, "--n", n, "--out", local, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert cluster.n_workers() == 2
    out = tmp_path / "x.parquet"
    parts = tmp_path / "x.parquet.parts"
    log = tmp_path / "dask-run.err"
    with open(log, "w") as err:
        run = subprocess.Popen([str(QUADSWEEP), *SWEEP, "--n", str(n), "--backend", "dask",
                                "--scheduler", cluster.address, "--single-file", "--out",
                                str(out)], cwd=tmp_path, env=ENV, stdout=err,
                               stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + 240
            while len(list(parts.glob("part-*.parquet"))) < 2:
                assert run.poll() is None, log.read_text()
                assert time.monotonic() < deadline, "no chunk finished in 240 s"
                time.sleep(0.05)
            victim = cluster.workers[0]
            kill_group(victim)
            cluster.workers.remove(victim)
            at_kill = len(list(parts.glob("part-*.parquet")))
            running_at_kill = run.poll() is None
            assert run.wait(timeout=300) == 0, log.read_text()
        finally:
            kill_group(run)
    assert running_at_kill and at_kill < chunks        # the kill landed mid-run
    assert log.read_text() == ""
    assert out.is_file() and not parts.exists()
    assert_same_bits(result_files.read_results(out), result_files.read_results(local))


# --------------------------------------------------------------------------
# addresses where no scheduler answers
# --------------------------------------------------------------------------
@contextlib.contextmanager
def closed_port():
    """A port bound but not listening: a connection is refused at once (and
    nothing else can take the port while the test runs)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


@contextlib.contextmanager
def tcp_server(serve):
    """A listening socket on 127.0.0.1; ``serve(conn)`` runs per connection."""
    srv = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def accept():
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            threading.Thread(target=handle, args=(conn,), daemon=True).start()

    def handle(conn):
        with conn, contextlib.suppress(OSError):
            serve(conn, stop)
    threading.Thread(target=accept, daemon=True).start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        srv.close()


def random_bytes(conn, stop):
    """Garbage without end (until the client hangs up)."""
    rng = np.random.default_rng(0)
    while not stop.is_set():
        conn.sendall(rng.bytes(1 << 16))


def silent(conn, stop):
    stop.wait(60)


@contextlib.contextmanager
def http_server():
    class Quiet(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass
    srv = ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield srv.server_address[1]
    finally:
        srv.shutdown()
        srv.server_close()


def refused(server, fragment, tmp_path):
    with server as port:
        address = f"tcp://127.0.0.1:{port}"
        p, seconds = quadsweep("amplitude", "--n", 4, "--backend", "dask", "--scheduler", address,
                               "--single-file", "--out", tmp_path / "x.parquet", cwd=tmp_path,
                               timeout=60)
    assert p.returncode == 2 and p.stdout == "", (p.stdout, p.stderr)
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr           # no traceback, no noise at exit
    assert lines[0].startswith(f"error: --scheduler {address}: ") and fragment in lines[0]
    assert seconds < SCHEDULER_TIMEOUT, seconds
    assert list(tmp_path.iterdir()) == []      # no x.parquet, no x.parquet.parts, no lock
    return seconds


# "at once": well before the deadline, which falls 8 s after the command started
def test_a_closed_port_is_refused_at_once(tmp_path):
    assert refused(closed_port(), "cannot connect (Connection refused)", tmp_path) < 7


def test_a_server_sending_garbage_is_refused_at_once(tmp_path):
    assert refused(tcp_server(random_bytes), "not a Dask scheduler (127.0.0.1:", tmp_path) < 7


@pytest.mark.slow
def test_a_silent_server_is_given_up_on_within_the_timeout(tmp_path):
    refused(tcp_server(silent), f"no Dask scheduler answered within {SCHEDULER_TIMEOUT:g} s",
            tmp_path)


@pytest.mark.slow
def test_an_http_server_is_given_up_on_within_the_timeout(tmp_path):
    # it waits for a request, so to a client that waits for a handshake it says nothing
    refused(http_server(), "accepted the connection but sent nothing", tmp_path)
