"""Data safety (docs/data-safety.md): no input, interruption or
second process destroys a user's files, mixes two studies into one result, or
passes garbage metrics off as a result.

Real processes for concurrency, overwrite targets and the full disk; Typer's
CliRunner in-process for everything else (much faster)."""
import json
import os
import resource
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import one_line_refusal, snapshot, stop_after
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import UserError
from quadsmc.cli import app
from quadsmc.study.builtin import amplitude
from quadsmc.study.merge import merge_parts
from quadsmc.study.sweep import run_sweep, sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"
runner = CliRunner()
TINY = ["--set", "sim.horizon=0.05"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def _env():
    return dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")


def _spawn(args, cwd, **kw):
    return subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *map(str, args)], cwd=cwd,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def _wait_for_parts(parts: Path, k: int, proc, timeout=90.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if parts.is_dir() and len(list(parts.glob("part-*.parquet"))) >= k:
            return
        if proc.poll() is not None:
            raise AssertionError(f"sweep ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("no parts appeared")


# --------------------------------------------------------------------------
# 1. two processes on one output
# --------------------------------------------------------------------------
def test_second_writer_and_resume_are_refused_while_the_first_runs_in_process(tmp_path):
    """The fast tier's form of the next test: the first writer is a library
    sweep in a thread of this process, held after its first chunk until the
    two commands have been refused, then stopped part-way as Ctrl-C stops it."""
    out = tmp_path / "c.parquet"
    n = 4000
    d = amplitude(n=n, seed=0, base={"sim.horizon": 0.05})
    writing, refused, stopped = threading.Event(), threading.Event(), []

    def held(todo, compute):
        for i, (a, b) in enumerate(todo):
            if i == 2:
                writing.set()
                assert refused.wait(120)
                raise KeyboardInterrupt
            yield a, b, compute(a, b)

    def first():
        try:
            run_sweep(d, out, chunk_size=50, n_threads=1, executor=held)
        except KeyboardInterrupt as exc:
            stopped.append(exc)
    t = threading.Thread(target=first)
    t.start()
    try:
        assert writing.wait(120), "the first writer did not start"
        common = ["amplitude", "--n", n, "--chunk-size", 50, "--threads", 1, "-q", *TINY,
                  "--out", out]
        for args in ([*common, "--seed", 1, "--overwrite"], [*common, "--resume"]):
            r = invoke(*args)
            assert r.exit_code == 2, r.output
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and "another quadsmc process is writing it" in lines[0], r.stderr
            assert f"pid {os.getpid()}" in lines[0]
        assert t.is_alive(), "the first writer ended before the others were refused"
    finally:
        refused.set()
        t.join(120)
    assert stopped, "the first writer was not stopped part-way"
    df, meta = result_files.read_results(out)     # only the first study's rows, each once
    assert meta["seed"] == 0 and meta["complete"] is False and 0 < len(df) < n
    ids = df["sample_id"].to_numpy()
    assert len(set(ids)) == len(ids) and meta["n_done"] == len(ids)
    plan = d.varied_values()
    np.testing.assert_array_equal(df["dist.roll.amplitude"], plan["dist.roll.amplitude"][ids])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.parquet", "c.parquet.parts"]


@pytest.mark.slow
def test_second_writer_and_resume_are_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "c.parquet"
    n = 4000          # about 6 s of work on one thread: it outlives the two refusals
    common = ["amplitude", "--n", n, "--chunk-size", 50, "--threads", 1, "-q", "--out", out]
    first = _spawn(common, tmp_path)
    _wait_for_parts(tmp_path / "c.parquet.parts", 1, first)
    second = _spawn([*common, "--seed", 1, "--overwrite"], tmp_path)
    third = _spawn([*common, "--resume"], tmp_path)
    for proc in (second, third):
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "another quadsmc process is writing it" in lines[0], err
        assert f"pid {first.pid}" in lines[0]
    assert first.poll() is None, "the first writer ended before the others were refused"
    first.send_signal(signal.SIGTERM)            # stop it part-way ...
    first.communicate(timeout=120)
    assert first.returncode == 143
    df, meta = result_files.read_results(out)     # only the first study's rows, each once
    assert meta["seed"] == 0 and meta["complete"] is False and 0 < len(df) < n
    ids = df["sample_id"].to_numpy()
    assert len(set(ids)) == len(ids) and meta["n_done"] == len(ids)
    plan = amplitude(n=n, seed=0).varied_values()
    np.testing.assert_array_equal(df["dist.roll.amplitude"], plan["dist.roll.amplitude"][ids])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.parquet", "c.parquet.parts"]
    # (resuming it to the end is test_sweep.py's signal test)


def test_merge_takes_only_this_studys_parts_one_per_chunk(tmp_path):
    d = amplitude(n=20, seed=0, base={"sim.horizon": 0.05})
    other = amplitude(n=20, seed=1, base={"sim.horizon": 0.05})
    ref = sweep(d, chunk_size=5)

    out, alien = tmp_path / "a.parquet", tmp_path / "b.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, out, chunk_size=5, executor=stop_after(2))
    with pytest.raises(KeyboardInterrupt):
        run_sweep(other, alien, chunk_size=5, executor=stop_after(3))
    parts = tmp_path / "a.parquet.parts"
    foreign = tmp_path / "b.parquet.parts" / "part-000000010-000000015.parquet"
    (parts / foreign.name).write_bytes(foreign.read_bytes())      # another study's part
    (parts / "part-000000002-000000004.parquet").write_bytes(
        (parts / "part-000000000-000000005.parquet").read_bytes())  # an overlapping one
    theirs = {n: (parts / n).read_bytes() for n in (foreign.name, "part-000000002-000000004.parquet")}
    meta = {"sweep_digest": d.digest}
    # neither file is in the parts journal: the merge takes only the two recorded parts
    assert merge_parts(parts, tmp_path / "m.parquet", meta) == 10
    merged = pd.read_parquet(tmp_path / "m.parquet")
    assert merged["sample_id"].tolist() == list(range(10))
    # a resume must write samples 10..14, whose part name a file of someone else's holds
    with pytest.raises(UserError, match="part-000000010-000000015.parquet: a file quadsmc did not "
                                        "write has the name of a part it must write"):
        run_sweep(d, out, chunk_size=5, resume=True)
    (parts / foreign.name).rename(tmp_path / "moved-away.parquet")
    with pytest.warns(UserWarning, match="kept, because it holds 1 file"):
        res = run_sweep(d, out, chunk_size=5, resume=True)           # recomputes the rest
    assert res.complete and res.left == ["part-000000002-000000004.parquet"]
    pd.testing.assert_frame_equal(result_files.read_results(out)[0], ref)
    # the user's files are as they were; quadsmc's parts and records are gone
    assert sorted(os.listdir(parts)) == ["part-000000002-000000004.parquet"]
    assert (parts / "part-000000002-000000004.parquet").read_bytes() == \
        theirs["part-000000002-000000004.parquet"]
    assert (tmp_path / "moved-away.parquet").read_bytes() == theirs[foreign.name]


# --------------------------------------------------------------------------
# 2. --overwrite replaces only what quadsmc wrote
# --------------------------------------------------------------------------
def _targets(base: Path) -> dict:
    """One directory per kind of target, each run from its own cwd."""
    cases = {}
    for name in ("cwd", "empty", "parent", "userdir", "link", "linkfile", "devnull",
                 "fifo", "userfile", "parquetalien"):
        work = base / name / "work"
        work.mkdir(parents=True)
        cases[name] = work
    (base / "userdir" / "work" / "d").mkdir()
    (base / "userdir" / "work" / "d" / "userfile").write_text("keep")
    outside = base / "link" / "outside"
    outside.mkdir()
    (outside / "userfile").write_text("keep")
    (base / "link" / "work" / "l").symlink_to(outside)
    (base / "linkfile" / "work" / "f.parquet").symlink_to(base / "linkfile" / "target")
    (base / "linkfile" / "target").write_text("keep")
    os.mkfifo(base / "fifo" / "work" / "p")
    (base / "userfile" / "work" / "u.parquet").write_text("keep")
    pd.DataFrame({"a": [1.0]}).to_parquet(base / "parquetalien" / "work" / "x.parquet")
    outs = {"cwd": ".", "empty": "", "parent": "..", "userdir": "d", "link": "l",
            "linkfile": "f.parquet", "devnull": "/dev/null", "fifo": "p",
            "userfile": "u.parquet", "parquetalien": "x.parquet"}
    return {k: (cases[k], outs[k]) for k in cases}


def test_overwrite_refuses_every_target_quadsmc_did_not_write_in_process(tmp_path, monkeypatch):
    """The fast tier's form of the next test: the same sweep command and
    targets, each from its own working directory, in this process."""
    cases = _targets(tmp_path)
    before = snapshot(tmp_path)
    null_rdev = os.stat("/dev/null").st_rdev
    for k, (cwd, out) in cases.items():
        monkeypatch.chdir(cwd)
        r = invoke("amplitude", "--n", 3, *TINY, "--out", out, "--overwrite", "-q")
        assert r.exit_code == 2, (k, r.output)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (k, r.stderr)
    assert snapshot(tmp_path) == before
    st = os.stat("/dev/null")
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == null_rdev


@pytest.mark.slow
def test_overwrite_refuses_every_target_quadsmc_did_not_write(tmp_path):
    cases = _targets(tmp_path)
    before = snapshot(tmp_path)
    null_rdev = os.stat("/dev/null").st_rdev
    procs = {k: _spawn(["amplitude", "--n", 3, *TINY, "--out", out, "--overwrite", "-q"], cwd)
             for k, (cwd, out) in cases.items()}
    for k, proc in procs.items():
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 2, (k, err)
        assert len(err.strip().splitlines()) == 1 and err.startswith("error: "), (k, err)
    assert snapshot(tmp_path) == before
    st = os.stat("/dev/null")
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == null_rdev


@pytest.mark.parametrize("kind", ["cwd", "empty", "parent", "userdir", "link", "devnull",
                                  "fifo", "userfile"])
def test_simulate_overwrite_refusals(tmp_path, monkeypatch, kind):
    cwd, out = _targets(tmp_path)[kind]
    before = snapshot(tmp_path)
    monkeypatch.chdir(cwd)
    r = invoke("simulate", "--out", out, "--overwrite", "--no-plots", *TINY)
    one_line_refusal(r)
    assert snapshot(tmp_path) == before


def test_overwrite_replaces_what_quadsmc_wrote(tmp_path):
    sim = tmp_path / "sim"
    assert invoke("simulate", "--out", sim, "--no-plots", *TINY).exit_code == 0
    assert json.loads((sim / "_quadsmc.json").read_text())["kind"] == "trajectory"
    assert invoke("simulate", "--out", sim, "--no-plots", *TINY, "--overwrite").exit_code == 0
    (sim / "notes.txt").write_text("mine")        # a user's file inside: no longer ours alone
    one_line_refusal(invoke("simulate", "--out", sim, "--no-plots", *TINY, "--overwrite"),
                     "'notes.txt', which quadsmc did not write")
    assert (sim / "notes.txt").read_text() == "mine"
    ds = tmp_path / "ds"
    r = invoke("amplitude", "--n", 3, *TINY, "--out", ds, "--backend", "dask", "--workers", 1,
               "-q", "--overwrite")
    assert r.exit_code == 0, r.output
    f = tmp_path / "one.parquet"
    assert invoke("amplitude", "--n", 3, *TINY, "--out", f, "-q").exit_code == 0
    assert invoke("simulate", "--out", f, "--no-plots", *TINY, "--overwrite").exit_code == 0
    assert (f / "trajectory.parquet").exists()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())   # no lock, no temp


# --------------------------------------------------------------------------
# 3. a name both fixed and varied
# --------------------------------------------------------------------------
@pytest.mark.parametrize("args, name", [
    (["amplitude", "--set", "dist.roll.amplitude=3"], "dist.roll.amplitude"),
    (["compare", "--set", "control.kind=pid"], "control.kind"),
    (["gains", "--set", "gain.*.beta=3"], "gain.roll.beta"),
    (["run", SWEEPS / "frequency_mismatch.toml", "--set", "dist.*.observer_frequency=1"],
     "dist.roll.observer_frequency"),
])
def test_fixed_and_varied_is_an_error_naming_the_parameter(tmp_path, args, name):
    r = invoke(*args, "--n", 2, "--out", tmp_path / "o.parquet")
    one_line_refusal(r, f"{name}: is both fixed")
    assert list(tmp_path.iterdir()) == []


def test_fixed_and_varied_in_one_sweep_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "x"\nn = 2\n[base]\n"gain.roll.L" = 3\n'
                 '[vary."gain.*.L"]\ndist = "uniform"\nlow = 1\nhigh = 2\n')
    one_line_refusal(invoke("run", f, "--out", tmp_path / "o.parquet"), "gain.roll.L: is both")
    assert [p.name for p in tmp_path.iterdir()] == ["s.toml"]


