"""The conventions every quadsweep command keeps (docs/cli.md): word
placeholders, an example in each help, one spelling and default for --plot,
-q quiet, --json that matches the table, a fixed --backend choice, shell
completion, exit codes, and plain text unless on a terminal."""
import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc.cli.base import EXAMPLES, _fmt, app
from quadsmc.cli.tables import _fmt_pct
from quadsmc.core import layout as L

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
TINY = ["--set", "sim.horizon=0.05"]
CLICK = typer.main.get_command(app)
COMMANDS = sorted(CLICK.commands)
DRAWING = {"simulate", "amplitude", "gains", "run", "compare"}
SUMMARY = {"simulate", "amplitude", "gains", "run", "compare", "summarize", "params", "warmup"}
ANSI = re.compile(r"\x1b\[")
COLOUR = re.compile(r"\x1b\[[0-9;]*(3[0-7]|9[0-7]|38;[25])[;m]")


def invoke(*args, **kw):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False, **kw)


def _options(name):
    return [p for p in CLICK.commands[name].params if p.param_type_name == "option"]


# --------------------------------------------------------------------------
# help text
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", COMMANDS)
def test_help_uses_words_and_shows_an_example(name):
    r = invoke(name, "--help")
    assert r.exit_code == 0
    text = r.output
    for python_type in ("<int", "<float", "<str", "<path", "<bool", "list[", "INTEGER", "FLOAT",
                        "TEXT", "RANGE", "{file", "{FILE", "<enum"):
        assert python_type not in text, (name, python_type)
    assert re.search(r"Example:\n +" + re.escape(EXAMPLES[name]) + "\n", text), name
    assert EXAMPLES[name].startswith("quadsweep " + name) or name == "warmup"
    for p in _options(name):
        if p.is_flag or p.hidden:
            continue
        word = p.metavar or ""
        assert re.fullmatch(r"[A-Z][A-Z_,=]*|\{[a-z|_]+\}", word), (name, p.opts, word)


def test_a_refusal_names_each_parameter_as_its_help_does():
    """The label a refusal of a parameter's value uses (read from the
    command's own declarations) is the one Click shows: an option's first
    flag, an argument's word."""
    from quadsmc.cli.base import _labels
    for info in app.registered_commands:
        labels = _labels(info.callback)
        for p in CLICK.commands[info.name].params:
            want = p.opts[0] if p.param_type_name == "option" else (p.metavar or p.name.upper())
            assert labels[p.name] == want, (info.name, p.name)


def test_main_help_states_the_exit_codes_and_completion():
    text = invoke("--help").output
    flat = " ".join(text.split())
    for code in ("0 done", "1 internal error", "2 usage or input error", "130", "143"):
        assert code in flat
    assert "--install-completion" in text and "--show-completion" in text


def test_run_set_says_it_overrides_the_files_base():
    help_ = " ".join(invoke("run", "--help").output.split())
    assert "file's [base]" in help_ and "paper scenario (repeatable)" not in help_


def test_completion_script_and_completions():
    r = invoke("--show-completion", "bash")
    assert r.exit_code == 0 and "_QUADSWEEP_COMPLETE=complete_bash" in r.output
    env = {"_QUADSWEEP_COMPLETE": "complete_bash", "COMP_WORDS": "quadsweep amplitude --backend ",
           "COMP_CWORD": "3"}
    r = runner.invoke(app, [], env=env, prog_name="quadsweep")
    assert r.output.split() == ["local", "dask"]
    env.update(COMP_WORDS="quadsweep war", COMP_CWORD="1")
    assert runner.invoke(app, [], env=env, prog_name="quadsweep").output.split() == ["warmup"]


