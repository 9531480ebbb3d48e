"""Sweeps end to end: sampling plans, streaming, resume, determinism, Parquet
schema and metadata, summaries against pandas, and bad input."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import ParameterError, UserError
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.scenario.specs import PARAM_NAMES
from quadsmc.study.builtin import amplitude, gains
from quadsmc.study.definition import SweepDef
from quadsmc.study.sampling import Grid, LatinHypercube, LogUniform, Normal, Uniform
from quadsmc.study.sweep import pending_chunks, run_sweep, sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"
#: the sweep files (tune.toml is a tuning definition, tested in test_tune.py)
SWEEP_FILES = sorted(p for p in SWEEPS.glob("*.toml") if p.name != "tune.toml")
runner = CliRunner()
SHORT = {"sim.horizon": 0.4}


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def small(n=40, seed=3, **kw):
    return SweepDef(name="small", n=n, seed=seed, base={**SHORT, **kw.pop("base", {})},
                    vary=(("dist.roll.amplitude", Uniform(0.0, 12.0)),
                          ("gain.*.L", LogUniform(0.5, 5.0)),
                          ("dist.alt.phase", Normal(0.0, 1.0))), **kw)


# --------------------------------------------------------------------------
# sampling plans
# --------------------------------------------------------------------------
def test_distributions_draw_what_they_say():
    rng = np.random.default_rng(1)
    u = Uniform(2.0, 3.0).draw(rng, 10000)
    assert u.min() >= 2 and u.max() <= 3 and abs(u.mean() - 2.5) < 0.02
    lu = LogUniform(0.01, 100.0).draw(rng, 10000)
    assert abs(np.log10(lu).mean()) < 0.05 and lu.min() >= 0.01
    nn = Normal(1.0, 0.5, low=0.2).draw(rng, 10000)
    assert nn.min() >= 0.2 and abs(np.median(nn) - 1.0) < 0.03
    lh = LatinHypercube(0.0, 1.0).draw(rng, 50)
    assert sorted(np.floor(lh * 50).astype(int)) == list(range(50))  # one per stratum


def test_grid_is_crossed_with_common_random_numbers():
    d = SweepDef(name="g", n=3, vary=(("dist.*.observer_frequency", Grid((0.5, 1.0))),
                                      ("dist.roll.amplitude", Uniform(0, 1)),
                                      ("control.switching", Grid((0.0, 2.0)))))
    assert d.n_total == 12
    v = d.varied_values()
    np.testing.assert_array_equal(v["dist.yaw.observer_frequency"], [0.5] * 6 + [1.0] * 6)
    np.testing.assert_array_equal(v["control.switching"], ([0.0] * 3 + [2.0] * 3) * 2)
    amp = v["dist.roll.amplitude"]
    np.testing.assert_array_equal(amp[:3], amp[3:6])  # same draws at every grid point
    assert len(set(amp[:3])) == 3


def test_tied_pattern_gives_every_channel_the_same_value():
    v = gains(n=20).varied_values()
    for ch in L.CHANNELS:
        np.testing.assert_array_equal(v[f"gain.{ch}.L"], v["gain.roll.L"])


def test_shipped_sweep_files_parse_and_match_the_builtin_studies():
    files = sorted(p.name for p in SWEEPS.glob("*.toml"))
    assert {"amplitude.toml", "gains.toml", "frequency_mismatch.toml", "paper.toml"} <= set(files)
    for p in SWEEP_FILES:
        if p.name == "wind.toml":   # its severe turbulence with the gust: past the Crazyflie's thrust
            with pytest.warns(UserWarning, match=r"wind: at its peak .* in 40 of 960 samples"):
                SweepDef.from_toml(p).validate_all()
        else:
            SweepDef.from_toml(p).validate_all()
    assert SweepDef.from_toml(SWEEPS / "amplitude.toml").digest == amplitude().digest
    assert SweepDef.from_toml(SWEEPS / "gains.toml").digest == gains().digest
    fm = SweepDef.from_toml(SWEEPS / "frequency_mismatch.toml")
    assert fm.n_total == 3900


def test_pending_chunks_cover_exactly_what_is_missing():
    assert pending_chunks(10, [], 4) == [(0, 4), (4, 8), (8, 10)]
    assert pending_chunks(10, [(0, 4), (6, 8)], 3) == [(4, 6), (8, 10)]
    assert pending_chunks(5, [(0, 5)], 2) == []


# --------------------------------------------------------------------------
# running, determinism, resume
# --------------------------------------------------------------------------
def test_sweep_api_returns_dataframe_of_every_parameter_and_metric():
    df = sweep(small(n=12))
    assert len(df) == 12 and list(df["sample_id"]) == list(range(12))
    for c in (*PARAM_NAMES, *L.METRIC_NAMES, "success"):
        assert c in df.columns
    v = small(n=12).varied_values()
    np.testing.assert_array_equal(df["gain.alt.L"], v["gain.roll.L"])


def test_same_sweep_same_metrics_whatever_chunks_and_threads(tmp_path):
    d = small(n=30)
    a = run_sweep(d, tmp_path / "a.parquet", chunk_size=30, n_threads=1)
    b = run_sweep(d, tmp_path / "b.parquet", chunk_size=7, n_threads=2)
    da, _ = result_files.read_results(a.path)
    db, _ = result_files.read_results(b.path)
    pd.testing.assert_frame_equal(da, db)
    c = sweep(d, chunk_size=4)
    pd.testing.assert_frame_equal(da, c)


def test_interrupted_sweep_keeps_finished_chunks_and_resumes_to_the_full_result(tmp_path):
    d = small(n=25)
    full = run_sweep(d, tmp_path / "full.parquet", chunk_size=5)

    def two_then_ctrl_c(chunks, compute):
        for k, (a, b) in enumerate(chunks):
            if k == 2:
                raise KeyboardInterrupt
            yield a, b, compute(a, b)

    out = tmp_path / "part.parquet"
    with pytest.raises(KeyboardInterrupt) as info:
        run_sweep(d, out, chunk_size=5, executor=two_then_ctrl_c)
    r = info.value.args[0]
    assert r.n_done == 10 and not r.complete
    partial, meta = result_files.read_results(out)
    assert len(partial) == 10 and meta["complete"] is False and meta["n_done"] == 10
    res = run_sweep(d, out, chunk_size=4, resume=True)   # another chunk size on resume
    assert res.complete
    a, _ = result_files.read_results(full.path)
    b, meta = result_files.read_results(out)
    pd.testing.assert_frame_equal(a, b)
    assert meta["complete"] is True and not (tmp_path / "part.parquet.parts").exists()


def _spawn(args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *map(str, args)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_parts(parts: Path, k: int, proc, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if parts.exists() and len(list(parts.glob("part-*.parquet"))) >= k:
            return
        if proc.poll() is not None:
            raise AssertionError(f"sweep ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("no parts appeared")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_real_process_stopped_by_signal_then_resumed(tmp_path, sig):
    out = tmp_path / "amp.parquet"
    args = ["amplitude", "--n", 400, "--chunk-size", 20, "--set", "sim.horizon=2",
            "--threads", 1, "--out", out]
    proc = _spawn(args, tmp_path)
    parts = tmp_path / "amp.parquet.parts"
    _wait_for_parts(parts, 2, proc)
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143
        df, meta = result_files.read_results(out)        # a readable file of finished chunks
        assert 0 < len(df) < 400 and meta["complete"] is False
    else:
        assert proc.returncode == -signal.SIGKILL and not out.exists()
        df, meta = result_files.read_results(parts)      # the parts directory is readable
        assert 0 < len(df) < 400
    r = invoke(*args, "--resume", "--quiet")
    assert r.exit_code == 0, r.output
    done, meta = result_files.read_results(out)
    assert meta["complete"] is True and len(done) == 400
    assert list(done["sample_id"]) == list(range(400))
    ref = sweep(amplitude(n=400, base={"sim.horizon": 2.0}), chunk_size=100)
    pd.testing.assert_frame_equal(done, ref)


# --------------------------------------------------------------------------
# Parquet schema and metadata
# --------------------------------------------------------------------------
def test_parquet_schema_units_and_recipe(tmp_path):
    d = small(n=8)
    res = run_sweep(d, tmp_path / "s.parquet", chunk_size=3)
    f = pq.ParquetFile(res.path)
    assert f.metadata.num_rows == 8 and f.metadata.num_row_groups == 3
    schema = f.schema_arrow
    assert schema.field("sample_id").type == "int64"
    assert schema.field("max_abs_e_roll").metadata[b"unit"] == b"rad"
    assert schema.field("max_abs_e_alt").metadata[b"unit"] == b"m"
    assert schema.field("max_abs_u_alt").metadata[b"unit"] == b"N"
    assert schema.field("settle_time_yaw").metadata[b"unit"] == b"s"
    assert schema.field("vehicle.mass").metadata[b"unit"] == b"kg"
    assert schema.field("success").type == "bool"
    meta = json.loads(schema.metadata[b"quadsmc"])
    for key in ("version", "numba", "numpy", "created", "dt", "horizon", "seed", "sweep"):
        assert key in meta, key
    assert meta["dt"] == 1e-3 and meta["horizon"] == 0.4 and meta["seed"] == 3
    # the file alone says how to reproduce it
    again = SweepDef.from_dict(meta["sweep"])
    assert again.digest == d.digest
    pd.testing.assert_frame_equal(result_files.read_results(res.path)[0], sweep(again))


# --------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------
def test_amplitude_command_writes_summary_and_plots(tmp_path, figures):
    out = tmp_path / "amp.parquet"
    r = invoke("amplitude", "--n", 16, "--set", "sim.horizon=0.5", "--out", out, "--plot")
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(out)
    assert len(df) == 16 and df["dist.roll.amplitude"].between(0, 10).all()
    assert "success" in r.output and str(out) in r.output
    pngs = figures.made(tmp_path, "amp-*.png")
    assert len(pngs) >= 6


def test_default_output_gets_a_fresh_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        r = invoke("amplitude", "--n", 4, "--set", "sim.horizon=0.2", "--quiet")
        assert r.exit_code == 0, r.output
    files = sorted((tmp_path / "results").glob("amplitude-*.parquet"))
    assert len(files) == 2


def test_gains_and_run_commands(tmp_path):
    """gains, and run FILE with --n."""
    r = invoke("gains", "--n", 6, "--set", "sim.horizon=0.3", "--out", tmp_path / "g.parquet")
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(tmp_path / "g.parquet")
    assert df["gain.roll.beta"].between(0.5, 8).all()
    np.testing.assert_array_equal(df["gain.yaw.L"], df["gain.roll.L"])
    # run FILE: n draws per grid point (every shipped sweep runs by name in test_catalog)
    f = SWEEPS / "frequency_mismatch.toml"
    r = invoke("run", f, "--n", 2, "--set", "sim.horizon=0.05", "--out", tmp_path / "f.parquet")
    assert r.exit_code == 0, r.output
    assert len(pd.read_parquet(tmp_path / "f.parquet")) == 2 * SweepDef.from_toml(f).n_grid


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "amp.parquet"
    run_sweep(amplitude(n=60, amax=14.0, base={"sim.horizon": 3.0}), out, chunk_size=25)
    return out


def test_summary_numbers_equal_a_pandas_computation(result_file):
    r = invoke("summarize", result_file, "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    df = pd.read_parquet(result_file)
    rate = data["rates"][0]
    assert rate["n"] == len(df) and rate["success"] == int(df["success"].sum())
    assert rate["diverged_rate"] == pytest.approx(df["diverged"].mean())
    q = {x["metric"]: x for x in data["quantiles"]}
    for m in ("rms_e_late_roll", "max_abs_u_alt", "settle_time_pitch", "sat_fraction"):
        v = df[m].dropna()
        assert q[m]["count"] == len(v)
        assert q[m]["p50"] == pytest.approx(v.quantile(0.5), rel=1e-12)
        assert q[m]["p95"] == pytest.approx(v.quantile(0.95), rel=1e-12)
        assert q[m]["max"] == pytest.approx(v.max(), rel=1e-12)


def test_summary_by_bins_equals_pandas_cut(result_file):
    r = invoke("summarize", result_file, "--by", "dist.roll.amplitude", "--bins", 4, "--json")
    data = json.loads(r.output)
    df = pd.read_parquet(result_file)
    x = df["dist.roll.amplitude"]
    edges = np.linspace(x.min(), x.max(), 5)
    cut = pd.cut(x, edges, include_lowest=True, right=False)
    cut = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 3)
    for row in data["rates"]:
        sel = df[cut == row["group"]]
        assert row["n"] == len(sel) and row["success"] == int(sel["success"].sum())
        assert row["dist.roll.amplitude.lo"] == pytest.approx(edges[row["group"]])
    assert sum(r["n"] for r in data["rates"]) == len(df)
    # terminal and CSV forms
    r = invoke("summarize", result_file, "--by", "dist.roll.amplitude", "--bins", 4)
    assert r.exit_code == 0 and "p50 rms_e_late_roll" in r.output
    r = invoke("summarize", result_file, "--csv", "rates")
    assert r.exit_code == 0 and r.output.startswith("group,n,success,success_rate,success_ci_lo")


def test_summary_groups_a_gridded_parameter_by_value(tmp_path):
    out = tmp_path / "fm.parquet"
    invoke("run", SWEEPS / "frequency_mismatch.toml", "--n", 2, "--set", "sim.horizon=0.2",
           "--out", out)
    r = invoke("summarize", out, "--by", "dist.roll.observer_frequency", "--json")
    rates = json.loads(r.output)["rates"]
    grid = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25, 1.5, 1.75, 2.0]
    # by value, and split by controller (never pooled): 3 x 13 groups of 2 draws
    assert [(x["control.kind"], x["dist.roll.observer_frequency.lo"]) for x in rates] == \
        [(k, f) for k in ("do_ntsmc", "ntsmc_no_observer", "pid") for f in grid]
    assert all(x["n"] == 2 for x in rates)


def test_plot_command_png_and_svg(result_file):
    r = invoke("plot", result_file, "--x", "dist.yaw.amplitude", "--y", "dist.alt.amplitude",
               "--svg", "--bins", 5)
    assert r.exit_code == 0, r.output
    paths = [Path(p) for p in r.output.split()]
    assert any(p.suffix == ".svg" for p in paths) and any("success" in p.name for p in paths)
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000


# --------------------------------------------------------------------------
# bad input: one line, exit 2, nothing written
# --------------------------------------------------------------------------
def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


GOOD_VARY = '[vary."dist.roll.amplitude"]\ndist = "uniform"\nlow = 0\nhigh = 1\n'


@pytest.mark.parametrize("text, fragment", [
    ('name = "x"\nn = 5\n[vary."dist.rol.amplitude"]\ndist = "uniform"\nlow = 0\nhigh = 1\n',
     "did you mean dist.roll.amplitude"),
    ('name = "x"\nn = 5\n[vary."dist.roll.amplitude"]\ndist = "uniform"\nlow = -1\nhigh = 1\n',
     "dist.roll.amplitude: low -1 breaks the parameter's rule (>= 0 and finite)"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "uniform"\nlow = 3\nhigh = 1\n',
     "uniform needs low <= high"),
    ('name = "x"\nn = 0\n' + GOOD_VARY, "n: must be a positive whole number"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "loguniform"\nlow = 0\nhigh = 1\n',
     "loguniform needs 0 < low"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "normal"\nmean = 1\nstd = -1\n',
     "normal needs std >= 0"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "normal"\nmean = 1\nstd = 1\n',
     "give it a 'low' bound"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "cauchy"\n', "dist: must be one of"),
    ('name = "x"\nn = 5\n[vary."gain.roll.L"]\ndist = "uniform"\nlow = 1\nhigh = 2\nwidth = 3\n',
     "unknown key(s) width"),
    ('name = "x"\nn = 5\ncolour = "red"\n' + GOOD_VARY, "unknown key(s) colour"),
    ('name = "x"\nn = 5\n[base]\n"gain.roll.p" = 4\n' + GOOD_VARY, "gain.roll.p: must be a positive odd integer"),
    ('name = "x"\nn = 5\n[vary."gain.roll.p"]\ndist = "grid"\nvalues = [5, 4]\n',
     "gain.roll.p: must be a positive odd integer; 1 < p/q < 2; got 4 in sample 5"),
    ('name = "x"\nn = 5\n', "[vary] must name at least one parameter"),
    ('name = "x"\nn = 5\n[vary\n', "not valid TOML"),
])
def test_bad_sweep_files(tmp_path, text, fragment):
    f = _write(tmp_path, text)
    out = tmp_path / "out.parquet"
    r = invoke("run", f, "--out", out)
    assert r.exit_code == 2, r.output
    assert fragment in r.output
    assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_bad_command_options(tmp_path):
    out = tmp_path / "o.parquet"
    for args, frag in [
        (["amplitude", "--n", 0], "--n"),
        (["amplitude", "--max", -1, "--out", out], "--max: must be a finite number > 0"),
        (["amplitude", "--set", "dist.roll.amplitud=1", "--out", out], "did you mean"),
        (["amplitude", "--n", 4, "--out", "/proc/nope/x.parquet"], "cannot"),
        (["run", tmp_path / "missing.toml"], "cannot read"),
    ]:
        r = invoke(*args)
        assert r.exit_code == 2, (args, r.output)
        assert frag in r.output, (args, r.output)
    assert list(tmp_path.iterdir()) == []


def test_existing_out_is_not_overwritten(tmp_path):
    out = tmp_path / "o.parquet"
    out.write_text("precious")
    r = invoke("amplitude", "--n", 4, "--set", "sim.horizon=0.1", "--out", out)
    assert r.exit_code == 2 and "carries no quadsmc write record" in r.output
    assert out.read_text() == "precious"
    # not ours: --overwrite does not replace it either
    r = invoke("amplitude", "--n", 4, "--set", "sim.horizon=0.1", "--out", out, "--overwrite")
    assert r.exit_code == 2 and "carries no quadsmc write record" in r.output
    assert out.read_text() == "precious"
    ours = tmp_path / "ours.parquet"
    r = invoke("amplitude", "--n", 4, "--set", "sim.horizon=0.1", "--out", ours)
    assert r.exit_code == 0
    r = invoke("amplitude", "--n", 3, "--set", "sim.horizon=0.1", "--out", ours)
    assert r.exit_code == 2 and "--overwrite" in r.output
    r = invoke("amplitude", "--n", 3, "--set", "sim.horizon=0.1", "--out", ours, "--overwrite")
    assert r.exit_code == 0 and len(pd.read_parquet(ours)) == 3


def test_summarize_and_plot_reject_files_that_are_not_ours(tmp_path):
    alien = tmp_path / "alien.parquet"
    pd.DataFrame({"a": [1, 2]}).to_parquet(alien)
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"not parquet at all")
    for cmd in ("summarize", "plot"):
        for f, frag in ((alien, "not a quadsmc result"), (junk, "not a readable Parquet"),
                        (tmp_path / "none.parquet", "no such file")):
            r = invoke(cmd, f)
            assert r.exit_code == 2 and frag in r.output, (cmd, f, r.output)
    traj = tmp_path / "sim"
    invoke("simulate", "--out", traj, "--set", "sim.horizon=0.1", "--no-plots")
    r = invoke("summarize", traj / "trajectory.parquet")
    assert r.exit_code == 2 and "not a quadsmc sweep result" in r.output
    r = invoke("summarize", alien.parent / "nope", "--by", "x")
    assert r.exit_code == 2


def test_summarize_by_unknown_column(result_file):
    r = invoke("summarize", result_file, "--by", "dist.roll.amplitud")
    assert r.exit_code == 2 and "did you mean dist.roll.amplitude" in r.output


def test_progress_bar_reports_rate_and_eta(capsys):
    from quadsmc.study.sweep import Progress
    p = Progress(100, enabled=True)
    p.update(40)
    p.close()
    err = capsys.readouterr().err
    assert "40/100 samples" in err and "samples/s" in err and "ETA" in err
    q = Progress(100, enabled=False)
    q.update(10)
    assert capsys.readouterr().err == ""


def test_python_api_definition_errors_are_user_errors():
    with pytest.raises(ParameterError):
        SweepDef(name="x", n=-1, vary=(("gain.roll.L", Uniform(1, 2)),))
    with pytest.raises(UserError):
        SweepDef.from_dict({"name": "x", "n": 2})


def test_where_filters_summaries_and_figures(tmp_path, figures):
    out = tmp_path / "sw.parquet"
    r = invoke("run", SWEEPS / "switching.toml", "--n", 3, "--set", "sim.horizon=0.3", "--out", out)
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(out)
    r = invoke("summarize", out, "--where", "control.switching=sat", "--json")
    data = json.loads(r.output)
    sel = df[df["control.switching"] == "sat"]      # modes are stored as labels
    assert data["rates"][0]["n"] == len(sel) == 3
    r = invoke("summarize", out, "--by", "control.switching")
    assert all(lab in r.output for lab in ("sign", "sat", "tanh"))
    r = invoke("plot", out, "--x", "dist.roll.amplitude", "--where", "control.switching=tanh")
    assert r.exit_code == 0 and "where-control.switching_tanh" in r.output
    assert figures.made(tmp_path, "*where-control.switching_tanh*")
    for bad, frag in ((["--where", "control.switching=bang"], "cannot read 'bang'"),
                      (["--where", "nosuch=1"], "not a column"),
                      (["--where", "control.switching"], "expected NAME=VALUE")):
        r = invoke("summarize", out, *bad)
        assert r.exit_code == 2 and frag in r.output, r.output