# --------------------------------------------------------------------------
# 4. budgets: derived quantities checked before anything runs
# --------------------------------------------------------------------------
@pytest.mark.parametrize("args, fragment", [
    (["simulate", "--set", "sim.horizon=1e308"], "sim.horizon"),
    (["simulate", "--set", "sim.dt=1e-300"], "step budget"),
    (["simulate", "--set", "sim.horizon=1e-300"], "step budget"),
    (["simulate", "--set", "sim.dt=1e-9"], "step budget"),
    # 1e8 + 1 points of every trace signal, 8 bytes each, 2.25 times at the peak
    (["simulate", "--set", "sim.horizon=100000"],
     f"the trajectory would need {(1e8 + 1) * __import__('quadsmc').core.layout.N_TRACE * 8 * 2.25 / 1e9:.3g} GB"),
    (["amplitude", "--n", 10 ** 10], "budget is 1e+07 samples"),
    (["amplitude", "--n", 2, "--set", "sim.horizon=1e308"], "sim.horizon"),
    (["amplitude", "--n", 2, "--set", "sim.horizon=1e29"], "step budget"),
    (["amplitude", "--n", 2, "--set", "sim.dt=5e-324"], "step budget"),
    (["amplitude", "--n", 200_000, "--set", "sim.horizon=100000"], "sample-steps"),
    (["amplitude", "--n", 2, "--threads", 0], "--threads"),
    (["amplitude", "--n", 2, "--chunk-size", -3], "--chunk-size"),
    (["amplitude", "--n", 2, "--chunk-size", 10 ** 9], "--chunk-size"),
    (["amplitude", "--n", 2, "--backend", "dask", "--workers", 0], "--workers"),
    (["amplitude", "--n", 2, "--backend", "dask", "--scheduler", "notaurl"], "not a scheduler"),
    (["simulate", "--every", 0], "--every"),
])
def test_budget_refusals_write_nothing(tmp_path, args, fragment):
    out = tmp_path / "new" / "deeper" / ("o.parquet" if args[0] != "simulate" else "o")
    one_line_refusal(invoke(*args, "--out", out), fragment)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("body, fragment", [
    ('n = 36893488147419103232\n' + '[vary."gain.roll.L"]\ndist = "uniform"\nlow = 1\nhigh = 2\n',
     "samples"),
    ('n = 1\n' + "".join(f'[vary."gain.{c}.L"]\ndist = "grid"\nlow = 1\nhigh = 2\nnum = 10000\n'
                         for c in ("roll", "pitch", "yaw", "alt")), "samples"),
    ('n = 1\n[vary."gain.roll.L"]\ndist = "grid"\nlow = 1\nhigh = 2\nnum = 100000000000\n',
     "grid points"),
    ('n = 2\nseed = 36893488147419103232\n[vary."gain.roll.L"]\ndist = "uniform"\nlow = 1\n'
     'high = 2\n', "seed"),
])
def test_sweep_file_sizes_are_budgeted(tmp_path, body, fragment):
    f = tmp_path / "s.toml"
    f.write_text('name = "x"\n' + body)
    t0 = time.time()
    one_line_refusal(invoke("run", f, "--out", tmp_path / "o.parquet"), fragment)
    assert time.time() - t0 < 5
    assert [p.name for p in tmp_path.iterdir()] == ["s.toml"]