# --------------------------------------------------------------------------
# one spelling per option
# --------------------------------------------------------------------------
def test_plot_is_one_spelling_with_one_default():
    drawing = {n for n in COMMANDS if any(p.name == "plot" for p in _options(n))}
    assert drawing == DRAWING
    for n in drawing:
        p = next(p for p in _options(n) if p.name == "plot")
        assert p.opts == ["--plot"] and p.secondary_opts == ["--no-plot"], n
        assert p.default is False, n
        alias = next(p for p in _options(n) if p.name == "plots")   # the old spelling, hidden
        assert alias.hidden and alias.opts == ["--plots"]


def test_quiet_and_json_exist_where_promised():
    for n in COMMANDS:
        names = {p.name: p for p in _options(n)}
        if n in SUMMARY:
            assert "as_json" in names and names["as_json"].opts == ["--json"], n
        if "quiet" in names:
            assert sorted(names["quiet"].opts) == ["--quiet", "-q"], n
    for n in DRAWING | {"plot", "tune", "warmup"}:
        assert any(p.name == "quiet" for p in _options(n)), n


def test_backend_is_a_fixed_choice():
    r = invoke("amplitude", "--n", 1, "--backend", "spark")
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--backend" in lines[0] and "local" in lines[0]
    assert "dask" in lines[0] and "Traceback" not in r.output and "Value error" not in lines[0]
    assert "--backend {local|dask}" in invoke("gains", "--help").output


# --------------------------------------------------------------------------
# -q and --json
# --------------------------------------------------------------------------
def test_quiet_prints_nothing_on_success(tmp_path, figures):
    cases = [["amplitude", "--n", 3, *TINY, "--out", tmp_path / "a.parquet"],
             ["simulate", *TINY, "--out", tmp_path / "sim"],
             ["compare", "--n", 1, *TINY, "--out", tmp_path / "c.parquet"],
             ["warmup"]]
    for args in cases:
        r = invoke(*args, "-q")
        assert r.exit_code == 0, (args, r.output)
        assert r.output == "", (args, r.output)
    r = invoke("plot", tmp_path / "a.parquet", "-q")
    assert r.exit_code == 0 and r.output == ""
    assert figures.made(tmp_path, "a-*.png")


def test_quiet_still_reports_errors(tmp_path):
    r = invoke("amplitude", "--n", 3, "--set", "sim.dt=0", "-q", "--out", tmp_path / "x.parquet")
    assert r.exit_code == 2 and r.stderr.startswith("error: sim.dt")
    assert list(tmp_path.iterdir()) == []


