"""quadsweep tune with real Optuna (no mocks): a known interior optimum against a
dense grid, seeded repeatability, resume, two processes on one SQLite file,
best.toml read back with --params, held-out validation, and bad input."""
import copy
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

optuna = pytest.importorskip("optuna")

import quadsmc  # noqa: E402
from quadsmc import UserError  # noqa: E402
from quadsmc.cli.base import app  # noqa: E402
from quadsmc.scenario.params import resolve
from quadsmc.scenario.specs import column
from quadsmc.study.sweep import result_frame  # noqa: E402
from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.goals import PENALTY, aggregate, metric_arrays, wilson_interval
from quadsmc.tuning.run import run_tune
from quadsmc.tuning.scoring import Scorer

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
CHS = ("roll", "pitch", "yaw", "alt")

#: one parameter, the switching gain L, on 16 scenarios of 2 s: too small an L
#: never reaches the surface (large error), too large an L chatters (large error)
L_PROBLEM = {
    "name": "lproblem", "trials": 30, "seed": 0, "sampler": "tpe",
    "params": {"gain.*.L": {"low": 0.05, "high": 100.0, "log": True}},
    "scenarios": {"n": 16, "seed": 1, "base": {"sim.horizon": 2.0},
                  "vary": {"dist.*.amplitude": {"dist": "uniform", "low": 0.0, "high": 3.0}}},
    "objectives": [{"metric": "rms_e_roll", "aggregate": "mean", "direction": "minimize"}],
}

#: several parameters (a float, the p/q pair, a mode), two objectives, a constraint
MULTI = {
    "name": "multi", "trials": 8, "seed": 3, "population": 4,
    "params": {"gain.*.L": {"low": 0.3, "high": 10.0, "log": True},
               "gain.*.p": {"odd": True, "low": 5, "high": 9},
               "gain.*.q": {"odd": True, "low": 3, "high": 7},
               "control.switching": {"choices": ["sign", "tanh"]}},
    "scenarios": {"n": 8, "seed": 1, "base": {"sim.horizon": 1.0},
                  "vary": {"dist.*.amplitude": {"dist": "uniform", "low": 0.0, "high": 3.0}}},
    "objectives": [{"metric": "rms_e_late_*", "aggregate": "p90", "direction": "minimize"},
                   {"metric": "tv_u_*", "aggregate": "median", "direction": "minimize"}],
    "constraints": [{"metric": "rms_u_roll", "aggregate": "median", "max": 1.0}],
    "validation": {"n": 12, "seed": 7},
}


def quiet(_line):
    pass


