"""The quadsweep commands end to end through Typer's test runner."""
import json
import re

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from quadsmc.cli import app
from quadsmc.core import layout as L

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_simulate_writes_trajectory_figures_and_summary(tmp_path, figures):
    """The trajectory, its 16 figures (the overview drawn in both tiers, the
    others in the slow one: conftest's figures fixture) and the summary."""
    out = tmp_path / "run"
    r = invoke("simulate", "--out", out, "--set", "sim.horizon=2", "--every", "5", "--plot")
    assert r.exit_code == 0, r.output
    t = pq.read_table(out / "trajectory.parquet")
    expected = ["t", *L.STATE_NAMES, "U1", "U2", "U3", "U4",
                *[f"{k}_{ch}" for k in ("d", "dhat", "s", "r") for ch in L.CHANNELS], "r_x", "r_y",
                "wind_x", "wind_y", "wind_z"]
    assert sorted(t.column_names) == sorted(expected)
    assert t.num_rows == 2000 // 5 + 1
    assert t.schema.field("phi").metadata[b"unit"] == b"rad"
    assert t.schema.field("U1").metadata[b"unit"] == b"N"
    meta = json.loads(t.schema.metadata[b"quadsmc"])
    assert meta["overrides"] == {"sim.horizon": 2.0} and meta["every"] == 5
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 16 and "overview.png" in pngs and "sliding.png" in pngs
    assert "fig04_roll_output.png" in pngs
    assert "path3d.png" in pngs and "tracking_error.png" in pngs
    for ch in L.CHANNELS:
        assert ch in r.output
    assert "settling" in r.output


def test_simulate_draws_nothing_by_default(tmp_path):
    """--plot is off by default on every command that draws (docs/cli.md)."""
    out = tmp_path / "run"
    r = invoke("simulate", "--out", out, "--set", "sim.horizon=0.1")
    assert r.exit_code == 0, r.output
    assert (out / "trajectory.parquet").exists() and not list(out.glob("*.png"))


def test_simulate_refuses_existing_out_without_overwrite(tmp_path):
    out = tmp_path / "run"
    r = invoke("simulate", "--out", out, "--set", "sim.horizon=0.1", "--no-plots")
    assert r.exit_code == 0
    r = invoke("simulate", "--out", out, "--set", "sim.horizon=0.1", "--no-plots")
    assert r.exit_code == 2 and "--overwrite" in r.output
    r = invoke("simulate", "--out", out, "--set", "sim.horizon=0.1", "--no-plots", "--overwrite")
    assert r.exit_code == 0 and (out / "trajectory.parquet").exists()


@pytest.mark.parametrize("args, fragment", [
    (["--set", "gain.roll.p=4"], "gain.roll.p: must be a positive odd integer"),
    (["--set", "gain.rol.L=3"], "did you mean gain.roll.L"),
    (["--set", "gain.roll.L=x"], "cannot read 'x'"),
    (["--set", "gain.roll.k2=-30"], "Hurwitz"),
    (["--set", "sim.dt=0"], "sim.dt: must be > 0"),
    (["--set", "sim.horizon=1.0005"], "whole number of sim.dt"),
    (["--every", "0"], "--every"),
])
def test_simulate_bad_input_exit_2_nothing_written(tmp_path, args, fragment):
    out = tmp_path / "run"
    r = invoke("simulate", "--out", out, *args)
    assert r.exit_code == 2
    assert fragment in r.output
    assert "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_params_lists_everything_and_json():
    r = invoke("params")
    assert r.exit_code == 0
    for name in ("dist.roll.amplitude", "gain.alt.L", "vehicle.mass", "control.switching"):
        assert name in r.output
    r = invoke("params", "--json")
    rows = json.loads(r.output)
    assert len(rows) == L.N_PARAMS
    byname = {x["name"]: x for x in rows}
    assert byname["vehicle.mass"]["unit"] == "kg" and byname["vehicle.mass"]["default"] == 0.468
    assert byname["vehicle.mass"]["default_text"] == "0.468"
    assert byname["control.switching"]["choices"] == ["sign", "sat", "tanh"]
    # typed: numbers as numbers, inf as the string "inf", a mode as its label
    from quadsmc.scenario.specs import SPECS
    for x in rows:
        spec = SPECS[x["name"]]
        if spec.derived:
            assert x["default"] is None and x["derived"] == spec.derived
        elif spec.kind == "mode":
            assert x["default"] == spec.choices[int(spec.default)]
            assert x["limits"]["codes"][x["default"]] == int(spec.default)
        elif x["default"] == "inf":
            assert spec.default == float("inf") and x["limits"]["inf_means"] == "no limit"
        else:
            assert isinstance(x["default"], (int, float)) and x["default"] == spec.default
    assert byname["rotor.omega_max"]["default"] == "inf"
    assert byname["sim.max_angle"]["limits"] == {"type": "number", "exclusive_min": 0,
                                                 "max": 3.141592653589793 / 2, "finite": True,
                                                 "also": ""}
    assert byname["sim.horizon"]["limits"]["also"] == "a whole number of sim.dt"
    r = invoke("params", "nosuchthing")
    assert r.exit_code == 2


def test_help_is_complete():
    r = invoke("--help")
    assert r.exit_code == 0
    for info in app.registered_commands:
        cmd = info.name or info.callback.__name__
        assert info.callback.__doc__, cmd
        sub = invoke(cmd.replace("_", "-"), "--help")
        assert sub.exit_code == 0, cmd
    # every option of every command has help text
    import typer.main
    click_app = typer.main.get_command(app)
    for name, cmd in click_app.commands.items():
        for p in cmd.params:
            if p.param_type_name == "option":
                assert p.help, f"{name} {p.opts}"


def test_version_is_the_package_version():
    import quadsmc
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0
    assert r.output.strip() == f"quadsweep (quadsmc) {quadsmc.__version__}"
    from importlib.metadata import version
    assert version("quadsmc") == quadsmc.__version__     # one source (pyproject reads it)


def test_rule_texts_state_the_limits_the_checks_enforce():
    """control.max_tilt, control.filter_bandwidth and ref.path.period: the
    limit `quadsweep params` states is the one the check refuses with."""
    from quadsmc import ParameterError
    from quadsmc.scenario.params import Scenario
    from quadsmc.scenario.specs import SPECS
    on = {"control.position": "on", "ref.path": "circle"}
    cases = {"control.max_tilt": ({"control.max_tilt": 1.6}, "below sim.max_angle"),
             "control.filter_bandwidth": ({"control.filter_bandwidth": 4000.0},
                                          "below the Nyquist rate pi/sim.dt"),
             "ref.path.period": ({"ref.path.period": 1e-5},
                                 "such that 2 pi sim.horizon / period <= 1e6 rad")}
    for name, (bad, phrase) in cases.items():
        assert phrase in SPECS[name].rule, name
        assert phrase in invoke("params", name).output, name
        with pytest.raises(ParameterError, match=re.escape(phrase)):
            Scenario({**on, **bad})
        Scenario(bad)          # the position loop off: not checked, as the rule says