def test_sweep_json_matches_the_table(tmp_path):
    out = tmp_path / "a.parquet"
    r = invoke("amplitude", "--n", 6, *TINY, "--out", out, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["study"] == "amplitude" and doc["file"] == str(out) and doc["n_samples"] == 6
    assert doc["samples_per_s"] > 0 and doc["figures"] == []
    table = invoke("amplitude", "--n", 6, *TINY, "--out", out, "--overwrite")
    assert table.exit_code == 0
    lines = table.stdout.splitlines()
    rate = doc["rates"][0]
    ci = f"[{100 * rate['success_ci_lo']:.1f}, {100 * rate['success_ci_hi']:.1f}]"
    assert (f"success {_fmt_pct(rate['success_rate'])} {ci} ({rate['success']} of {rate['n']}"
            in lines[1])
    assert lines[2].startswith("success & infeasible: " + str(int(rate["success_infeasible"])))
    # what ended the diverged samples and how many hit a rotor limit: the JSON's counts
    outcome = [x for x in lines[3:] if x.startswith(("diverged by:", "rotor-speed limit hit:"))]
    assert f"rotor-speed limit hit: {rate['saturated']} of {rate['n']} samples" in outcome[-1]
    assert any(x.startswith("diverged by:") for x in outcome) == (rate["diverged_rate"] > 0)
    rows = {line.split()[0]: line.split() for line in lines[3:] if line not in outcome}
    assert len(doc["quantiles"]) == len(rows) - 1                 # and the header row
    for q in doc["quantiles"]:
        cells = rows[q["metric"]]
        assert cells[1] == q["unit"] and int(cells[2]) == q["count"]
        nums = [_fmt(float("nan") if q[k] is None else q[k]) for k in ("p5", "p50", "p95", "max")]
        assert cells[3:] == nums, q["metric"]
    for cmd in (["gains", "--n", 2, *TINY], ["run", ROOT / "sweeps" / "amplitude.toml", "--n", 2,
                                              *TINY]):
        r = invoke(*cmd, "--out", tmp_path / f"{cmd[0]}.parquet", "--json")
        assert r.exit_code == 0, r.output
        d = json.loads(r.stdout)
        assert set(d) == set(doc) and d["n_samples"] >= 2


def test_simulate_json_matches_the_table(tmp_path):
    r = invoke("simulate", "--set", "sim.horizon=1", "--out", tmp_path / "a", "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["status"] == "finished" and doc["t_diverged"] is None
    t = invoke("simulate", "--set", "sim.horizon=1", "--out", tmp_path / "b")
    lines = {line.split()[0]: line for line in t.stdout.splitlines()[2:-1]}
    assert [c["channel"] for c in doc["channels"]] == list(L.CHANNELS)
    for c in doc["channels"]:
        for k in ("final_abs_e", "settle_time", "max_abs_u", "rms_dtilde_late"):
            v = float("nan") if c[k] is None else c[k]
            assert _fmt(v, c["units"][k]) in lines[c["channel"]], (c["channel"], k)


def test_compare_json_matches_the_table_and_the_csv(tmp_path):
    out = tmp_path / "c.parquet"
    r = invoke("compare", "--n", 2, *TINY, "--out", out, "--json", "--controllers", "do_ntsmc,pid")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert [c["controller"] for c in doc["controllers"]] == ["do_ntsmc", "pid"]
    import pandas as pd
    csv = pd.read_csv(doc["table"])
    assert list(csv["controller"]) == ["do_ntsmc", "pid"]
    assert csv["rms_e_angles_p50"].tolist() == pytest.approx(
        [c["rms_e_angles_p50"] for c in doc["controllers"]])
    t = invoke("compare", "--n", 2, *TINY, "--out", out, "--overwrite", "--controllers",
               "do_ntsmc,pid")
    for c in doc["controllers"]:
        line = next(x for x in t.stdout.splitlines() if x.startswith(c["controller"] + " "))
        assert _fmt(c["rms_e_angles_p50"]) in line.split() and _fmt_pct(c["success_rate"]) in line


# --------------------------------------------------------------------------
# plain text unless a terminal; NO_COLOR
# --------------------------------------------------------------------------
def test_output_not_on_a_terminal_has_no_escape_codes_in_process(tmp_path):
    """The fast tier's form of the next test: the command in this process,
    its output captured (not a terminal), TERM saying the terminal has colour."""
    r = invoke("amplitude", "--n", 3, *TINY, "--out", tmp_path / "a.parquet",
               env={"TERM": "xterm-256color", "NO_COLOR": None, "FORCE_COLOR": None})
    assert r.exit_code == 0, r.output
    assert "rms_e_late_roll" in r.stdout
    assert not ANSI.search(r.stdout) and not ANSI.search(r.stderr)


@pytest.mark.slow
def test_output_in_a_pipe_has_no_escape_codes(tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadsmc.cli", "amplitude", "--n", "3", *TINY,
                        "--out", str(tmp_path / "a.parquet")], capture_output=True, text=True,
                       env=dict(os.environ, TERM="xterm-256color"), timeout=300)
    assert r.returncode == 0, r.stderr
    assert "rms_e_late_roll" in r.stdout
    assert not ANSI.search(r.stdout) and not ANSI.search(r.stderr)


def _on_a_terminal(args, **env):
    """Run quadsweep with stdout and stderr on a pseudo-terminal; its output."""
    leader, follower = pty.openpty()
    e = {k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "FORCE_COLOR")}
    e.update(TERM="xterm-256color", COLUMNS="200", **env)
    proc = subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *map(str, args)],
                            stdout=follower, stderr=follower, env=e)
    os.close(follower)
    chunks = []
    while True:
        ready, _, _ = select.select([leader], [], [], 60)
        if not ready:
            break
        try:
            data = os.read(leader, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=60)
    os.close(leader)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


