"""Issue 24: every traceback a user met becomes one line, and every refusal
names the parameter (or option, or variable), its rule and the value; exit
code 2, nothing left on disk, every check before any sample runs.

One test per reported case and one per unlisted member of its class. In
process (Typer's CliRunner, the library) wherever possible; the locale, the
environment at import, signals and ``ulimit -v`` need real processes, kept short.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import quadsmc.results.compare as result_compare
from quadsmc.cli import app

runner = CliRunner()
TINY = ["--set", "sim.horizon=0.05"]


def invoke(*args, **kw):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False, **kw)


def refused(r, *fragments):
    """Exit 2, one line on stderr holding every fragment, no traceback."""
    assert r.exit_code == 2, (r.exit_code, r.output)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.output
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def cli(args, env=None, cwd=None, timeout=120, **kw):
    """``python -m quadsmc.cli ARGS`` in a real process."""
    e = dict(os.environ, MPLBACKEND="Agg", QUADSMC_COMPILE_HELPER="0")
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *map(str, args)], env=e, cwd=cwd,
                          capture_output=True, timeout=timeout, **kw)


TUNE = """name = "t"
trials = 2
[params."gain.*.L"]
low = 0.3
high = 10.0
[scenarios]
n = 2
[scenarios.base]
"sim.horizon" = 0.05
[scenarios.vary."dist.roll.amplitude"]
dist = "uniform"
low = 0
high = 1
[[objectives]]
metric = "rms_e_late_roll"
aggregate = "mean"
direction = "minimize"
"""


def tune_file(tmp_path) -> Path:
    f = tmp_path / "t.toml"
    f.write_text(TUNE)
    return f


def tiny_result(tmp_path, name="r.parquet", n=8) -> Path:
    """A small amplitude sweep result (two varied amplitudes are enough)."""
    out = tmp_path / name
    r = invoke("amplitude", "--n", n, *TINY, "--out", out, "-q")
    assert r.exit_code == 0, r.output
    return out


def proc_refused(p, *fragments):
    err = p.stderr.decode("utf-8", "replace") if isinstance(p.stderr, bytes) else p.stderr
    assert p.returncode == 2, (p.returncode, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


# ---------------------------------------------------------------------------
# 6. environment variables
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("var, value, fragment, command", [
    # checked at import, by every command
    ("NUMBA_NUM_THREADS", "0", "a whole number in 1..1024", ["params", "gain.roll.L"]),
    ("QUADSMC_NO_JIT", "false", "0 or 1", ["params", "gain.roll.L"]),   # ours: would turn it on
    # numba's own parse: when numba is first imported, by a command that runs the kernels
    ("NUMBA_OPT", "x", "one of 0, 1, 2, 3", ["simulate", "--set", "sim.horizon=0.01"]),
])
def test_a_bad_environment_variable_is_one_line_at_import(tmp_path, var, value, fragment, command):
    p = cli(command, env={var: value}, cwd=tmp_path)
    proc_refused(p, var, fragment, repr(value))
    assert list(tmp_path.iterdir()) == []


def test_environment_rules_in_process():
    from quadsmc import settings as _env
    assert _env.problem({}) is None
    assert _env.problem({"NUMBA_NUM_THREADS": "4", "QUADSMC_OPTION_LOOPS": "all"}) is None
    msg = _env.problem({"NUMBA_THREADING_LAYER_PRIORITY": "tbb omp"})
    assert msg.startswith("NUMBA_THREADING_LAYER_PRIORITY: must be") and "'tbb omp'" in msg
    assert "'-3'" in _env.problem({"NUMBA_NUM_THREADS": "-3"})
    assert "QUADSMC_COMPILE_HELPER" in _env.problem({"QUADSMC_COMPILE_HELPER": "maybe"})


def test_a_library_import_raises_a_user_error(tmp_path):
    p = subprocess.run([sys.executable, "-c", "import quadsmc"], capture_output=True, text=True,
                       env=dict(os.environ, NUMBA_NUM_THREADS="0"), cwd=tmp_path, timeout=60)
    assert p.returncode == 1 and "quadsmc.errors.UserError: NUMBA_NUM_THREADS" in p.stderr
    assert "parallel.py" not in p.stderr          # refused before numba saw it


# ---------------------------------------------------------------------------
# 7. encodings
# ---------------------------------------------------------------------------
C_LOCALE = {"LC_ALL": "C", "PYTHONUTF8": "0", "PYTHONIOENCODING": ""}


def test_a_non_ascii_out_under_the_c_locale_is_one_line(tmp_path):
    p = cli(["amplitude", "--n", "2", *TINY, "--out", "résultat.parquet"], env=C_LOCALE,
            cwd=tmp_path)
    line = proc_refused(p, "--out r\\xc3\\xa9sultat.parquet", "locale", "LC_ALL=C.UTF-8")
    assert line.isascii()
    assert list(tmp_path.iterdir()) == []


def test_an_ascii_stdout_prints_units_and_paths_as_escapes(tmp_path):
    """Unlisted member: a UTF-8 file system but an ASCII stdout (the N·m of
    the summary table, the path printed last) is not a UnicodeEncodeError."""
    p = cli(["simulate", *TINY, "--out", "résultat"], env={"PYTHONIOENCODING": "ascii"},
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert b"N\\xb7m" in p.stdout and b"Traceback" not in p.stderr
    assert (tmp_path / "résultat" / "trajectory.parquet").exists()


def test_a_utf8_definition_file_reads_under_the_c_locale(tmp_path):
    """Unlisted member: a definition file is UTF-8 whatever the locale (its
    comment's é is not 'not valid UTF-8' under LC_ALL=C)."""
    (tmp_path / "s.toml").write_text('name = "s"  # café\nn = 1\n[base]\n"sim.horizon" = 0.05\n'
                                     '[vary."dist.roll.amplitude"]\ndist = "uniform"\n'
                                     'low = 0\nhigh = 1\n', encoding="utf-8")
    p = cli(["run", "./s.toml", "--out", "s.parquet", "-q"], env=C_LOCALE, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    (tmp_path / "l.toml").write_bytes(b'name = "l"  # caf\xe9\n')
    r = invoke("run", tmp_path / "l.toml")
    refused(r, "l.toml", "not valid UTF-8")


# ---------------------------------------------------------------------------
# 1. recursion on input
# ---------------------------------------------------------------------------
DEEP = "[" * 5000 + "]" * 5000


@pytest.mark.parametrize("command, text", [
    (["run"], f'name = "deep"\nn = 1\nx = {DEEP}\n'),                 # the report: a sweep file
    (["tune"], f'name = "deep"\nparams = {DEEP}\n'),                  # a tuning file
    (["simulate", "--params"], '"gain.roll.L" = ' + "{a = " * 300 + "1" + "}" * 300 + "\n"),
])
def test_a_deeply_nested_definition_file_is_one_line(tmp_path, command, text):
    f = tmp_path / "deep.toml"
    f.write_text(text)
    r = invoke(*command, f, "--out", tmp_path / "out")
    refused(r, "deep.toml", "at most 32 levels deep")
    assert [p.name for p in tmp_path.iterdir()] == ["deep.toml"]


def test_deep_json_metadata_in_a_result_is_one_line(tmp_path):
    """Unlisted member: JSON read from a file (a result's metadata)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    f = tmp_path / "r.parquet"
    meta = '{"package": "quadsmc", "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
    pq.write_table(pa.table({"success": [True]}).replace_schema_metadata({"quadsmc": meta}), f)
    refused(invoke("summarize", f), "r.parquet", "damaged quadsmc metadata", "at most 32")
    refused(invoke("plot", f), "r.parquet")


def test_a_deeply_nested_library_value_is_one_parameter_error():
    """Unlisted member: a value handed to the library (what --set feeds) is
    named, never repr'd into a RecursionError."""
    from quadsmc import ParameterError, Scenario
    v = 1
    for _ in range(100_000):
        v = [v]
    with pytest.raises(ParameterError, match=r"gain.roll.L: expected a number, got \[\[\["):
        Scenario({"gain.roll.L": v})


# ---------------------------------------------------------------------------
# 8. every refusal names the parameter, the rule and the value
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("assignment, fragments", [
    ("sim.dt=inf", ["sim.dt: must be > 0 and finite; got inf"]),
    ("*=1", ["error: *: unknown parameter pattern", "* stands for the channel", "gain.*.L"]),
    ("=3", ["--set: expected NAME=VALUE with a parameter name", "got '=3'"]),
    ("dist.roll.frequency=0", ["dist.roll.frequency: must be > 0", "observer_frequency", "got 0"]),
    # unlisted members
    ("vehicle.mass=-inf", ["vehicle.mass: must be > 0 and finite; got -inf"]),
    ("gain.**.L=1", ["gain.**.L: unknown parameter pattern"]),
    ("gain.*.bta=1", ["gain.*.bta: unknown parameter pattern", "did you mean gain.*.beta"]),
    ("gain.roll.L", ["--set: expected NAME=VALUE", "got 'gain.roll.L'"]),
    ("gain.roll.L=" + "9" * 400, ["gain.roll.L: must be a number float64 holds", "got '999"]),
])
def test_refusals_name_parameter_rule_and_value(tmp_path, assignment, fragments):
    line = refused(invoke("simulate", "--out", tmp_path / "o", *TINY, "--set", assignment),
                   *fragments)
    assert len(line) < 300
    assert list(tmp_path.iterdir()) == []


def test_a_frequency_of_zero_runs_once_the_observer_has_its_own(tmp_path):
    r = invoke("simulate", "--out", tmp_path / "o", *TINY, "--set", "dist.roll.frequency=0",
               "--set", "dist.roll.observer_frequency=1", "-q")
    assert r.exit_code == 0, r.output


def test_the_rule_table_says_finite_and_the_frequency_exception():
    from quadsmc import SPECS
    assert SPECS["sim.dt"].rule == "> 0 and finite"
    assert "> 0 unless dist.yaw.observer_frequency is set" in SPECS["dist.yaw.frequency"].rule


# ---------------------------------------------------------------------------
# 9. nonsense accepted
# ---------------------------------------------------------------------------
def test_control_every_beyond_the_step_count_is_refused(tmp_path):
    refused(invoke("simulate", "--out", tmp_path / "o", *TINY, "--set", "control.every=100"),
            "control.every: must be at most sim.horizon / sim.dt = 50 steps", "got 100")
    from quadsmc import ParameterError, make_table
    with pytest.raises(ParameterError, match=r"control.every: .* = 10 steps.*got 11 in sample 1"):
        make_table(2, {"sim.horizon": 0.01, "control.every": [10, 11]})
    assert list(tmp_path.iterdir()) == []


def test_plot_refuses_the_same_axis_twice_and_empty_names(tmp_path):
    f = tiny_result(tmp_path)
    before = set(tmp_path.iterdir())
    refused(invoke("plot", f, "--x", "dist.roll.amplitude", "--y", "dist.roll.amplitude"),
            "--y dist.roll.amplitude: must differ from --x")
    refused(invoke("plot", f, "--metric", ""), "--metric: must name a column", "''")  # unlisted
    assert set(tmp_path.iterdir()) == before


def test_tune_refuses_a_set_of_a_tuned_parameter(tmp_path):
    t = tune_file(tmp_path)
    refused(invoke("tune", t, "--out", tmp_path / "o", "--set", "gain.roll.L=2"),
            "gain.roll.L: is tuned ([params]) and also set by --set or --params", "got 2")
    (tmp_path / "p.toml").write_text('"gain.*.L" = 3\n')           # unlisted: --params
    refused(invoke("tune", t, "--out", tmp_path / "o", "--params", tmp_path / "p.toml"),
            "gain.roll.L: is tuned", "got 3")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml", "t.toml"]


# ---------------------------------------------------------------------------
# 2. empty requests
# ---------------------------------------------------------------------------
def test_tune_zero_trials_on_a_new_study_is_an_empty_result(tmp_path):
    import pyarrow.parquet as pq
    out = tmp_path / "o"
    r = invoke("tune", tune_file(tmp_path), "--out", out, "--trials", "0", "--no-validate")
    assert r.exit_code == 0, r.output
    assert "0 complete trials (0 in all)" in r.stdout and "no complete trial yet" in r.stdout
    t = pq.read_table(out / "trials.parquet")
    assert t.num_rows == 0 and {"number", "state", "gain.*.L", "feasible"} <= set(t.column_names)


def test_an_empty_by_or_x_is_named_not_taken_for_the_default(tmp_path):
    """Unlisted members: --by '' and --x '' are refused, not read as 'not given'."""
    f = tiny_result(tmp_path)
    refused(invoke("summarize", f, "--by", ""), "--by '': not a column")
    refused(invoke("plot", f, "--x", ""), "--x: must name a column", "''")


# ---------------------------------------------------------------------------
# 3. storage errors
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("error", ["storage", "sqlite"])
def test_a_storage_failure_mid_study_is_one_line(tmp_path, monkeypatch, error):
    import sqlite3

    import optuna
    out = tmp_path / "o"
    assert invoke("tune", tune_file(tmp_path), "--out", out, "--trials", "1", "-q",
                  "--no-validate").exit_code == 0

    def full(*a, **k):
        if error == "storage":      # the report: what Optuna raises when SQLite's disk is full
            try:
                raise sqlite3.OperationalError("database or disk is full")
            except sqlite3.OperationalError as exc:
                raise optuna.exceptions.StorageInternalError("An exception is raised during "
                                                             "the commit.") from exc
        raise sqlite3.OperationalError("attempt to write a readonly database")   # unlisted
    monkeypatch.setattr(optuna.study.Study, "tell", full)
    r = invoke("tune", tune_file(tmp_path), "--out", out, "--trials", "3", "-q", "--no-validate")
    reason = "database or disk is full" if error == "storage" else "readonly database"
    refused(r, f"{out / 'study.db'}: the study storage failed", reason)


def test_a_full_disk_names_the_output_and_the_reason(tmp_path):
    """A real full file system (a 64 kB tmpfs; needs root), under simulate's writer."""
    full = tmp_path / "full"
    full.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs",
                                            str(full)], capture_output=True).returncode:
        pytest.skip("needs root to mount a small tmpfs")
    try:
        r = invoke("simulate", "--out", full / "s", "--set", "sim.horizon=0.3")
        refused(r, f"--out {full / 's'}: cannot write the trajectory (No space left on device)")
        assert list(full.iterdir()) == []
    finally:
        subprocess.run(["umount", str(full)], check=True)


# ---------------------------------------------------------------------------
# 10. refusals after writing
# ---------------------------------------------------------------------------
def test_a_refused_storage_leaves_no_lock_file(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    (d / "x.db").write_text("junk")
    r = invoke("tune", tune_file(tmp_path), "--storage", f"sqlite:///{d / 'x.db'}",
               "--out", tmp_path / "o")
    refused(r, "--storage", "x.db: cannot open", "file is not a database")
    assert sorted(p.name for p in d.iterdir()) == ["x.db"]
    assert not (tmp_path / "o").exists()


def test_a_refused_storage_leaves_the_new_directory_and_the_database_folder_as_they_were(tmp_path):
    """Unlisted member: what this run created (its --out, the database's journal
    and lock beside a storage it could not open) is removed; the rest stays."""
    elsewhere = tmp_path / "dbs"
    elsewhere.mkdir()
    (elsewhere / "study.db").mkdir()      # not a database: SQLite cannot open it
    out = tmp_path / "o"
    r = invoke("tune", tune_file(tmp_path), "--out", out,
               "--storage", f"sqlite:///{elsewhere / 'study.db'}")
    refused(r, "cannot open")
    assert [p.name for p in elsewhere.iterdir()] == ["study.db"]
    assert not out.exists() and not list(tmp_path.glob(".*quadsmc-lock"))


# ---------------------------------------------------------------------------
# 4. memory: the trace budget counts the peak; MemoryError is one line
# ---------------------------------------------------------------------------
def test_the_trace_budget_counts_the_copies_on_the_way_to_disk(tmp_path):
    """3e6 points x 38 columns is 912 MB recorded, within 1 GiB, but about
    2.2 times that on its way to Parquet: refused before anything runs."""
    from quadsmc import limits as budget
    r = invoke("simulate", "--out", tmp_path / "o", "--set", "sim.horizon=3000")
    refused(r, "sim.horizon: the trajectory would need 2.05 GB", "2.25 times that at its peak",
            "the budget is 1.07 GB", "--every 2")
    assert list(tmp_path.iterdir()) == []
    from quadsmc import ParameterError, Scenario, simulate
    with pytest.raises(ParameterError, match="sim.horizon: the trajectory"):   # the library too
        simulate(Scenario({"sim.horizon": 3000.0}))
    budget.check_run(Scenario({"sim.horizon": 3000.0}).row[None, :], [0], 1)  # bare run_table: 1 copy


_UNDER_A_LIMIT = """
import resource, sys
import quadsmc
quadsmc.simulate({"sim.horizon": 0.05})            # kernels loaded before the limit
with open("/proc/self/status") as fh:
    vm = next(int(l.split()[1]) for l in fh if l.startswith("VmSize:")) * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + 100 * 2**20, resource.RLIM_INFINITY))
sys.argv = ["quadsweep", *sys.argv[1:]]
from quadsmc.cli.base import main
main()
"""


def test_a_memory_error_under_ulimit_is_one_line(tmp_path):
    """ulimit -v (RLIMIT_AS) 100 MB above the process's size, and a 170 MB
    trajectory within the trace budget: numpy's MemoryError is one line."""
    p = subprocess.run([sys.executable, "-c", _UNDER_A_LIMIT, "simulate", "--out", "o",
                        "--set", "sim.horizon=600", "-q"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120,
                       env=dict(os.environ, QUADSMC_COMPILE_HELPER="0", MPLBACKEND="Agg"))
    proc_refused(p, "out of memory", "Unable to allocate")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------
# 5. missing columns
# ---------------------------------------------------------------------------
def without(src: Path, dst: Path, *prefixes) -> Path:
    """A copy of result ``src`` without the columns starting with ``prefixes``."""
    import pyarrow.parquet as pq
    t = pq.read_table(src)
    keep = [c for c in t.column_names if not c.startswith(prefixes)]
    pq.write_table(t.select(keep).replace_schema_metadata(t.schema.metadata), dst)
    return dst


@pytest.mark.parametrize("command, drop, fragments", [
    (["plot"], ("rms_e_late",), ["missing columns rms_e_late_roll, rms_e_late_pitch", "--metric"]),
    (["summarize", "--by", "dist.roll.amplitude"], ("rms_e_late",), ["rms_e_late_alt"]),
    (["summarize"], ("diverged",), ["missing column diverged"]),
    (["report"], ("diverged",), ["missing column diverged"]),
    (["plot"], ("success",), ["no 'success' column"]),
])
def test_a_result_missing_columns_is_one_line_naming_them(tmp_path, command, drop, fragments):
    src = tiny_result(tmp_path / "src")
    f = without(src, tmp_path / "cut.parquet", *drop)
    r = invoke(command[0], f, *command[1:])
    refused(r, str(f), *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.parquet", "src"]


def test_compare_table_names_what_it_lacks():
    import pandas as pd

    from quadsmc import UserError
    with pytest.raises(UserError, match="compare: missing columns controller, rms_e_late_roll"):
        result_compare.compare_table(pd.DataFrame({"success": [True], "diverged": [False]}))


def test_a_sweep_out_ending_in_a_slash_is_refused_not_written_as_a_file(tmp_path):
    refused(invoke("amplitude", "--n", 2, *TINY, "--out", f"{tmp_path}/newdir/"),
            f"--out {tmp_path}/newdir/: must name a Parquet file", "newdir/amplitude.parquet")
    refused(invoke("run", "paper", "--n", 2, *TINY, "--out", f"{tmp_path}/d/"),   # unlisted
            "--out", "d/: must name a Parquet file")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------
# 10. every refusal before anything is written
# ---------------------------------------------------------------------------
def test_a_figure_name_conflict_is_refused_before_the_sweep_runs(tmp_path):
    mine = tmp_path / "a-histograms.png"
    mine.write_text("my own figure")
    refused(invoke("amplitude", "--n", 2, *TINY, "--out", tmp_path / "a.parquet", "--plot"),
            "a-histograms.png: exists and carries no quadsmc write record")
    (tmp_path / "c-errors-by-controller.png").write_text("mine too")         # unlisted: compare
    refused(invoke("compare", "--n", 2, *TINY, "--out", tmp_path / "c.parquet", "--plot"),
            "c-errors-by-controller.png: exists and carries no quadsmc write record")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-histograms.png",
                                                          "c-errors-by-controller.png"]


def test_the_work_budget_is_checked_before_samples_are_drawn(tmp_path):
    """n = 1e7 at 1e7 steps each: refused from the definition alone (it took
    45 s and 740 MB of drawn and validated samples)."""
    import time
    t0 = time.perf_counter()
    refused(invoke("amplitude", "--n", 10 ** 7, "--set", "sim.horizon=10000",
                   "--out", tmp_path / "w.parquet"), "n: 10000000 samples x up to 1e+07 steps")
    from quadsmc import ParameterError
    from quadsmc.study.definition import SweepDef
    with pytest.raises(ParameterError, match="sample-steps"):              # unlisted: a grid
        SweepDef.from_dict({"name": "g", "n": 10 ** 6, "vary": {
            "sim.horizon": {"dist": "grid", "values": [1.0, 100_000.0]}}})
    assert time.perf_counter() - t0 < 10
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------
# 11. however many Ctrl-C, the --resume hint
# ---------------------------------------------------------------------------
def _spawn(args, cwd):
    import signal
    return subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *map(str, args)], cwd=cwd,
                            env=dict(os.environ, QUADSMC_COMPILE_HELPER="0", PYTHONUNBUFFERED="1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _interrupt_thrice(proc, ready, timeout=120):
    import signal
    import time
    t0 = time.time()
    while not ready():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout, "never got going"
        time.sleep(0.02)
    for _ in range(3):
        proc.send_signal(signal.SIGINT)
        time.sleep(0.005)
    return proc.communicate(timeout=timeout)


def test_three_ctrl_c_still_print_the_resume_hint(tmp_path):
    out = tmp_path / "c.parquet"
    parts = tmp_path / "c.parquet.parts"
    proc = _spawn(["amplitude", "--n", 4000, "--chunk-size", 20, "--threads", 1, "--out", out,
                   "--set", "sim.horizon=0.5"], tmp_path)
    _, err = _interrupt_thrice(proc, lambda: parts.is_dir() and any(parts.glob("part-*")))
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume --out" in err, err


def test_three_ctrl_c_in_a_tuning_still_say_how_to_continue(tmp_path):
    """Unlisted member: tune's interrupt line, however many SIGINT."""
    t = tune_file(tmp_path)
    t.write_text(TUNE.replace("trials = 2", "trials = 5000"))
    proc = _spawn(["tune", t, "--out", tmp_path / "o", "--no-validate"], tmp_path)
    _, err = _interrupt_thrice(proc, lambda: (tmp_path / "o" / "study.db").exists())
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "run the same command again to continue" in err, err
