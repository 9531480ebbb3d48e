"""What ended each sample of a study: the divergence test that fired, when
and on which channel (SPEC §7), counted by summarize."""
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import quadsmc
from quadsmc.cli import app
from quadsmc.core import layout as L

runner = CliRunner()

#: one scenario per divergence test, each built so that only that test can
#: fire: only the roll (pitch) axis disturbed past a tight angle limit; the
#: altitude 5 m below its set-point with a 0.3 m bound; an unstable yaw
#: observer (pole 10^4 1/s at dt = 0.01 s, past RK4's stability bound) with
#: the yaw angle, which no limit watches, off its reference; and one that holds
CASES = {
    "phi": ({"sim.max_angle": 0.02, "dist.roll.amplitude": 5.0}, 2, "roll"),
    "theta": ({"dist.pitch.amplitude": 80.0}, 3, "pitch"),
    "alt": ({"sim.max_alt_error": 0.3}, 4, "alt"),
    "non-finite": ({"sim.dt": 0.01, "dist.*.amplitude": 0.0, "init.psi": 0.5,
                    "gain.yaw.observer_pole": 1e4}, 1, "yaw"),
    "holds": ({"dist.*.amplitude": 0.0}, 0, None),
}


#: what every case shares (each case sets some of these itself)
COMMON = {"sim.horizon": 3.0, "sim.dt": 0.001, "sim.max_angle": math.pi / 2,
          "sim.max_alt_error": math.inf,
          "init.psi": 0.0, "gain.yaw.observer_pole": 5.0,
          **{f"dist.{c}.amplitude": 0.0 for c in L.CHANNELS}}


def scenario(case):
    over = dict(CASES[case][0])
    if "dist.*.amplitude" in over:
        a = over.pop("dist.*.amplitude")
        over.update({f"dist.{c}.amplitude": a for c in L.CHANNELS})
    return {**COMMON, **over}


@pytest.fixture(scope="module")
def ended():
    return quadsmc.run(pd.DataFrame([scenario(c) for c in CASES]))


def test_each_sample_records_the_test_that_fired_and_its_channel(ended):
    want_code = [c for _, c, _ in CASES.values()]
    want_ch = [np.nan if ch is None else float(L.CHANNELS.index(ch)) for _, _, ch in CASES.values()]
    assert ended["diverged_by"].tolist() == want_code
    np.testing.assert_array_equal(ended["diverged_channel"].to_numpy(), want_ch)
    assert ended["diverged"].tolist() == [c > 0 for c in want_code]
    assert [L.DIVERGENCE[c] for c in want_code[:4]] == [
        "|phi| >= sim.max_angle", "|theta| >= sim.max_angle", "|z - r_alt| > sim.max_alt_error",
        "non-finite state"]


@pytest.mark.parametrize("case", ["phi", "theta", "alt"])
def test_the_kernels_test_is_the_one_the_trace_heads_past(ended, case):
    # independent of the kernel's code: the trace-based judgement (the last two
    # recorded points extrapolated to t_diverged) names the same test and time
    from quadsmc.engine.runner import divergence_cause
    row = ended.iloc[list(CASES).index(case)]
    traj = quadsmc.simulate(scenario(case), every=1)
    assert traj.t_diverged == row["t_diverged"]
    judged = divergence_cause(traj.frame, traj.scenario, traj.t_diverged)   # no code given
    assert judged["criterion"] == L.DIVERGENCE[CASES[case][1]]
    assert judged["channel"] == CASES[case][2]
    assert traj.divergence["criterion"] == judged["criterion"]


def test_a_non_finite_state_names_its_channel(ended):
    traj = quadsmc.simulate(scenario("non-finite"), every=1)
    why = traj.divergence
    assert why["criterion"] == "non-finite state" and why["channel"] == "yaw"
    assert "on the yaw channel" in why["text"]
    last = traj.frame.iloc[-1]          # the last finite state: yaw far off, roll and pitch at 0
    assert abs(last["psi"]) > 1.0 and last["phi"] == 0.0 and last["theta"] == 0.0
    assert traj.t_diverged == ended["t_diverged"].iloc[3]


def test_summarize_counts_samples_by_the_test_that_ended_them(ended, tmp_path):
    s = quadsmc.summarize(ended)
    r = s.rates.iloc[0]
    assert [r["diverged_nonfinite"], r["diverged_phi"], r["diverged_theta"],
            r["diverged_alt"]] == [1, 1, 1, 1]
    assert "diverged_by" not in set(s.quantiles["metric"])       # a code, not a quantity
    f = quadsmc.save(ended, tmp_path / "r.parquet")
    out = runner.invoke(app, ["summarize", str(f)]).output
    line = next(x for x in out.splitlines() if x.startswith("diverged by:"))
    assert line == ("diverged by: non-finite state 1, |phi| >= sim.max_angle 1, "
                    "|theta| >= sim.max_angle 1, |z - r_alt| > sim.max_alt_error 1")
    r = runner.invoke(app, ["summarize", str(f), "--where", "diverged_by=4", "--json"])
    assert r.exit_code == 0, r.output
    import json
    assert json.loads(r.output)["rates"][0]["n"] == 1