def write_toml(path: Path, d: dict) -> Path:
    """A tuning definition dict as a TOML file (the subset the tests use)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = []
    for k, v in d.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and v and not isinstance(v[0], dict)):
            lines.append(f"{k} = {val(v)}")
    for k, v in d.get("params", {}).items():
        lines.append(f'[params."{k}"]')
        lines += [f"{a} = {val(b)}" for a, b in v.items()]
    sc = d["scenarios"]
    lines.append("[scenarios]")
    lines += [f"{a} = {val(b)}" for a, b in sc.items() if a not in ("base", "vary")]
    lines.append("[scenarios.base]")
    lines += [f'"{a}" = {val(b)}' for a, b in sc.get("base", {}).items()]
    for a, b in sc.get("vary", {}).items():
        lines.append(f'[scenarios.vary."{a}"]')
        lines += [f"{x} = {val(y)}" for x, y in b.items()]
    if isinstance(d.get("objectives"), list) and not d["objectives"]:
        lines.insert(0, "objectives = []")
    for key in ("objectives", "constraints"):
        for o in d.get(key, []):
            lines.append(f"[[{key}]]")
            lines += [f"{a} = {val(b)}" for a, b in o.items()]
    if "validation" in d:
        lines.append("[validation]")
        lines += [f"{a} = {val(b)}" for a, b in d["validation"].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def study_trials(url, name):
    return optuna.load_study(study_name=name, storage=url).get_trials(deepcopy=False)


# --------------------------------------------------------------------------
# the search finds a known optimum
# --------------------------------------------------------------------------
def test_tuner_finds_the_interior_optimum_of_a_dense_grid(tmp_path):
    tdef = TuneDef.from_dict(L_PROBLEM)
    # the dense grid, computed here on the very same scenarios in one batch
    grid = np.geomspace(0.05, 100.0, 48)
    scorer = Scorer(tdef)
    n = scorer.raw.shape[0]
    table = np.repeat(scorer.raw, len(grid), axis=0)
    for ch in CHS:
        table[:, column(f"gain.{ch}.L")] = np.tile(grid, n)   # row i*48 + j: scenario i, L_j
    resolve(table)
    m = metric_arrays(quadsmc.run_table(table).metrics)["rms_e_roll"].reshape(n, len(grid))
    objective = np.array([aggregate(m[:, j], "mean") for j in range(len(grid))])
    j = int(np.argmin(objective))
    best_grid = objective[j]
    # the optimum is interior: both ends of the range are far worse
    assert 0 < j < len(grid) - 1
    assert objective[0] > 3 * best_grid and objective[-1] > 3 * best_grid

    res = run_tune(tdef, tmp_path / "out", validate=False, echo=quiet)
    done = res.trials[res.trials["state"] == "COMPLETE"]
    assert len(done) == 30
    best = done.loc[done["value:rms_e_roll.mean"].idxmin()]
    # within 2 % of the grid's optimum, at an L where the grid is within 5 % of it
    assert best["value:rms_e_roll.mean"] <= 1.02 * best_grid
    near = grid[objective <= 1.05 * best_grid]
    assert near.min() / 1.2 <= best["gain.*.L"] <= near.max() * 1.2
    # the trial's score is the score of that L on the scenario set (common random numbers)
    again = scorer.score({f"gain.{ch}.L": best["gain.*.L"] for ch in CHS})
    assert again.values[0] == best["value:rms_e_roll.mean"]
    assert res.best == [int(best["number"])]


def test_same_seed_repeats_the_trials_and_another_seed_does_not(tmp_path):
    d = {**L_PROBLEM, "trials": 12}
    a = run_tune(TuneDef.from_dict(d), tmp_path / "a", validate=False, echo=quiet).trials
    b = run_tune(TuneDef.from_dict(d), tmp_path / "b", validate=False, echo=quiet).trials
    cols = ["number", "gain.*.L", "value:rms_e_roll.mean"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    c = run_tune(TuneDef.from_dict({**d, "seed": 1}), tmp_path / "c", validate=False,
                 echo=quiet).trials
    assert not np.array_equal(a["gain.*.L"].to_numpy(), c["gain.*.L"].to_numpy())
    # several objectives (NSGA-II), the p/q pair and a mode: repeatable too
    m1 = run_tune(TuneDef.from_dict(MULTI), tmp_path / "m1", validate=False, echo=quiet).trials
    m2 = run_tune(TuneDef.from_dict(MULTI), tmp_path / "m2", validate=False, echo=quiet).trials
    cols = ["gain.*.L", "gain.*.p", "gain.*.q", "control.switching",
            "value:rms_e_late_*.p90", "value:tv_u_*.median"]
    pd.testing.assert_frame_equal(m1[cols], m2[cols])
    assert (m1["gain.*.p"] / m1["gain.*.q"] > 1).all() and (m1["gain.*.p"] / m1["gain.*.q"] < 2).all()


def test_resume_continues_the_study_instead_of_restarting(tmp_path):
    d = {**L_PROBLEM, "trials": 4}
    out = tmp_path / "o"
    first = run_tune(TuneDef.from_dict(d), out, validate=False, echo=quiet).trials
    more = run_tune(TuneDef.from_dict(d), out, trials=7, validate=False, echo=quiet).trials
    assert list(more["number"]) == list(range(7)) and (more["state"] == "COMPLETE").all()
    pd.testing.assert_frame_equal(more.iloc[:4][["gain.*.L", "value:rms_e_roll.mean"]],
                                  first[["gain.*.L", "value:rms_e_roll.mean"]])
    # the continuation is new trials, not a replay of the first ones
    assert not set(more["gain.*.L"].iloc[4:]) & set(first["gain.*.L"])
    # a rerun with nothing left to do adds nothing
    same = run_tune(TuneDef.from_dict(d), out, trials=7, validate=False, echo=quiet).trials
    assert len(same) == 7
    # another definition in the same storage is refused
    with pytest.raises(UserError, match="different tuning definition"):
        run_tune(TuneDef.from_dict({**d, "seed": 5}), out, validate=False, echo=quiet)


def _tune_cmd(*args):
    return [sys.executable, "-m", "quadsmc.cli", "tune", *map(str, args)]


@pytest.mark.slow
def test_ctrl_c_keeps_finished_trials_and_the_same_command_continues(tmp_path):
    f = write_toml(tmp_path / "t.toml", {**L_PROBLEM, "trials": 400})
    out = tmp_path / "o"
    url = f"sqlite:///{out / 'study.db'}"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(_tune_cmd(f, "--out", out, "--no-validate", "-q"), cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    done = 0
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.3)
        if (out / "study.db").exists():
            try:
                done = sum(t.state.name == "COMPLETE" for t in study_trials(url, "lproblem"))
            except Exception:  # noqa: BLE001 - the study may not exist yet
                done = 0
            if done >= 3:
                break
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert b"run the same command again" in err
    kept = [t for t in study_trials(url, "lproblem") if t.state.name == "COMPLETE"]
    assert len(kept) >= 3
    assert (out / "trials.parquet").exists()
    target = len(kept) + 2
    r = subprocess.run(_tune_cmd(f, "--out", out, "--no-validate", "-q", "--trials", target),
                       cwd=tmp_path, env=env, capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode()
    after = study_trials(url, "lproblem")
    complete = [t for t in after if t.state.name == "COMPLETE"]
    assert len(complete) == target
    assert {t.number for t in kept} <= {t.number for t in complete}   # nothing redone
    assert sum(t.state.name == "RUNNING" for t in after) == 0


@pytest.mark.slow
def test_two_processes_on_one_sqlite_complete_the_trials_exactly(tmp_path):
    d = {**L_PROBLEM, "trials": 40, "scenarios": {**L_PROBLEM["scenarios"], "n": 64}}
    f = write_toml(tmp_path / "t.toml", d)
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    procs = [subprocess.Popen(_tune_cmd(f, "--storage", url, "--out", tmp_path / f"o{i}",
                                        "--no-validate", "-q", "--threads", 1),
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    trials = study_trials(url, "lproblem")
    assert len(trials) == 40                                     # none lost, none extra
    assert sorted(t.number for t in trials) == list(range(40))   # none duplicated
    assert all(t.state.name == "COMPLETE" for t in trials)
    pids = {t.user_attrs["process"]["pid"] for t in trials}
    assert pids <= {p.pid for p in procs}
    assert len(pids) == 2, "both processes ran trials"
    # each process's table lists the whole shared study
    for i in range(2):
        assert len(pd.read_parquet(tmp_path / f"o{i}" / "trials.parquet")) == 40


# --------------------------------------------------------------------------
# outputs: trials, figures, best.toml, validation
# --------------------------------------------------------------------------
def test_best_toml_with_params_reproduces_the_best_score_exactly(tmp_path):
    f = write_toml(tmp_path / "t.toml", {**MULTI, "objectives": MULTI["objectives"][:1],
                                         "sampler": "tpe", "trials": 6})
    out = tmp_path / "o"
    r = invoke("tune", f, "--out", out, "-q", "--no-validate")
    assert r.exit_code == 0, r.output
    trials = pd.read_parquet(out / "trials.parquet")
    best = trials.loc[trials[trials["feasible"]]["value:rms_e_late_*.p90"].idxmin()]
    text = (out / "best.toml").read_text()
    assert '"gain.*.L" = ' in text and '"control.switching" = "' in text
    # the scenario set as a sweep file, run with the best gains read back
    res = tmp_path / "again.parquet"
    r = invoke("run", out / "scenarios.toml", "--params", out / "best.toml", "--out", res)
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(res)
    assert df["gain.yaw.L"].iloc[0] == best["gain.*.L"]
    cols = {c: df[c].to_numpy(float) for c in df.columns if c in quadsmc.core.layout.METRIC_NAMES}
    cols["success"] = df["success"].to_numpy(float)
    score = aggregate(np.max([np.where(np.isnan(cols[f"rms_e_late_{ch}"]), np.inf,
                                       cols[f"rms_e_late_{ch}"]) for ch in CHS], axis=0), "p90")
    assert score == best["value:rms_e_late_*.p90"]          # exactly, not approximately
    # --set still overrides the file; simulate and amplitude take it too
    r = invoke("amplitude", "--n", 2, "--set", "sim.horizon=0.2", "--params", out / "best.toml",
               "--set", "gain.roll.L=0.7", "--out", tmp_path / "amp.parquet")
    assert r.exit_code == 0, r.output
    amp = pd.read_parquet(tmp_path / "amp.parquet")
    assert (amp["gain.roll.L"] == 0.7).all() and (amp["gain.pitch.L"] == best["gain.*.L"]).all()
    r = invoke("simulate", "--params", out / "best.toml", "--set", "sim.horizon=0.1",
               "--no-plots", "--out", tmp_path / "sim")
    assert r.exit_code == 0, r.output


def test_several_objectives_write_front_figures_and_validation(tmp_path):
    out = tmp_path / "o"
    lines = []
    res = run_tune(TuneDef.from_dict(MULTI), out, echo=lines.append)
    for name in ("trials.parquet", "history.png", "pareto.png", "best.toml", "validation.csv",
                 "scenarios.toml", "study.db"):
        assert (out / name).exists(), name
    assert (out / "pareto.png").stat().st_size > 5000
    front = res.best
    assert front and all((out / "pareto" / f"trial-{k}.toml").exists() for k in front)
    # no front member is dominated by another feasible trial
    t = res.trials[(res.trials["state"] == "COMPLETE") & res.trials["feasible"]]
    v = t[["value:rms_e_late_*.p90", "value:tv_u_*.median"]].to_numpy()
    for k in front:
        a = t[t["number"] == k][["value:rms_e_late_*.p90", "value:tv_u_*.median"]].to_numpy()[0]
        assert not any((b <= a).all() and (b < a).any() for b in v)
    val = pd.read_csv(out / "validation.csv")
    assert val["candidate"].iloc[0] == "defaults" and len(val) == 1 + min(len(front), 8)
    assert (val["held_out_n"] == 12).all() and (val["tuning_n"] == 8).all()
    for tag in ("tuning", "held_out"):
        for r in val.itertuples():
            lo, hi = wilson_interval(getattr(r, f"{tag}_success"), getattr(r, f"{tag}_n"))
            assert getattr(r, f"{tag}_success_lo95") == pytest.approx(lo)
            assert getattr(r, f"{tag}_success_hi95") == pytest.approx(hi)
    np.testing.assert_allclose(val["gap:tv_u_*.median"],
                               val["held_out:tv_u_*.median"] - val["tuning:tv_u_*.median"])
    text = "\n".join(lines)
    assert "held-out" in text and "gap" in text and "Wilson" in text
    assert "kernel" in text and "Optuna" in text
    # best.toml holds the validation's choice: not beaten on every held-out objective by
    # another candidate, and of those the best on the first (both minimised here)
    cand = val[val["candidate"] != "defaults"]
    objs = ["held_out:rms_e_late_*.p90", "held_out:tv_u_*.median"]
    undominated = [r for _, r in cand.iterrows()
                   if not any((o[objs] <= r[objs]).all() and (o[objs] < r[objs]).any()
                              for _, o in cand.iterrows())]
    want = min(undominated, key=lambda r: (r[objs[0]], r["trial"]))["trial"]
    assert res.chosen == want
    best_text = (out / "best.toml").read_text()
    assert f"(trial {want})" in best_text and "held-out validation's choice" in best_text
    assert any(f"best.toml: trial {want} (the held-out validation's choice" in x for x in lines)
    # every recorded metric a candidate made worse than the defaults is said, by name
    base = val[val["candidate"] == "defaults"].iloc[0]
    for r in val[val["candidate"] != "defaults"].itertuples():
        line = next(x for x in lines if x.startswith(f"{r.candidate}: ") and "defaults" in x)
        mine = val[val["candidate"] == r.candidate].iloc[0]
        for col, name in (("held_out:tv_u_roll.p50", "tv_u_roll.p50"),
                          ("held_out:rms_e_late_roll.p50", "rms_e_late_roll.p50")):
            assert (f"{name} " in line) == bool(mine[col] > base[col]), (line, col)
    study = optuna.load_study(study_name=MULTI["name"], storage=f"sqlite:///{out / 'study.db'}")
    assert study.metric_names == ["rms_e_late_*.p90", "tv_u_*.median"]   # Optuna's own tools name them


def test_tuning_figures_carry_units(tmp_path, monkeypatch):
    from quadsmc.figures import plots
    from quadsmc.figures import tuning as tuning_figures
    tdef = TuneDef.from_dict(MULTI)
    res = run_tune(tdef, tmp_path / "o", echo=lambda line: None)
    seen = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, fmt=("png",): seen.append(fig) or [])
    tuning_figures.history_figure(tdef, res.trials, {}, tmp_path / "h")
    tuning_figures.pareto_figure(tdef, res.trials, res.best, {}, tmp_path / "p")
    labels = [a.get_ylabel() for a in seen[0].axes] + [seen[1].axes[0].get_xlabel(),
                                                        seen[1].axes[0].get_ylabel()]
    # rms_e_late_*: rad for the angles, m for altitude; tv_u_*: N·m/s and N/s
    assert labels[0].startswith("rms_e_late_*.p90 [rad | m]")
    assert labels[1].startswith("tv_u_*.median [N·m/s | N/s]")
    assert labels[2].startswith("rms_e_late_*.p90 [rad | m]")


def test_cmaes_and_random_samplers_run(tmp_path):
    for s in ("cmaes", "random"):
        if s == "cmaes":
            pytest.importorskip("cmaes")
        res = run_tune(TuneDef.from_dict({**L_PROBLEM, "trials": 5, "sampler": s}),
                       tmp_path / s, validate=False, echo=quiet)
        assert (res.trials["state"] == "COMPLETE").sum() == 5


def test_a_trial_where_every_scenario_diverges_is_a_bad_score(tmp_path):
    d = {**L_PROBLEM, "trials": 3, "sampler": "random",
         "params": {"gain.*.L": {"low": 0.3, "high": 1.0}},
         "scenarios": {"n": 4, "seed": 1, "base": {"sim.horizon": 2.0, "gain.*.lambda1": 0.1},
                       "vary": {"dist.*.amplitude": {"dist": "uniform", "low": 40.0, "high": 50.0}}},
         "objectives": [{"metric": "rms_e_late_roll", "aggregate": "p95", "direction": "minimize"},
                        {"metric": "success", "aggregate": "rate", "direction": "maximize"}]}
    res = run_tune(TuneDef.from_dict(d), tmp_path / "o", validate=True, echo=quiet)
    t = res.trials
    assert (t["state"] == "COMPLETE").all() and (t["diverged.rate"] == 1.0).all()
    assert (t["value:rms_e_late_roll.p95"] == PENALTY).all() and (t["value:success.rate"] == 0).all()
    assert math.isinf(t["rms_e_late_roll.p95"].iloc[0])


# --------------------------------------------------------------------------
# pieces
# --------------------------------------------------------------------------
def test_wilson_interval_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for k, n in ((0, 10), (3, 10), (10, 10), (531, 1000), (1, 7)):
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_aggregates_treat_undefined_as_worst():
    v = np.array([1.0, 2.0, np.nan, 4.0])
    assert aggregate(v, "mean") == math.inf
    assert aggregate(v, "p25") == pytest.approx(np.quantile([1, 2, 4, 1e300], 0.25))
    assert aggregate(v, "p95") == math.inf
    assert aggregate(v, "median", worst=-math.inf) == pytest.approx(1.5)
    assert aggregate(np.array([0.0, 1.0, 1.0, 0.0]), "rate") == 0.5
    assert aggregate(np.array([3.0, 1.0]), "p50") == 2.0


def test_success_column_is_the_sweep_results_success():
    table = quadsmc.make_table(6, {"dist.*.amplitude": [0, 2, 6, 9, 12, 15], "sim.horizon": 6.0})
    m = quadsmc.run_table(table).metrics
    from quadsmc.study.definition import SweepDef
    from quadsmc.study.sampling import Uniform
    d = SweepDef(name="x", n=1, vary=(("dist.roll.amplitude", Uniform(0, 1)),))
    np.testing.assert_array_equal(metric_arrays(m)["success"].astype(bool),
                                  result_frame(d, 0, table, m)["success"].to_numpy())


def test_p_and_q_are_tuned_as_pairs_that_keep_the_rule():
    tdef = TuneDef.from_dict(MULTI)
    pq = [p for p in tdef.params if p.kind == "pq"][0]
    pairs = [tuple(map(int, c.split("/"))) for c in pq.choices]
    assert pairs and all(1 < p / q < 2 for p, q in pairs)
    assert (5, 3) in pairs and (9, 5) in pairs and (9, 7) in pairs and (5, 5) not in pairs


def test_shipped_tune_file_parses():
    tdef = TuneDef.from_toml(ROOT / "sweeps" / "tune.toml")
    assert tdef.sampler_kind == "nsga2" and len(tdef.objectives) == 2 and tdef.constraints
    assert {p.kind for p in tdef.params} == {"float", "pq", "choices"}
    Scorer(tdef).check_ranges()


# --------------------------------------------------------------------------
# bad input: one line, exit code 2, nothing written
# --------------------------------------------------------------------------
def _bad(d, path, value):
    d = copy.deepcopy(d)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


P = ("params",)
BAD = [
    (_bad(L_PROBLEM, P, {"gain.*.Lx": {"low": 1, "high": 2}}), "did you mean gain.*.L"),
    (_bad(L_PROBLEM, P, {"gain.*.L": {"low": 3.0, "high": 1.0}}), "needs low < high"),
    (_bad(L_PROBLEM, P, {"gain.*.L": {"low": -1.0, "high": 1.0}}),
     "low -1 breaks the parameter's rule (> 0 and finite)"),
    (_bad(L_PROBLEM, P, {"gain.*.L": {"low": 0.0, "high": 1.0, "log": True}}), "log range needs low > 0"),
    (_bad(L_PROBLEM, P, {"gain.*.p": {"odd": True, "low": 1, "high": 3}}), "1 < p/q < 2"),
    (_bad(L_PROBLEM, P, {"gain.*.p": {"odd": True, "low": 1, "high": 3},
                         "gain.*.q": {"odd": True, "low": 3, "high": 5}}), "no pair of the tuned p and q"),
    (_bad(L_PROBLEM, P, {"gain.*.p": {"low": 5, "high": 9}}), "odd = true"),
    (_bad(L_PROBLEM, P, {"control.switching": {"choices": ["sign", "bang"]}}), "cannot read 'bang'"),
    (_bad(L_PROBLEM, P, {"dist.*.amplitude": {"low": 0.0, "high": 1.0}}),
     "both tuned ([params]) and varied"),
    (_bad(L_PROBLEM, ("objectives",), [{"metric": "rms_e_rol", "aggregate": "mean",
                                         "direction": "minimize"}]),
     "'rms_e_rol' is not a metric column; did you mean rms_e_roll"),
    (_bad(L_PROBLEM, ("objectives",), []), "give at least one [[objectives]]"),
    (_bad(L_PROBLEM, ("objectives",), [{"metric": "tv_u_roll", "aggregate": "rate",
                                         "direction": "minimize"}]), "applies to success or diverged"),
    (_bad(L_PROBLEM, ("objectives",), [{"metric": "tv_u_roll", "aggregate": "p101",
                                         "direction": "minimize"}]), "must be mean, median"),
    (_bad(L_PROBLEM, ("objectives",), [{"metric": "tv_u_roll", "aggregate": "mean"}]),
     "direction: must be"),
    (_bad(L_PROBLEM, ("sampler",), "bayes"), "sampler: must be one of"),
]


@pytest.mark.parametrize("d, fragment", BAD)
def test_bad_definitions(tmp_path, d, fragment):
    f = write_toml(tmp_path / "t.toml", d)
    r = invoke("tune", f, "--out", tmp_path / "o")
    assert r.exit_code == 2, r.output
    assert fragment in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.toml"]


@pytest.mark.parametrize("args, fragment", [
    (["--storage", "sqlite:////nonexistent-dir/x/study.db"], "--storage sqlite:////nonexistent-dir"),
    (["--storage", "nosuchdb://host/db"], "cannot open"),
    (["--storage", "postgresql://user:secret@127.0.0.1:1/db"], "cannot open"),
    (["--params", "PARAMS"], "did you mean gain.roll.L"),
    (["--set", "gain.rol.L=3"], "did you mean gain.roll.L"),
])
def test_bad_options(tmp_path, args, fragment):
    f = write_toml(tmp_path / "t.toml", L_PROBLEM)
    (tmp_path / "p.toml").write_text('"gain.rol.L" = 3\n')
    args = [str(tmp_path / "p.toml") if a == "PARAMS" else a for a in args]
    r = invoke("tune", f, "--out", tmp_path / "o", *args)
    assert r.exit_code == 2, r.output
    assert fragment in r.output, r.output
    assert "secret" not in r.output
    assert len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml", "t.toml"]


def test_params_file_with_unknown_keys_on_every_command(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('"gain.roll.L" = 2.5\n[gain.roll]\nbetta = 3\n')
    for args in (["simulate", "--out", tmp_path / "s"], ["amplitude", "--n", 2, "--out", tmp_path / "a.parquet"],
                 ["run", ROOT / "sweeps" / "amplitude.toml", "--out", tmp_path / "r.parquet"],
                 ["compare", "--n", 2, "--out", tmp_path / "c.parquet"]):
        r = invoke(*args, "--params", p)
        assert r.exit_code == 2, (args, r.output)
        assert "gain.roll.betta" in r.output and "did you mean gain.roll.beta" in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.toml"]


def test_missing_optuna_is_a_clear_exit_2(tmp_path, monkeypatch):
    f = write_toml(tmp_path / "t.toml", L_PROBLEM)
    monkeypatch.setitem(sys.modules, "optuna", None)     # makes "import optuna" fail
    r = invoke("tune", f, "--out", tmp_path / "o")
    assert r.exit_code == 2 and "pip install 'quadsmc[tune]'" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.toml"]


def test_a_binding_constraint_keeps_the_best_feasible_and_tune_takes_params(tmp_path):
    d = {**L_PROBLEM, "trials": 14,
         "constraints": [{"metric": "rms_u_roll", "aggregate": "mean", "max": 0.05}]}
    f = write_toml(tmp_path / "t.toml", d)
    (tmp_path / "p.toml").write_text('"gain.*.beta" = 2.5\n')
    out = tmp_path / "o"
    r = invoke("tune", f, "--out", out, "-q", "--no-validate", "--params", tmp_path / "p.toml")
    assert r.exit_code == 0, r.output
    assert '"gain.yaw.beta" = 2.5' in (out / "scenarios.toml").read_text()
    t = pd.read_parquet(out / "trials.parquet")
    assert t["feasible"].any() and not t["feasible"].all()
    assert (t["feasible"] == (t["rms_u_roll.mean"] <= 0.05)).all()
    best = t.loc[t[t["feasible"]]["value:rms_e_roll.mean"].idxmin()]
    # the constraint binds: some infeasible trial scores better than the best feasible one
    assert (t[~t["feasible"]]["value:rms_e_roll.mean"] < best["value:rms_e_roll.mean"]).any()
    assert f'"gain.*.L" = {float(best["gain.*.L"])!r}' in (out / "best.toml").read_text()
    # Optuna saw the constraint (its samplers avoid infeasible regions)
    trial = study_trials(f"sqlite:///{out / 'study.db'}", "lproblem")[0]
    if hasattr(optuna.trial.Trial, "set_constraint"):
        assert any(k.startswith("constraints") for k in trial.system_attrs)


@pytest.mark.slow
def test_a_killed_run_leaves_no_trial_running_after_the_rerun(tmp_path):
    f = write_toml(tmp_path / "t.toml", {**L_PROBLEM, "trials": 400})
    out = tmp_path / "o"
    url = f"sqlite:///{out / 'study.db'}"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(_tune_cmd(f, "--out", out, "--no-validate", "-q"), cwd=tmp_path,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # the run may first compile its kernels, beside the rest of the slow tier on
    # the other core: minutes on a clean clone, so wait long, and say so if not
    deadline, done = time.time() + 600, 0
    while time.time() < deadline and done < 2 and proc.poll() is None:
        time.sleep(0.3)
        try:
            done = sum(t.state.name == "COMPLETE" for t in study_trials(url, "lproblem"))
        except Exception:  # noqa: BLE001 - the study may not exist yet
            done = 0
    proc.kill()                      # SIGKILL: no handler runs
    proc.wait(timeout=30)
    assert done >= 2, f"the tuning finished {done} trials before it was killed"
    kept = sum(t.state.name == "COMPLETE" for t in study_trials(url, "lproblem"))
    r = subprocess.run(_tune_cmd(f, "--out", out, "--no-validate", "-q", "--trials", kept + 1),
                       cwd=tmp_path, env=env, capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode()
    after = study_trials(url, "lproblem")
    assert sum(t.state.name == "COMPLETE" for t in after) == kept + 1
    assert not any(t.state.name == "RUNNING" for t in after)
