"""The README stays true: its length, its two quick-start commands, the
parameter count it states, the output it shows (every ``$ quadsweep ...``
block is run, in order, in one empty directory, and each line it shows must
appear in the command's output, in order, with times and file stamps masked),
and the speed table, against the benchmark result file it names.

The shown commands run as real processes in the slow tier (the studies among
them take a minute); the fast tier runs the ones that need no study's result
(``params``, ``simulate``) and the Python example in this process."""
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import quadsmc.scenario.specs as specs

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README, re.S)


def test_readme_is_a_front_door_not_a_notebook():
    assert len(README.splitlines()) <= 160


def test_quick_start_commands_are_the_ones_ci_runs():
    install, tests = _blocks("sh")[:2]
    assert install.strip() == ("python3 -m venv .venv && .venv/bin/pip install -e . && "
                               ".venv/bin/quadsweep amplitude --n 5000")
    ci = (ROOT / ".ci" / "run").read_text()
    assert tests.strip() in ci.splitlines()


def test_ci_runs_the_slow_tier_after_the_readme_command():
    """.ci/run: the README's test command (the fast tier) first, then the slow
    tier, each a line of its own (set -e stops the run on a failure of either)."""
    tests = _blocks("sh")[1].strip()
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert lines.index(tests) < lines.index(".venv/bin/python -m pytest -q --tier slow")
    assert "set -euo pipefail" in lines


def test_parameter_count_is_the_real_one():
    counts = {int(n) for n in re.findall(r"lists all (\d+)", README)}
    assert counts == {len(specs.SPECS)}


#: volatile parts of an output line: run times, rates, time-stamped names
_MASKS = [(re.compile(r"\bin \d+(\.\d+)? s\b"), "in T s"),
          (re.compile(r"\(\d[\d,.]* samples/s\)"), "(R samples/s)"),
          (re.compile(r"-\d{8}-\d{6}"), "-STAMP")]


def _norm(line):
    for rx, sub in _MASKS:
        line = rx.sub(sub, line)
    return " ".join(line.split())


def first_missing(shown: list[str], printed: str, norm=_norm) -> str | None:
    """The first shown line that is not in ``printed`` (in order, each line
    through ``norm``; ``...`` lines skipped), or None."""
    got = [norm(x) for x in printed.splitlines()]
    i = 0
    for line in shown:
        if line.strip() in ("...", "…"):
            continue
        want = norm(line)
        while i < len(got) and got[i] != want:
            i += 1
        if i == len(got):
            return line
        i += 1
    return None


def _shown_commands():
    """(command, the lines shown after it) for each ``$ quadsweep`` line of a
    text block; a block may hold several commands."""
    out = []
    for block in _blocks("text"):
        for line in block.rstrip("\n").splitlines():
            if line.startswith("$ quadsweep "):
                out.append((line[2:], []))
            elif out and block.startswith("$ "):
                out[-1][1].append(line)
    return out


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


#: the shown commands that need no earlier command's output and run no study
_ON_THEIR_OWN = ("params", "simulate")
_QUICK = [(c, shown) for c, shown in _shown_commands() if shlex.split(c)[1] in _ON_THEIR_OWN]


@pytest.mark.parametrize("cmd, shown", _QUICK, ids=[c for c, _ in _QUICK])
def test_shown_output_is_what_the_command_prints_in_process(cmd, shown, tmp_path, monkeypatch):
    """The fast tier's form of the next test, for the commands that stand alone."""
    from typer.testing import CliRunner

    from quadsmc.cli import app
    assert len(_QUICK) >= 2
    monkeypatch.chdir(tmp_path)
    for k, v in {"MPLBACKEND": "Agg", "NO_COLOR": "1", "COLUMNS": "200"}.items():
        monkeypatch.setenv(k, v)
    r = CliRunner().invoke(app, shlex.split(cmd)[1:], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    miss = first_missing(shown, r.stdout)
    assert miss is None, f"{cmd}: README shows\n  {miss}\nwhich is not in its output:\n" + \
        r.stdout


@pytest.mark.slow
# the README's commands run in order in one directory (a later one reads what an
# earlier one wrote): one xdist worker takes them all (--dist loadgroup)
@pytest.mark.xdist_group("readme-transcript")
@pytest.mark.parametrize("cmd, shown", _shown_commands(), ids=[c for c, _ in _shown_commands()])
def test_shown_output_is_what_the_command_prints(cmd, shown, workdir):
    argv = shlex.split(cmd)
    env = {**os.environ, "MPLBACKEND": "Agg", "NO_COLOR": "1", "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-m", "quadsmc.cli", *argv[1:]], cwd=workdir,
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    miss = first_missing(shown, proc.stdout)
    assert miss is None, f"{cmd}: README shows\n  {miss}\nwhich is not in its output:\n" + \
        proc.stdout


def test_speed_table_is_the_benchmark_file_it_names():
    m = re.search(r"\((benchmarks/results/[\w.-]+\.json)\)", README)
    assert m, "the speed section names its result file"
    rows = {r["name"]: r for r in json.loads((ROOT / m.group(1)).read_text())["rows"] if "name" in r}
    table = re.findall(r"^\| ([^|]+?) \| ([\d,]+(?:\.\d+)?) \|", README, re.M)
    checked = 0
    for name, ns in table:
        if name in rows:
            value = rows[name]["ns_per_sample_step"]
            digits = len(ns.split(".")[1]) if "." in ns else 0
            assert float(ns.replace(",", "")) == pytest.approx(round(value, digits)), name
            checked += 1
    assert checked >= 3


def _python_example():
    m = re.search(r"```python\n(.*?)```\s*```text\n(.*?)```", README, re.S)
    assert m, "a Python example followed by its output"
    return m.group(1), m.group(2)


def test_python_example_prints_what_is_shown_in_process(tmp_path, monkeypatch, capsys):
    """The fast tier's form of the next test: the same block run in this
    process (a fresh namespace, an empty working directory)."""
    import runpy
    code, shown = _python_example()
    script = tmp_path / "example.py"
    script.write_text(code)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    capsys.readouterr()
    runpy.run_path(str(script), run_name="__main__")
    printed = capsys.readouterr().out
    got = [_norm(x) for x in printed.splitlines()]
    for line in shown.strip().splitlines():
        assert _norm(line) in got, f"README shows {line!r}; the example printed:\n{printed}"


@pytest.mark.slow
def test_python_example_prints_what_is_shown(tmp_path):
    """The README's Python block, run as it stands; the text block after it
    holds lines of what it prints."""
    m = re.search(r"```python\n(.*?)```\s*```text\n(.*?)```", README, re.S)
    assert m, "a Python example followed by its output"
    script = tmp_path / "example.py"
    script.write_text(m.group(1))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    got = [_norm(x) for x in proc.stdout.splitlines()]
    for line in m.group(2).strip().splitlines():
        assert _norm(line) in got, f"README shows {line!r}; the example printed:\n{proc.stdout}"