def test_a_file_without_the_columns_says_so_and_counts_nothing(ended):
    old = ended.drop(columns=["diverged_by", "diverged_channel"])
    r = quadsmc.summarize(old).rates.iloc[0]
    assert all(math.isnan(r[c]) for c in ("diverged_phi", "diverged_nonfinite"))


# --------------------------------------------------------------------------
# rotor saturation (issue 28): counted per sample, in summarize and a sweep's end
# --------------------------------------------------------------------------
#: the paper vehicle lifts its weight at 622 rad/s a rotor; climbing 5 m to
#: its set-point asks for about 710 rad/s, so with a 640 rad/s limit
#: (thrust-to-weight 1.06) the climb is clipped, while with unbounded rotors
#: and small disturbances every speed stays inside [0, inf): no step is clipped
SAT_SWEEP = """
name = "sat"
n = 2
[base]
"sim.horizon" = 1.0
"init.z" = 5.0
"dist.*.amplitude" = 0.5
[vary."rotor.omega_max"]
dist = "grid"
values = [inf, 640.0]
"""


def test_the_sweeps_end_summary_and_summarize_count_the_saturated_samples(tmp_path):
    import json
    f = tmp_path / "sat.toml"
    f.write_text(SAT_SWEEP)
    out = tmp_path / "sat.parquet"
    r = runner.invoke(app, ["run", str(f), "--out", str(out)])
    assert r.exit_code == 0, r.output
    df = pd.read_parquet(out)
    limited = df["rotor.omega_max"].to_numpy() == 640.0
    assert (df["sat_fraction"][limited] > 0).all() and (df["sat_fraction"][~limited] == 0).all()
    assert "rotor-speed limit hit: 2 of 4 samples (50.0%;" in r.output      # the run's end
    assert "out of thrust: 2 (50.0%;" in r.output     # the climb asks for more than 640 rad/s
    r = runner.invoke(app, ["summarize", str(out), "--json"])
    rates = json.loads(r.output)["rates"][0]
    assert (rates["saturated"], rates["saturated_rate"]) == (2, 0.5)
    r = runner.invoke(app, ["summarize", str(out), "--by", "rotor.omega_max"])
    rows = [x.split() for x in r.output.splitlines()]
    at = next(i for i, x in enumerate(rows) if x[-4:] == ["saturated", "out", "of", "thrust"])
    assert rows[at + 1][0] == "640" and rows[at + 1][-4:] == ["2", "(100.0%)"] * 2
    # unbounded rotors: no ceiling, so no out-of-thrust count
    assert rows[at + 2][0] == "inf" and rows[at + 2][-3:] == ["0", "(0.0%)", "—"]


def test_out_of_thrust_counts_the_ceiling_not_the_floor():
    """Climbing 5 m under a 640 rad/s ceiling clips at the top (out of
    thrust); descending 5 m with a 600 rad/s floor (below the 622 rad/s
    hover speed) and no ceiling clips at the bottom only: both saturated,
    one out of thrust."""
    df = pd.DataFrame({"init.z": [5.0, 15.0], "rotor.omega_max": [640.0, np.inf],
                       "rotor.omega_min": [0.0, 600.0], "dist.*.amplitude": 0.5,
                       "sim.horizon": 1.0})
    out = quadsmc.run(df)
    assert (out["sat_fraction"] > 0).all()
    assert out["max_rotor_speed"].iloc[0] == 640.0 and out["max_rotor_speed"].iloc[1] < 622.0 + 50
    r = quadsmc.summarize(out).rates.iloc[0]
    assert (r["saturated"], r["out_of_thrust"], r["out_of_thrust_rate"]) == (2, 1, 0.5)
    no_speed = quadsmc.summarize(out.drop(columns=["max_rotor_speed"])).rates.iloc[0]
    assert math.isnan(no_speed["out_of_thrust"]) and no_speed["saturated"] == 2
    # unbounded rotors only: no ceiling to run into, so no count (not a 0)
    floor_only = quadsmc.summarize(out.iloc[[1]]).rates.iloc[0]
    assert floor_only["saturated"] == 1 and math.isnan(floor_only["out_of_thrust"])


def test_saturated_is_nan_for_a_file_that_does_not_record_it(ended):
    r = quadsmc.summarize(ended.drop(columns=["sat_fraction"])).rates.iloc[0]
    assert math.isnan(r["saturated"]) and math.isnan(r["saturated_rate"])
    assert quadsmc.summarize(ended).rates.iloc[0]["saturated"] == \
        int((ended["sat_fraction"] > 0).sum())