def test_plot_and_summarize_bins_are_budgeted(result):
    for cmd in ("plot", "summarize"):
        args = [cmd, result, "--bins", 100_000_000] + (["--by", "dist.roll.amplitude"]
                                                       if cmd == "summarize" else [])
        one_line_refusal(invoke(*args), "--bins")


# --------------------------------------------------------------------------
# crashes and hangs → one line
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "cmp.parquet"
    r = invoke("compare", "--n", 3, *TINY, "--out", out, "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    return out


def test_string_columns_in_summarize_and_plot(result, figures):
    r = invoke("summarize", result, "--by", "controller", "--json")
    assert r.exit_code == 0, r.output
    rates = json.loads(r.output)["rates"]
    assert [x["controller"] for x in rates] == ["do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid"]
    assert all(x["n"] == 3 for x in rates)
    r = invoke("summarize", result, "--by", "controller")
    assert r.exit_code == 0 and "linear_smc" in r.output
    one_line_refusal(invoke("summarize", result, "-m", "controller"), "--metric controller")
    r = invoke("plot", result, "--x", "controller")              # one cell per label
    assert r.exit_code == 0, r.output
    assert any("vs-controller" in line for line in r.output.split())
    assert figures.made(result.parent, "*vs-controller*")
    r = invoke("plot", result, "--x", "dist.roll.amplitude", "--y", "controller", "--bins", 3,
               "--overwrite")                 # the drivers figure is the first plot's
    assert r.exit_code == 0, r.output
    one_line_refusal(invoke("plot", result, "--x", "dist.roll.amplitude", "-m", "controller"),
                     "--metric controller")


def test_click_usage_errors_are_one_line():
    for args in (["amplitude", "--n", "abc"], ["amplitude", "--bogus"], ["amplitud"],
                 ["summarize"], ["plot", "x.parquet", "--bins", "0"]):
        r = runner.invoke(app, args)
        one_line_refusal(r)


def test_damaged_results_are_one_line_and_resume_recomputes(tmp_path):
    d = amplitude(n=12, seed=4, base={"sim.horizon": 0.05})
    good = tmp_path / "good.parquet"
    run_sweep(d, good, chunk_size=4)
    ref = result_files.read_results(good)[0]
    (tmp_path / "empty.parquet.parts").mkdir()
    trunc = tmp_path / "trunc.parquet"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    corrupt = tmp_path / "corrupt.parquet"
    data = bytearray(good.read_bytes())
    data[200:1200] = b"\xff" * 1000
    corrupt.write_bytes(bytes(data))
    (tmp_path / "zero.parquet").write_bytes(b"")
    os.mkfifo(tmp_path / "fifo.parquet")
    for f in ("empty.parquet.parts", "trunc.parquet", "corrupt.parquet", "zero.parquet",
              "fifo.parquet"):
        for cmd in ("summarize", "plot"):
            one_line_refusal(invoke(cmd, tmp_path / f))
    os.mkfifo(tmp_path / "fifo.toml")
    one_line_refusal(invoke("run", tmp_path / "fifo.toml"), "FIFO")
    # a zero-byte and a corrupt part in an interrupted sweep: said, then recomputed
    out = tmp_path / "part.parquet"

    def stop(todo, compute):
        for i, (a, b) in enumerate(todo):
            if i == 2:
                raise KeyboardInterrupt
            yield a, b, compute(a, b)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, out, chunk_size=4, executor=stop)
    parts = tmp_path / "part.parquet.parts"
    (parts / "part-000000000-000000004.parquet").write_bytes(b"")
    (parts / "part-000000004-000000008.parquet").write_bytes(b"PAR1 not really")
    one_line_refusal(invoke("summarize", parts), "changed since quadsmc wrote it")
    # files a user made with names like quadsmc's old temporary files are the user's
    lookalike = [tmp_path / ".part.parquet.tmp-999999", parts / ".part-000000000-000000004.parquet.tmp-1"]
    for s in lookalike:
        s.write_bytes(b"half")
    r = invoke("amplitude", "--n", 12, "--seed", 4, *TINY, "--chunk-size", 4, "--out", out,
               "--resume", "-q")
    assert r.exit_code == 0, r.output
    pd.testing.assert_frame_equal(result_files.read_results(out)[0], ref)
    assert all(s.read_bytes() == b"half" for s in lookalike)
    # the two damaged parts were set aside, never deleted, and the directory kept for them
    assert "kept, because it holds 3 file(s)" in r.stderr
    assert sorted(os.listdir(parts)) == [".part-000000000-000000004.parquet.tmp-1",
                                         "part-000000000-000000004.parquet.damaged",
                                         "part-000000004-000000008.parquet.damaged"]
    assert (parts / "part-000000004-000000008.parquet.damaged").read_bytes() == b"PAR1 not really"


