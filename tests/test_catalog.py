"""The shipped sweep files: found by name through importlib.resources, listed,
copied as templates to edit, and refused in one line when a name is unknown,
ambiguous or of the wrong kind."""
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from quadsmc import sweep
from quadsmc.cli import app
from quadsmc.study import catalog
from quadsmc.study.builtin import amplitude
from quadsmc.study.definition import SweepDef

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def one_line_refusal(r, *needles):
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def repo_files():
    """name -> table of every TOML file in the repository's sweeps/ folder."""
    return {p.stem: tomllib.loads(p.read_text()) for p in sorted(SWEEPS.glob("*.toml"))}


def test_every_file_of_the_sweeps_folder_is_shipped_by_name():
    files = repo_files()
    assert catalog.names() == sorted(files)
    for name, table in files.items():
        assert catalog.read(name) == table, name
    assert set(catalog.sweep_names()) == {n for n, t in files.items() if "vary" in t}
    assert "tune" in files and "tune" not in catalog.sweep_names()


def test_sweeps_lists_each_file_with_its_description():
    r = invoke("sweeps")
    assert r.exit_code == 0
    lines = r.output.splitlines()
    files = repo_files()
    assert len(lines) == len(files)
    for line, (name, table) in zip(lines, files.items()):
        assert line.split()[0] == name
        assert table["description"] in line


def test_a_shipped_name_is_the_shipped_file():
    by_name = SweepDef.load("amplitude")
    assert by_name.digest == SweepDef.from_toml(SWEEPS / "amplitude.toml").digest
    assert by_name.digest == amplitude().digest
    assert SweepDef.load("gains", n=7, seed=3).digest == SweepDef.from_toml(
        SWEEPS / "gains.toml", n=7, seed=3).digest


def test_python_sweep_takes_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    df = sweep("paper", n=2)
    assert len(df) == 2 and df["success"].all()   # the paper scenario settles at any phase
    assert list(tmp_path.iterdir()) == []          # in memory: nothing written


def test_init_writes_a_template_that_run_accepts(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("init", "amplitude")
    assert r.exit_code == 0, r.output
    written = tmp_path / "amplitude.toml"
    assert written.read_text() == (SWEEPS / "amplitude.toml").read_text()   # comments and all
    assert "#" in written.read_text()
    out = tmp_path / "r.parquet"
    r = invoke("run", written, "--n", 3, "--set", "sim.horizon=0.3", "--out", out)
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(out)
    assert len(df) == 3
    # the template's draws are the built-in study's
    ref = amplitude(n=3, base={"sim.horizon": 0.3}).varied_values()
    for col, values in ref.items():
        assert df[col].tolist() == values.tolist()


def test_init_into_a_folder_and_to_a_path(tmp_path):
    r = invoke("init", "switching", tmp_path)
    assert r.exit_code == 0 and (tmp_path / "switching.toml").is_file()
    r = invoke("init", "gains", tmp_path / "mine.toml")
    assert r.exit_code == 0 and (tmp_path / "mine.toml").read_text() == (SWEEPS / "gains.toml").read_text()


def test_init_never_overwrites(tmp_path):
    mine = tmp_path / "amplitude.toml"
    mine.write_text("mine\n")
    one_line_refusal(invoke("init", "amplitude", mine), "exists", "refusing")
    assert mine.read_text() == "mine\n"
    one_line_refusal(invoke("init", "amplitude", tmp_path), "exists")   # a folder: NAME.toml inside
    assert mine.read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["amplitude.toml"]   # no temporary left


def test_init_refuses_an_unknown_name_or_a_missing_folder(tmp_path):
    line = one_line_refusal(invoke("init", "amplitud", tmp_path / "x.toml"), "amplitud",
                            "did you mean amplitude")
    for name in catalog.names():
        assert name in line
    one_line_refusal(invoke("init", "amplitude", tmp_path / "no" / "x.toml"), "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_run_refuses_unknown_ambiguous_and_wrong_kind_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = one_line_refusal(invoke("run", "nosuchsweep"), "nosuchsweep", "shipped")
    for name in catalog.sweep_names():
        assert name in line
    one_line_refusal(invoke("run", "tune"), "tuning", "quadsweep tune tune")
    one_line_refusal(invoke("tune", "amplitude"), "a shipped sweep", "quadsweep run amplitude")
    Path("paper").write_text("name = 'x'\n")
    one_line_refusal(invoke("run", "paper"), "ambiguous", "./paper")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper"]   # nothing written


@pytest.mark.parametrize("name", catalog.sweep_names())
def test_every_shipped_sweep_runs_by_name_and_plots(name, tmp_path, figures):
    """Each shipped sweep, by name: one draw per grid point, its figures."""
    out = tmp_path / f"{name}.parquet"
    # a gust must end within the run: the short run shortens it too (inert without one)
    r = invoke("run", name, "--n", 1, "--set", "sim.horizon=0.05", "--set", "wind.gust.start=0.01",
               "--set", "wind.gust.duration=0.02", "--out", out, "--plot", "-q")
    assert r.exit_code == 0, r.output
    n_grid = SweepDef.load(name, n=1).n_grid
    assert len(pd.read_parquet(out)) == n_grid
    assert len(figures.made(tmp_path, f"{name}-*.png")) >= 2


def test_pyproject_lists_every_package_and_maps_sweeps():
    """The packages are listed, not found (quadsmc.sweeps lives in sweeps/):
    a new subpackage must be added there, or the wheel would lack it."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "quadsmc").rglob("__init__.py")}
    assert set(conf["packages"]) == found | {"quadsmc.sweeps"}
    assert conf["package-dir"] == {"quadsmc.sweeps": "sweeps"}
    assert conf["package-data"]["quadsmc.sweeps"] == ["*.toml"]


def test_tune_takes_the_shipped_definition_by_name():
    from quadsmc.tuning.definition import TuneDef
    by_name = TuneDef.load("tune")
    by_file = TuneDef.from_toml(SWEEPS / "tune.toml")
    assert by_name.name == by_file.name == "tune"
    assert by_name.scenarios.digest == by_file.scenarios.digest
    assert [p.name for p in by_name.params] == [p.name for p in by_file.params]
