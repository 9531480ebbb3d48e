"""Property-based (Hypothesis): whatever --set values and small sweep files a
user gives, a run either exits 0 with a result whose metrics are finite where
defined and whose metadata equals what ran, or exits 2 with exactly one line on
stderr and nothing written.

Bounded for CI: few examples, tiny n, a 0.05 s horizon, and the step budget
lowered for the test so no drawn value can make a run long."""
import json
import math
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import limits as budget
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.scenario.params import Scenario
from quadsmc.scenario.specs import parse_assignments

runner = CliRunner()
#: examples the slow tier draws; the fast tier draws FAST_EXAMPLES of the same property
EXAMPLES = int(os.environ.get("QUADSMC_HYPOTHESIS_EXAMPLES", "80"))
FAST_EXAMPLES = min(EXAMPLES, 15)

NAMES = ["sim.horizon", "sim.dt", "dist.roll.amplitude", "gain.roll.L", "vehicle.mass",
         "control.kind", "gain.roll.p", "noise.seed", "rotor.omega_max", "init.phi",
         "control.every", "gain.*.beta", "dist.alt.frequency", "control.switching",
         "gain.pitch.k2", "sim.max_angle", "noise.angle_std", "gain.rol.L"]
FINITE = st.one_of(st.floats(-50, 50, allow_nan=False), st.integers(-3, 40),
                   st.sampled_from([0.0, 1.0, 0.001, 0.05, 0.5, 2.0, 3.0, 5.0]))
HUGE = st.sampled_from([1e300, 1e308, -1e308, 1.7976931348623157e308, 10 ** 30, 2 ** 63])
TINY = st.sampled_from([1e-300, 5e-324, -1e-310, 1e-12, 1e-9])
NONFINITE = st.sampled_from([math.inf, -math.inf, math.nan])
WRONG = st.sampled_from(["abc", "", "1,5", "true", "[1]", "0x10", "1e", "pid", "tanh", "--",
                         "1 2", "None", "½"])
NUMBER = st.one_of(FINITE, HUGE, TINY, NONFINITE)
GOOD = st.one_of(st.floats(0.1, 8, allow_nan=False), st.sampled_from([0.5, 1.0, 2.0, 3.0, 5.0]))


def mostly(good, bad, tenths=8):
    """``good`` in about ``tenths``/10 of the draws, ``bad`` otherwise
    (st.one_of would merge repeated strategies, so weights are drawn)."""
    return st.integers(0, 9).flatmap(lambda k: good if k < tenths else bad)


#: mostly plausible numbers, sometimes anything
MOSTLY = mostly(GOOD, st.one_of(FINITE, HUGE, TINY, NONFINITE, WRONG), 7)


def cli_text(v) -> str:
    return v if isinstance(v, str) else repr(v)