# --------------------------------------------------------------------------
# a wind the vehicle cannot hold against at its peak (issue 28): warned of,
# in one line, before any sample runs
# --------------------------------------------------------------------------
def _crazyflie_limit():
    """The horizontal air speed [m/s] at which the Crazyflie's full thrust
    just holds it still (closed form, from the preset's published values:
    (A H)² + (m g)² = (4 k Ω_max²)²)."""
    from quadsmc.scenario.vehicles import PRESETS
    p = PRESETS["crazyflie2"]
    full = 4 * p["vehicle.thrust_coeff"] * p["rotor.omega_max"] ** 2
    weight = p["vehicle.mass"] * 9.81
    return math.sqrt(full ** 2 - weight ** 2) / p["vehicle.drag_x"]


def _gusty(amplitude, **more):
    return {"vehicle.preset": "crazyflie2", "plant.drag": "on", "wind.speed": 3.0,
            "wind.gust.amplitude": amplitude, "wind.gust.start": 0.05,
            "wind.gust.duration": 0.1, "sim.horizon": 0.2, **more}


def test_a_gust_past_full_thrust_is_warned_of_and_one_just_inside_is_not():
    import warnings

    from quadsmc.scenario.params import Scenario
    limit = _crazyflie_limit()          # about 24.8 m/s: mean 3 m/s + a gust along it
    with pytest.warns(UserWarning, match=r"^wind: at its peak .*beyond full thrust") as got:
        Scenario(_gusty(limit - 3.0 + 0.2))
    assert len(got) == 1 and "\n" not in str(got[0].message)
    assert f"{limit + 0.2:.4g} m/s horizontal" in str(got[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Scenario(_gusty(limit - 3.0 - 0.2))
    # the mean wind alone past full thrust stays a refusal (SPEC §14)
    with pytest.raises(quadsmc.ParameterError, match="cannot hold against this wind"):
        Scenario(_gusty(0.0, **{"wind.speed": limit + 1.0}))


def test_turbulence_counts_three_sigma_and_a_tilt_past_the_limit_warns_too():
    from quadsmc.scenario.params import Scenario
    limit = _crazyflie_limit()
    # 3 sigma_u of given turbulence brings 3 m/s of mean wind past the limit
    sigma = (limit - 3.0 + 0.3) / 3.0
    with pytest.warns(UserWarning, match="3 sigma turbulence"):
        Scenario(_gusty(0.0, **{"wind.sigma_u": sigma, "wind.sigma_v": 0.0,
                                "wind.sigma_w": 0.0, "wind.length_u": 200.0,
                                "wind.length_v": 100.0, "wind.length_w": 50.0}))
    # unbounded rotors: a 10 m/s gust tilts the paper vehicle atan(0.25 * 10 / (0.468 g))
    want = math.atan(0.25 * 10.0 / (0.468 * 9.81))
    with pytest.warns(UserWarning, match=f"tilt of {want:.4g} rad, at or past sim.max_angle"):
        Scenario({"plant.drag": "on", "wind.gust.amplitude": 10.0, "wind.gust.start": 0.05,
                  "wind.gust.duration": 0.1, "sim.horizon": 0.2, "sim.max_angle": 0.45})


def test_a_sweep_warns_once_before_any_sample_runs(monkeypatch):
    from quadsmc.study import sweep as study
    from quadsmc.study.definition import SweepDef
    limit = _crazyflie_limit()
    base = {k: v for k, v in _gusty(0.0).items() if k != "wind.gust.amplitude"}
    defn = SweepDef.from_dict({"name": "gusts", "n": 3, "base": base,
                               "vary": {"wind.gust.amplitude": {
                                   "dist": "grid", "values": [0.0, 5.0, limit, limit + 2.0]}}})

    def first_chunk(*args, **kw):
        raise RuntimeError("a sample ran")
    monkeypatch.setattr(study, "chunk_frame", first_chunk)
    with pytest.warns(UserWarning) as got, pytest.raises(RuntimeError, match="a sample ran"):
        study.sweep(defn)
    texts = [str(w.message) for w in got if str(w.message).startswith("wind:")]
    assert len(texts) == 1 and "in 6 of 12 samples (first: sample 6)" in texts[0]


def test_simulate_prints_the_warning_as_one_line_and_runs(tmp_path):
    r = runner.invoke(app, ["simulate", "--out", str(tmp_path / "run"), "-q",
                            *[f"--set={k}={v}" for k, v in _gusty(_crazyflie_limit()).items()]])
    assert r.exit_code == 0, r.output
    lines = [x for x in r.output.splitlines() if x.startswith("warning: wind: at its peak")]
    assert len(lines) == 1 and (tmp_path / "run" / "trajectory.parquet").exists()