def _free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_scheduler_errors_fail_fast_and_leave_nothing(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import quadsmc.study.cluster as db
    monkeypatch.setattr(db, "SCHEDULER_TIMEOUT", 2.0)

    class Quiet(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass
    http = ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=http.serve_forever, daemon=True).start()
    try:
        for addr, frag in ((f"tcp://127.0.0.1:{_free_port()}", "cannot connect"),
                           (f"tcp://127.0.0.1:{http.server_address[1]}", "within 2 s"),
                           ("http://127.0.0.1:80", "not a scheduler address"),
                           ("tcp://127.0.0.1:99999", "not a scheduler address")):
            out = tmp_path / "ds"
            t0 = time.time()
            r = invoke("amplitude", "--n", 2, *TINY, "--backend", "dask", "--scheduler", addr,
                       "--out", out)
            assert time.time() - t0 < 2.0 + 5
            one_line_refusal(r, frag)
            assert list(tmp_path.iterdir()) == []      # no _quadsmc.json, no lock
    finally:
        http.shutdown()


# --------------------------------------------------------------------------
# a full disk (a file-size limit) mid-sweep
# --------------------------------------------------------------------------
@pytest.mark.slow
def test_file_size_limit_mid_sweep_keeps_finished_parts_for_resume(tmp_path):
    out = tmp_path / "e.parquet"
    args = ["amplitude", "--n", 80, "--chunk-size", 10, "--threads", 1, *TINY, "--out", out, "-q"]

    def limit():
        # a part of 10 samples is about 151 kB, the merged 80 about 628 kB
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))
    proc = _spawn(args, tmp_path, preexec_fn=limit)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "File too large" in lines[0] and "--resume" in lines[0], err
    parts = tmp_path / "e.parquet.parts"
    kept = sorted(parts.glob("part-*.parquet"))
    assert kept and not out.exists()
    assert not list(tmp_path.glob(".*tmp*")) and not list(parts.glob(".*tmp*"))
    r = invoke(*args, "--resume")
    assert r.exit_code == 0, r.output
    df, meta = result_files.read_results(out)
    assert meta["complete"] and list(df["sample_id"]) == list(range(80))
    pd.testing.assert_frame_equal(df, sweep(amplitude(n=80, base={"sim.horizon": 0.05}),
                                            chunk_size=40))