def toml_text(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                            "-inf" if v == -math.inf else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(toml_text(x) for x in v) + "]"
    return str(v)


PLAIN = ["dist.roll.amplitude", "gain.roll.L", "gain.*.beta", "dist.alt.frequency",
         "noise.angle_std", "vehicle.mass"]
#: names whose plausible values (GOOD) are mostly valid, and the rest
NAME = mostly(st.sampled_from(PLAIN), st.sampled_from(NAMES), 6)
sets = st.lists(st.tuples(NAME, MOSTLY), max_size=3)
toml_value = st.one_of(NUMBER, WRONG, st.booleans(), st.lists(FINITE, max_size=2))


@st.composite
def distribution(draw):
    kind = draw(mostly(st.sampled_from(["uniform", "loguniform", "lhs", "sobol", "halton",
                                        "normal", "grid", "grid_num"]),
                       st.sampled_from(["cauchy", "missing", "extra"]), 9))
    num = MOSTLY
    if kind in ("uniform", "loguniform", "lhs", "sobol", "halton"):
        low = draw(num)
        high = draw(st.one_of(num, st.just(low + 1.0) if isinstance(low, float) else num))
        return {"dist": kind, "low": low, "high": high}
    if kind == "normal":
        d = {"dist": "normal", "mean": draw(num), "std": draw(num)}
        if draw(st.integers(0, 3)):
            d["low"] = draw(num)
        return d
    if kind == "grid":
        return {"dist": "grid", "values": draw(st.lists(num, min_size=1, max_size=3))}
    if kind == "grid_num":
        return {"dist": "grid", "low": draw(num), "high": draw(num),
                "num": draw(mostly(st.integers(1, 3),
                                   st.one_of(st.integers(-1, 0), st.just(2 ** 40), WRONG)))}
    if kind == "cauchy":
        return {"dist": "cauchy", "low": 0, "high": 1}
    if kind == "missing":
        return {"dist": "uniform", "low": draw(num)}
    return {"dist": "uniform", "low": 0, "high": 1, "width": 2}


@st.composite
def sweep_file(draw):
    name = draw(mostly(st.sampled_from(["prop", "prop-1.x"]), st.sampled_from(["a b", "", "ü"]), 9))
    n = draw(mostly(st.integers(1, 3), st.sampled_from([0, -1, 2 ** 70, 1.5, "x", True]), 9))
    lines = [f"name = {json.dumps(name)}", f"n = {toml_text(n)}"]
    if draw(st.booleans()):
        lines.append(f"seed = {toml_text(draw(mostly(st.integers(0, 9), st.just(-1), 9)))}")
    lines.append("[base]")
    lines.append('"sim.horizon" = 0.05')
    extra = st.tuples(mostly(st.sampled_from(PLAIN), st.sampled_from(NAMES[1:]), 6),
                      mostly(GOOD, toml_value, 6))
    for nm, v in draw(st.lists(extra, max_size=2)):
        lines.append(f"{json.dumps(nm)} = {toml_text(v)}")
    for nm in draw(st.lists(NAME, min_size=1, max_size=2, unique=True)):
        lines.append(f"[vary.{json.dumps(nm)}]")
        for k, v in draw(distribution()).items():
            lines.append(f"{k} = {toml_text(v)}")
    return "\n".join(lines) + "\n"


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _refusal(r, root: Path, before: list[str]):
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), (r.exit_code, r.output)
    assert "Traceback" not in r.output
    assert _files(root) == before, "a refusal wrote something"


def _metrics_sound(rows: dict, horizon: float, dt: float):
    """Finite where defined: t_end always, t_diverged for a diverged sample;
    every metric of a sample that did not diverge (settle_time NaN = never
    settled; diverged_by 0) and it ends at its horizon; a diverged one names
    the test that fired. A diverged sample's error and effort
    metrics describe a run that blew up and may be inf (docs/data-safety.md)."""
    t_end = float(rows["t_end"])
    assert math.isfinite(t_end) and 0 <= t_end <= horizon + dt
    if rows["diverged"]:
        assert math.isfinite(float(rows["t_diverged"]))
        assert float(rows["diverged_by"]) in (1.0, 2.0, 3.0, 4.0)     # one test fired
    else:
        assert math.isclose(t_end, horizon, rel_tol=1e-9, abs_tol=dt), (t_end, horizon)
        assert float(rows["diverged_by"]) == 0.0
        for m in L.METRIC_NAMES:      # t_diverged, diverged_channel: NaN when it did not
            if not m.startswith(("settle_time", "t_diverged", "diverged_channel")):
                assert math.isfinite(float(rows[m])), (m, rows[m])


def check_simulate(tmp: Path, assignments):
    args = ["sim.horizon=0.05", *[f"{n}={cli_text(v)}" for n, v in assignments]]
    out = tmp / "run"
    before = _files(tmp)
    r = runner.invoke(app, ["simulate", "--out", str(out), "--no-plots",
                            *[x for a in args for x in ("--set", a)]])
    if r.exit_code == 2:
        return _refusal(r, tmp, before), "refused"
    assert r.exit_code == 0, (r.exit_code, r.output)
    meta = result_files.read_meta(out / "trajectory.parquet")
    ran = Scenario(parse_assignments(args))
    assert meta["overrides"] == json.loads(result_files.dumps(ran.overrides))
    assert meta["dt"] == ran["sim.dt"] and meta["horizon"] == ran["sim.horizon"]
    m = {k: float(v) for k, v in meta["metrics"].items()}   # "inf"/"nan" stored as text
    _metrics_sound(m, ran["sim.horizon"], ran["sim.dt"])
    return None, "ran"


def numbers(df, name):
    """A result column as the kernel's numbers (a mode's labels by their position)."""
    from quadsmc.scenario.specs import SPECS
    if SPECS[name].kind == "mode":
        pos = {c: float(k) for k, c in enumerate(SPECS[name].choices)}
        return np.array([pos[v] for v in df[name].astype(str)])
    return df[name].to_numpy(float)