def test_colour_on_a_terminal_unless_NO_COLOR():
    rc, text = _on_a_terminal(["params", "vehicle."])
    assert rc == 0 and "vehicle.mass" in text
    assert COLOUR.search(text), text[:300]                 # a styled table on a terminal
    rc, text = _on_a_terminal(["params", "vehicle."], NO_COLOR="1")
    assert rc == 0 and "vehicle.mass" in text
    assert not COLOUR.search(text), text[:300]


# --------------------------------------------------------------------------
# exit codes
# --------------------------------------------------------------------------
def test_usage_and_input_errors_exit_2_with_one_line(tmp_path):
    for args in (["amplitude", "--n", 0], ["amplitude", "--set", "nosuch.name=1"],
                 ["simulate", "--every", "x"], ["warmup", "--bogus"],
                 ["run", tmp_path / "missing.toml"]):
        r = invoke(*args, "--out", tmp_path / "o") if args[0] != "warmup" else invoke(*args)
        assert r.exit_code == 2, (args, r.output)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, r.stderr)
    assert list(tmp_path.iterdir()) == []


def _interrupt_run_table(monkeypatch, after, exc):
    """Every run_table call after the first ``after`` raises ``exc``: the
    KeyboardInterrupt that Ctrl-C raises in the main thread (or the CLI's
    SIGTERM handler's Terminated) arriving while a chunk or a run computes."""
    simulate = sys.modules["quadsmc.engine.runner"]     # the module (quadsmc.engine.runner is a function)
    real, calls = simulate.run_table, [0]

    def run_table(*a, **kw):
        calls[0] += 1
        if calls[0] > after:
            raise exc()
        return real(*a, **kw)
    monkeypatch.setattr(simulate, "run_table", run_table)


def test_interrupts_in_process_exit_130_or_143_and_leave_a_sound_partial_result(
        tmp_path, monkeypatch):
    """The fast tier's form of the three real-signal tests below: Ctrl-C's
    KeyboardInterrupt and SIGTERM's Terminated raised mid-sweep and mid-run,
    through the whole command in this process. (That the signals become these
    exceptions is what the slow tier's real processes add.)"""
    from quadsmc.cli.base import Terminated
    n = 400
    out = tmp_path / "c.parquet"
    _interrupt_run_table(monkeypatch, 3, KeyboardInterrupt)
    r = invoke("amplitude", "--n", n, "--chunk-size", 50, "--threads", 1, *TINY, "--out", out)
    assert r.exit_code == 130, r.output
    assert "Traceback" not in r.output and "rerun with --resume" in r.stderr
    df, meta = result_files.read_results(out)
    assert meta["complete"] is False and 0 < len(df) == meta["n_done"] < n
    parts = tmp_path / "c.parquet.parts"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.parquet", "c.parquet.parts"]
    assert not [p for p in parts.iterdir() if p.name.startswith(".")]
    import pyarrow.parquet as pq
    assert sum(pq.read_metadata(p).num_rows for p in parts.glob("part-*.parquet")) == len(df)

    monkeypatch.undo()
    term = tmp_path / "t" / "t.parquet"
    term.parent.mkdir()
    _interrupt_run_table(monkeypatch, 3, Terminated)
    r = invoke("amplitude", "--n", n, "--chunk-size", 50, "--threads", 1, "-q", *TINY,
               "--out", term)
    assert r.exit_code == 143, r.output
    assert result_files.read_meta(term)["complete"] is False

    monkeypatch.undo()
    sim = tmp_path / "s"
    sim.mkdir()
    _interrupt_run_table(monkeypatch, 0, Terminated)
    r = invoke("simulate", *TINY, "--out", sim / "long")
    assert r.exit_code == 143, r.output
    assert r.stderr.strip() == "interrupted"
    assert list(sim.iterdir()) == []