@pytest.mark.slow
def test_full_disk_mid_sweep_keeps_finished_parts_for_resume(tmp_path):
    """A real ENOSPC: a 1 MB tmpfs (we run as root in CI; skipped elsewhere)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        out = disk / "e.parquet"
        args = ["amplitude", "--n", 400, "--chunk-size", 10, "--threads", 1, *TINY, "--out", out,
                "-q"]
        proc = _spawn(args, tmp_path)
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "No space left on device" in lines[0], err
        assert "--resume" in lines[0]
        parts = disk / "e.parquet.parts"
        kept = sorted(parts.glob("part-*.parquet"))
        assert 0 < len(kept) < 40
        assert not list(disk.glob(".*")) and not list(parts.glob(".*tmp*"))
        subprocess.run(["mount", "-o", "remount,size=32m", str(disk)], check=True)
        r = invoke(*args, "--resume")
        assert r.exit_code == 0, r.output
        df, meta = result_files.read_results(out)
        assert meta["complete"] and list(df["sample_id"]) == list(range(400))
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_figures_and_tables_beside_a_result_replace_only_our_own(tmp_path, figures):
    """(Built, not rendered, no figure file exists for --overwrite to replace:
    the rendered run, in the slow tier, checks that our own are replaced.)"""
    out = tmp_path / "amp.parquet"
    args = ["amplitude", "--n", 3, *TINY, "--out", out, "--plot", "-q"]
    assert invoke(*args).exit_code == 0
    assert figures.made(tmp_path, "amp-histograms.png")
    r = invoke(*args, "--overwrite")               # our own figures: replaced
    assert r.exit_code == 0, r.output
    (tmp_path / "amp-histograms.png").write_bytes(b"the user's picture")
    one_line_refusal(invoke("plot", out), "amp-histograms.png: exists and carries no quadsmc write record")
    assert (tmp_path / "amp-histograms.png").read_bytes() == b"the user's picture"
    cmp = tmp_path / "c.parquet"
    (tmp_path / "c-compare.csv").write_text("my,own,table\n")
    one_line_refusal(invoke("compare", "--n", 1, *TINY, "--out", cmp, "-q", "--no-plots"),
                     "c-compare.csv: exists and is not the comparison table quadsmc made")
    assert (tmp_path / "c-compare.csv").read_text() == "my,own,table\n"
    assert not cmp.exists()                        # refused before anything ran
    (tmp_path / "c-compare.csv").unlink()
    for _ in range(2):                             # our own table: replaced
        r = invoke("compare", "--n", 1, *TINY, "--out", cmp, "-q", "--no-plots", "--overwrite")
        assert r.exit_code == 0, r.output