def check_run(tmp: Path, text: str):
    f = tmp / "s.toml"
    f.write_text(text)
    out = tmp / "o.parquet"
    before = _files(tmp)
    r = runner.invoke(app, ["run", str(f), "--out", str(out), "-q", "--chunk-size", "2"])
    if r.exit_code == 2:
        return _refusal(r, tmp, before), "refused"
    assert r.exit_code == 0, (r.exit_code, r.output, text)
    df, meta = result_files.read_results(out)
    assert meta["complete"] is True and len(df) == meta["n_total"]
    assert list(df["sample_id"]) == list(range(len(df)))
    from quadsmc.study.definition import SweepDef
    defn = SweepDef.from_toml(f)
    assert meta["sweep_digest"] == defn.digest == SweepDef.from_dict(meta["sweep"]).digest
    assert meta["varied"] == defn.varied_names
    for name, value in defn.base.items():      # the metadata's fixed values are what ran
        np.testing.assert_array_equal(numbers(df, name), value)
    with warnings.catch_warnings():             # said by the run already (a Sobol' n not 2^k)
        warnings.filterwarnings("ignore", message=r"dist = 'sobol'", category=UserWarning)
        vals = defn.varied_values()
    for name, col in vals.items():             # and so are the varied ones
        np.testing.assert_array_equal(numbers(df, name), col)
    for _, row in df.iterrows():
        _metrics_sound(row, float(row["sim.horizon"]), float(row["sim.dt"]))
    return None, "ran"


@st.composite
def amplitude_args(draw):
    """The built-in study with drawn --n, --max, --chunk-size, --threads and --set."""
    args = ["--n", draw(mostly(st.integers(1, 3), st.sampled_from(["0", "-2", "x", "1e3"]), 9))]
    if draw(st.booleans()):
        args += ["--max", cli_text(draw(MOSTLY))]
    if draw(st.booleans()):
        args += ["--chunk-size", draw(mostly(st.integers(1, 3), st.sampled_from([0, -3, 10 ** 9])))]
    if draw(st.booleans()):
        args += ["--threads", draw(mostly(st.just(1), st.sampled_from([0, 99, -1])))]
    for name, v in draw(sets):
        args += ["--set", f"{name}={cli_text(v)}"]
    return [str(a) for a in args]


def check_amplitude(tmp: Path, args):
    out = tmp / "a.parquet"
    before = _files(tmp)
    r = runner.invoke(app, ["amplitude", "--out", str(out), "-q", "--set", "sim.horizon=0.05",
                            *args])
    if r.exit_code == 2:
        return _refusal(r, tmp, before), "refused"
    assert r.exit_code == 0, (r.exit_code, r.output, args)
    df, meta = result_files.read_results(out)
    assert meta["complete"] is True and len(df) == meta["n_total"]
    sets_ = parse_assignments(["sim.horizon=0.05"] + [args[i + 1] for i, a in enumerate(args)
                                                      if a == "--set"])
    assert meta["sweep"]["base"] == json.loads(result_files.dumps(sets_))
    for name, value in sets_.items():
        np.testing.assert_array_equal(numbers(df, name), value)
    for _, row in df.iterrows():
        _metrics_sound(row, float(row["sim.horizon"]), float(row["sim.dt"]))
    return None, "ran"


CASES = st.one_of(st.tuples(st.just("simulate"), sets),
                  st.tuples(st.just("run"), sweep_file()),
                  st.tuples(st.just("amplitude"), amplitude_args()))


def _check_case(tmp_path, case):
    from hypothesis import event
    kind, data = case
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(budget, "MAX_STEPS", 20_000)     # no drawn value makes a run long
        tmp = Path(tempfile.mkdtemp(dir=tmp_path))
        check = {"simulate": check_simulate, "run": check_run, "amplitude": check_amplitude}
        _, outcome = check[kind](tmp, data)
    event(f"{kind}: {outcome}")


@settings(max_examples=FAST_EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=CASES)
def test_every_run_is_a_sound_result_or_one_line_in_a_few_examples(tmp_path, case):
    """The fast tier's run of the next test: the same property, fewer draws."""
    _check_case(tmp_path, case)


@pytest.mark.slow
@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=CASES)
def test_every_run_is_a_sound_result_or_one_line(tmp_path, case):
    _check_case(tmp_path, case)