def _spawn(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "quadsmc.cli", *map(str, args)], cwd=cwd,
                            env=dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a shell's background job may inherit SIGINT ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.slow
def test_ctrl_c_exits_130_and_leaves_a_sound_partial_result(tmp_path):
    out = tmp_path / "c.parquet"
    n = 4000
    proc = _spawn(["amplitude", "--n", n, "--chunk-size", 50, "--threads", 1, "--out", out],
                  tmp_path)
    parts = tmp_path / "c.parquet.parts"
    t0 = time.time()
    while not (parts.is_dir() and list(parts.glob("part-*.parquet"))):
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 120, "no part appeared"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "rerun with --resume" in err
    # nothing half-written: the merged file is readable and says it is
    # incomplete, every part is whole, no temporary file or lock is left
    df, meta = result_files.read_results(out)
    assert meta["complete"] is False and 0 < len(df) == meta["n_done"] < n
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.parquet", "c.parquet.parts"]
    assert not [p for p in parts.iterdir() if p.name.startswith(".")]
    import pyarrow.parquet as pq
    assert sum(pq.read_metadata(p).num_rows for p in parts.glob("part-*.parquet")) == len(df)


@pytest.mark.slow
def test_sigterm_exits_143(tmp_path):
    out = tmp_path / "t.parquet"
    proc = _spawn(["amplitude", "--n", 4000, "--chunk-size", 50, "--threads", 1, "-q",
                   "--out", out], tmp_path)
    parts = tmp_path / "t.parquet.parts"
    t0 = time.time()
    while not (parts.is_dir() and list(parts.glob("part-*.parquet"))):
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 120
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)
    assert proc.returncode == 143
    assert result_files.read_meta(out)["complete"] is False


@pytest.mark.slow
def test_sigterm_outside_a_sweep_exits_143_and_leaves_nothing(tmp_path):
    """simulate has no handler of its own: the group's SIGTERM handling gives 143
    (Typer alone would exit 130 without a word) and the temporary directory and
    the lock go."""
    out = tmp_path / "long"
    proc = _spawn(["simulate", "--set", "sim.horizon=1000", "--every", 10000, "--out", out],
                  tmp_path)
    lock = tmp_path / ".long.quadsmc-lock"
    t0 = time.time()
    while not lock.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 120
        time.sleep(0.02)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    assert err.strip() == "interrupted"
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------
# the reference page
# --------------------------------------------------------------------------
def test_docs_cli_md_documents_every_command_and_option():
    text = (ROOT / "docs" / "cli.md").read_text()
    sections = re.split(r"^## ", text, flags=re.M)
    by_cmd = {s.split("\n", 1)[0].strip().strip("`").removeprefix("quadsweep ").strip(): s
              for s in sections[1:]}
    for name in COMMANDS:
        assert name in by_cmd, f"docs/cli.md has no section '## quadsweep {name}'"
        sec = by_cmd[name]
        assert EXAMPLES[name] in sec, name
        for p in _options(name):
            if p.hidden or p.name == "help":
                continue
            assert p.opts[-1] in sec or p.opts[0] in sec, (name, p.opts)
    for code in ("130", "143", "| 2 |", "| 1 |"):
        assert code in text


def test_interrupt_codes():
    from quadsmc.cli.base import Terminated, interrupt_code
    from quadsmc.study.sweep import SweepInterrupted
    from quadsmc.tuning.search import TuneInterrupted
    assert interrupt_code(KeyboardInterrupt()) == 130
    assert [interrupt_code(e()) for e in (Terminated, SweepInterrupted, TuneInterrupted)] == [143] * 3


# --------------------------------------------------------------------------
# one walk over every command: the shared conventions in one place
# --------------------------------------------------------------------------
#: the commands that write files, and how each treats an existing output
WRITES = {"simulate": "overwrite", "amplitude": "overwrite", "gains": "overwrite",
          "run": "overwrite", "compare": "overwrite", "plot": "overwrite",
          "report": "overwrite", "init": "never", "tune": "continues", "warmup": "cache"}
#: the commands that draw figures
DRAWS = DRAWING | {"plot", "tune"}


@pytest.fixture
def quick_figures(monkeypatch):
    """Sweep figures stood in for by tiny tokened PNGs (conftest.quick_save)."""
    from conftest import quick_save

    from quadsmc.figures import plots
    monkeypatch.setattr(plots, "_save", quick_save)


def test_every_command_keeps_the_shared_conventions():
    """Every command is in exactly the tables above (a new one must be placed),
    and each has what docs/cli.md promises of its kind."""
    assert set(WRITES) | SUMMARY | {"sweeps", "schema"} == set(COMMANDS)
    for n in COMMANDS:
        names = {p.name for p in _options(n)}
        if n in WRITES:
            assert "quiet" in names, (n, "-q")
        if n in SUMMARY:
            assert "as_json" in names, (n, "--json")
        if n in DRAWS:
            svg = [p for p in _options(n) if p.name == "svg"]
            assert len(svg) == 1 and svg[0].opts == ["--svg"] and svg[0].default is False, n
        else:
            assert "svg" not in names, n
        if WRITES.get(n) == "overwrite":
            over = next(p for p in _options(n) if p.name == "overwrite")
            assert over.opts == ["--overwrite"] and over.default is False, n


def test_quiet_works_on_every_command_that_writes(tmp_path, quick_figures):
    """-q on each writing command that runs in a moment: exit 0, nothing printed."""
    res = tmp_path / "a.parquet"
    cases = {"amplitude": ["amplitude", "--n", 3, *TINY, "--out", res],
             "plot": ["plot", res],
             "report": ["report", res, "--bins", 2],
             "init": ["init", "paper", tmp_path / "p.toml"],
             "simulate": ["simulate", *TINY, "--out", tmp_path / "sim"]}
    for name, args in cases.items():
        r = invoke(*args, "-q")
        assert r.exit_code == 0 and r.output == "", (name, r.output)
    assert (tmp_path / "a-report.html").is_file() and (tmp_path / "p.toml").is_file()


def test_the_same_overwrite_rule_for_every_file_written(tmp_path, quick_figures):
    """A second run onto the same output is refused without --overwrite, in
    one line, and replaces with it (init: never)."""
    res = tmp_path / "a.parquet"
    first = {"amplitude": ["amplitude", "--n", 3, *TINY, "--out", res, "-q"],
             "simulate": ["simulate", *TINY, "--out", tmp_path / "sim", "-q"],
             "plot": ["plot", res, "-q"], "report": ["report", res, "--bins", 2, "-q"]}
    for name, args in first.items():
        assert invoke(*args).exit_code == 0, name
        again = invoke(*args)
        assert again.exit_code == 2 and again.output.count("\n") == 1, (name, again.output)
        assert "--overwrite" in again.output, name
        assert invoke(*args, "--overwrite").exit_code == 0, name
    args = ["init", "paper", tmp_path / "p.toml", "-q"]
    assert invoke(*args).exit_code == 0
    again = invoke(*args)
    assert again.exit_code == 2 and again.output.count("\n") == 1


def test_svg_goes_with_plot_and_simulate_writes_it(tmp_path):
    for args in (["simulate", *TINY, "--svg", "--out", tmp_path / "s"],
                 ["amplitude", "--n", 2, *TINY, "--svg", "--out", tmp_path / "a.parquet"]):
        r = invoke(*args)
        assert r.exit_code == 2 and "--svg: goes with --plot" in r.output and \
            r.output.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == []
