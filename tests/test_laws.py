"""User control laws (quadsmc.laws, SPEC §13): the law drivers against the
built-in drivers and against the NumPy reference.

* ``ntsmc`` of quadsmc/laws/examples.py computes what the built-in
  ``do_ntsmc`` computes, in its order of operations: the metrics must be the
  same bits on an amplitude-like table, swept and traced.
* ``super_twisting`` and ``integral_smc`` are held to independent NumPy
  transcriptions of their equations, written here with numpy's own cbrt,
  sqrt, sign and clip, run in quadsmc.oracle's closed loop, to
  test_reference.py's 1e-12; each comparison shows that a 1 % change of one
  gain is seen, so that agreement is not vacuous.

The law drivers run on the table's own option loops (the paper scenario's
none), not the session's all-loop specialisation: a law's drivers are
compiled per law, and the smallest specialisation compiles fastest; the
mask does not change a row's numbers (test_paths.py).
"""
import numpy as np
import pytest
from conftest import SESSION_PATHS

from quadsmc import laws, oracle
from quadsmc.core import layout as L
from quadsmc.core.blocked import table_paths
from quadsmc.engine.runner import run_table
from quadsmc.scenario.params import make_table

#: A state away from hover and every channel excited (test_reference.py's).
BUSY = {
    "init.phi": 0.12, "init.phi_dot": -0.3, "init.theta": -0.07,
    "init.theta_dot": 0.4, "init.psi": 0.2, "init.psi_dot": 0.25,
    "init.z": 13.0, "init.z_dot": -0.5, "dist.*.phase": 0.7,
    "control.derivative": "model",
}
from test_oracle import reference_traces  # the oracle's output in the kernel's trace layout

# one worker runs this file (--dist loadgroup): each law compiles once per session,
# not once in each worker that meets it first
pytestmark = pytest.mark.xdist_group("laws")


def amplitude_table(n=32, horizon=3.0):
    """The amplitude study's shape: one amplitude on every channel per row,
    from calm to past the paper's (some rows diverge)."""
    return make_table(n, {"dist.*.amplitude": np.linspace(0.0, 6.0, n),
                          "sim.horizon": horizon})


def test_ntsmc_law_is_bit_identical_to_the_builtin_on_the_amplitude_study():
    table = amplitude_table()
    builtin = run_table(table, paths=SESSION_PATHS).metrics
    assert 0 < builtin[:, L.M_DIVERGED].sum() < len(table)   # both kinds of row
    res = laws.run_table(table, "ntsmc", trace_rows=[3, 30], paths=table_paths(table))
    np.testing.assert_array_equal(res.metrics, builtin)
    swept = laws.run_table(table, "ntsmc", paths=table_paths(table)).metrics
    np.testing.assert_array_equal(swept, builtin)
    # a changed gain is a different run (the law's parameters reach it)
    vals = laws.law_table("ntsmc", len(table), {"gain.*.nt_L": 2.5})
    moved = laws.run_table(table, "ntsmc", vals, paths=table_paths(table)).metrics
    assert not np.array_equal(moved[:, L.M_CH + L.M_RMS_E], builtin[:, L.M_CH + L.M_RMS_E])


def _st_numpy(j, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """Super-twisting on the NTSMC surface (SPEC §13.4), in NumPy."""
    beta, k1, k2 = p
    v = x2 + dhat - rd
    s = (x1 - r) + np.sign(v) * np.abs(v) ** (5.0 / 3.0) / beta
    u = -(a + 0.6 * beta * np.cbrt(v) + ddhat - rdd
          + k1 * np.sqrt(np.abs(s)) * np.sign(s) - z[0]) / b
    return u, s, [z[0] - k2 * period * np.sign(s)]


def _ismc_numpy(j, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """Integral sliding mode with a boundary layer (SPEC §13.4), in NumPy."""
    c1, c0, gain, phi = p
    e1 = x1 - r
    v = x2 + dhat - rd
    s = v + c1 * e1 + c0 * z[0]
    u = -(a + ddhat - rdd + c1 * v + c0 * e1 + gain * np.clip(s / phi, -1.0, 1.0)) / b
    return u, s, [np.where(sat, z[0], z[0] + period * e1)]


def _worst(kernel, ref):
    """The largest norm-relative error of any signal over the run, and its name."""
    err = np.linalg.norm(kernel - ref, axis=-2)
    scale = np.linalg.norm(ref, axis=-2)
    rel = np.where(err == 0.0, 0.0, err / np.where(scale == 0.0, 1.0, scale))
    k = int(np.argmax(rel.max(axis=0)))
    return float(rel.max()), L.TRACE_NAMES[k]


@pytest.mark.parametrize("name, numpy_law, moved", [
    ("super_twisting", _st_numpy, "gain.*.st_k2"),
    # a second compile of a law (15-25 s cold): the slow tier; the fast tier
    # holds super_twisting, which checks the same interface against NumPy
    pytest.param("integral_smc", _ismc_numpy, "gain.*.is_c0", marks=pytest.mark.slow),
])
def test_shipped_law_matches_an_independent_numpy_implementation(name, numpy_law, moved):
    law = laws.resolve(name)
    table = make_table(3, {**BUSY, "sim.horizon": 0.25,
                           "dist.*.amplitude": [0.2, 0.6, 1.2],
                           "control.every": [1, 2, 1], "rotor.omega_max": [np.inf, np.inf, 622.0]})
    vals = laws.law_table(law, 3, {moved: [1.0, 1.3, 0.8]} if "k2" in moved else None)
    res = laws.run_table(table, law, vals, trace_rows=range(3), paths=table_paths(table))
    kernel = np.stack([res.traces[i] for i in range(3)])
    ref = reference_traces(oracle.simulate(table, law=(numpy_law, vals, law.state, law.observer)))
    err, where = _worst(kernel, ref)
    # test_reference.py's bound for the built-in laws over a short run (measured
    # here: 4e-15 and 1e-15; the third row's rotors clip, which freezes σ)
    assert err < 1e-12, f"{name}: kernel and NumPy disagree, worst signal {where}: {err:.2e}"
    # the comparison sees a 1 % change of one gain
    k = law.columns().index(moved.replace("*", "roll"))
    nudged = vals.copy()
    nudged[:, k::len(law.params)] *= 1.01
    off = reference_traces(oracle.simulate(table, law=(numpy_law, nudged, law.state, law.observer)))
    assert _worst(kernel, off)[0] > 1e3 * max(err, 1e-15)


# --------------------------------------------------------------------------
# bad input: one line each, before any sample runs
# --------------------------------------------------------------------------
def _law_file(tmp_path, body, name="mylaw.py"):
    f = tmp_path / name
    f.write_text("import math\nfrom quadsmc.laws import law\n\n" + body)
    return f


GOOD_SIG = "ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z"


def _one_line(excinfo, *words):
    text = str(excinfo.value)
    assert "\n" not in text, text
    for w in words:
        assert w in text, text
    return text


def test_a_missing_law_file_is_one_line(tmp_path):
    with pytest.raises(laws.LawError) as e:
        laws.resolve(f"{tmp_path}/nope.py:my")
    _one_line(e, "nope.py", "no such file")


def test_a_law_file_that_raises_on_import_is_one_line(tmp_path):
    f = _law_file(tmp_path, "x = 1 / 0\n")
    with pytest.raises(laws.LawError) as e:
        laws.resolve(f"{f}:my")
    _one_line(e, "raises on import", "ZeroDivisionError")


def test_a_name_the_file_does_not_declare_is_one_line(tmp_path):
    f = _law_file(tmp_path, f"@law('mine')\ndef mine({GOOD_SIG}):\n    return 0.0, 0.0, ()\n")
    with pytest.raises(laws.LawError) as e:
        laws.resolve(f"{f}:other")
    _one_line(e, "has no law other", "it declares mine")


@pytest.mark.parametrize("decl, words", [
    ("@law('w1')\ndef w1(ch, t, x1):\n    return 0.0, 0.0, ()\n", ["wrong signature", "15"]),
    ("@law('w2', state=5)\ndef w2(" + GOOD_SIG + "):\n    return 0.0, 0.0, ()\n",
     ["state size 5 out of range"]),
    ("@law('w3', state=-1)\ndef w3(" + GOOD_SIG + "):\n    return 0.0, 0.0, ()\n",
     ["state size -1 out of range"]),
    ("@law('w4', params=[('k', 1.0), ('k', 2.0)])\ndef w4(" + GOOD_SIG + "):\n"
     "    return 0.0, 0.0, ()\n", ["parameter k declared twice"]),
    ("@law('w5', params=[('L', 1.0)])\ndef w5(" + GOOD_SIG + "):\n    return 0.0, 0.0, ()\n",
     ["clashes with the built-in parameter gain.roll.L"]),
    ("@law('pid')\ndef w6(" + GOOD_SIG + "):\n    return 0.0, 0.0, ()\n",
     ["the name of a built-in law"]),
    ("@law('w7', params=[('k', -1.0, '-', 'pos')])\ndef w7(" + GOOD_SIG + "):\n"
     "    return 0.0, 0.0, ()\n", ["breaks its rule"]),
])
def test_a_bad_declaration_is_one_line(tmp_path, decl, words):
    f = _law_file(tmp_path, decl)
    with pytest.raises(laws.LawError) as e:
        laws.resolve(f"{f}:whatever")
    _one_line(e, *words)


def test_a_law_numba_cannot_compile_is_one_line_naming_it(tmp_path):
    f = _law_file(tmp_path, f"@law('uncompilable')\ndef uncompilable({GOOD_SIG}):\n"
                            "    return undefined_thing(x1), 0.0, ()\n")
    table = make_table(2, {"sim.horizon": 0.01})
    with pytest.raises(laws.LawError) as e:
        laws.run_table(table, f"{f}:uncompilable")
    text = _one_line(e, "law uncompilable", "numba cannot compile it", "undefined_thing")
    assert "Failed in" not in text


def test_a_law_returning_the_wrong_shape_is_one_line(tmp_path):
    f = _law_file(tmp_path, f"@law('shape', state=1)\ndef shape({GOOD_SIG}):\n"
                            "    return 0.0, 0.0, ()\n")
    with pytest.raises(laws.LawError) as e:
        laws.run_table(make_table(1, {"sim.horizon": 0.01}), f"{f}:shape")
    _one_line(e, "law shape", "returns", "tuple of its 1 state")


@pytest.mark.slow   # compiles a law of its own
def test_a_non_finite_u_ends_that_sample_as_diverged_and_the_study_goes_on():
    here = __import__("pathlib").Path(__file__).parent
    law = laws.resolve(f"{here / 'laws_for_tests.py'}:blows_up")
    assert law.origin.startswith("file:") and len(law.source_hash) == 64
    table = make_table(3, {"sim.horizon": 0.5})
    vals = laws.law_table(law, 3, {"gain.*.t_bad": [0.2, 1e9, 0.3]})
    res = laws.run_table(table, law, vals, trace_rows=[2], paths=table_paths(table))
    assert [res.status(i).name for i in range(3)] == ["LAW_NONFINITE", "FINISHED",
                                                      "LAW_NONFINITE"]
    np.testing.assert_allclose(res.law_nonfinite[[0, 2]], [0.2, 0.3])
    assert np.isnan(res.law_nonfinite[1])
    np.testing.assert_allclose(res.metrics[[0, 2], L.M_T_DIV], [0.201, 0.301])
    assert res.metrics[1, L.M_DIVERGED] == 0.0 and np.isfinite(res.metrics[1, L.M_CH + L.M_RMS_E])


def test_law_by_module_name_and_unknown_name(monkeypatch):
    monkeypatch.syspath_prepend(str(__import__("pathlib").Path(__file__).parent))
    law = laws.resolve("laws_for_tests:blows_up")
    assert law.name == "blows_up" and law.params[0].name == "t_bad"
    with pytest.raises(laws.LawError) as e:
        laws.resolve("no_such_law_anywhere")
    _one_line(e, "unknown", "super_twisting", "do_ntsmc")
    with pytest.raises(laws.LawError) as e:
        laws.resolve("no_such_module_xyz:law")
    _one_line(e, "no such module")


# --------------------------------------------------------------------------
# the law everywhere: quadsmc.simulate, quadsmc.run, quadsweep simulate/params
# --------------------------------------------------------------------------
def test_simulate_and_run_take_a_law_and_record_it():
    import pandas as pd

    import quadsmc
    over = {"sim.horizon": 0.5, "dist.roll.amplitude": 1.0, "gain.*.st_k1": 3.0}
    traj = quadsmc.simulate(over, law="super_twisting", every=50)
    rec = traj.frame.attrs["law"]
    assert rec["name"] == "super_twisting" and rec["origin"] == "module:quadsmc.laws.examples"
    assert len(rec["source_sha256"]) == 64 and rec["values"]["gain.yaw.st_k1"] == 3.0
    table = make_table(2, {"sim.horizon": 0.5, "dist.roll.amplitude": 1.0})
    vals = laws.law_table("super_twisting", 2, {"gain.*.st_k1": [3.0, 2.0]})
    direct = laws.run_table(table, "super_twisting", vals, paths=table_paths(table)).metrics
    assert traj.metrics["rms_e_roll"] == direct[0, L.METRIC_NAMES.index("rms_e_roll")]
    df = quadsmc.run(pd.DataFrame({"gain.*.st_k1": [3.0, 2.0], "sim.horizon": 0.5,
                                   "dist.roll.amplitude": 1.0}), law="super_twisting")
    np.testing.assert_array_equal(df["rms_e_roll"].to_numpy(),
                                  direct[:, L.METRIC_NAMES.index("rms_e_roll")])
    assert df["gain.pitch.st_k1"].tolist() == [3.0, 2.0] and df.attrs["law"]["state"] == 1
    assert df["t_law_nonfinite"].isna().all()
    # a built-in law by name is control.kind
    pid = quadsmc.simulate({"sim.horizon": 0.5}, law="pid", every=50)
    same = quadsmc.simulate({"sim.horizon": 0.5, "control.kind": "pid"}, every=50)
    np.testing.assert_array_equal(list(pid.metrics.values()), list(same.metrics.values()))


def test_quadsweep_simulate_and_params_take_a_law(tmp_path):
    import json

    import pyarrow.parquet as pq
    from conftest import one_line_refusal
    from typer.testing import CliRunner

    from quadsmc.cli import app
    run = CliRunner()
    r = run.invoke(app, ["params", "--law", "integral_smc", "is_c0"], catch_exceptions=False)
    assert r.exit_code == 0 and "gain.alt.is_c0" in r.output and "law integral_smc" in r.output
    out = tmp_path / "sim"
    r = run.invoke(app, ["simulate", "--law", "integral_smc", "--set", "gain.*.is_L=3",
                         "--set", "sim.horizon=0.5", "-o", str(out), "-q"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    meta = json.loads(pq.read_schema(out / "trajectory.parquet").metadata[b"quadsmc"])
    assert meta["law"]["name"] == "integral_smc" and meta["law"]["values"]["gain.roll.is_L"] == 3.0
    for args, words in (
            (["--law", f"{tmp_path}/none.py:x"], "no such file"),
            (["--law", "integral_smc", "--set", "gain.*.is_L=-1"], "gain.roll.is_L: must be > 0"),
            (["--law", "nonesuch"], "law nonesuch: unknown")):
        r = run.invoke(app, ["simulate", *args, "-o", str(tmp_path / "x")])
        one_line_refusal(r, words)
        assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------
# sweeps: amplitude --law, a sweep file naming its law file, the Dask backend
# --------------------------------------------------------------------------
def _sweep_direct(df, law, own):
    """The metrics laws.run_table gives the rows of a sweep's result frame."""
    amps = {f"dist.{ch}.amplitude": df[f"dist.{ch}.amplitude"].to_numpy() for ch in L.CHANNELS}
    table = make_table(len(df), {**amps, "sim.horizon": float(df["sim.horizon"].iloc[0])})
    return laws.run_table(table, law, laws.law_table(law, len(df), own),
                          paths=table_paths(table)).metrics


def test_a_sweep_runs_a_law_and_records_it(tmp_path):
    import pyarrow.parquet as pq

    import quadsmc.results.files as result_files
    from quadsmc.study.builtin import amplitude
    from quadsmc.study.sweep import sweep
    d = amplitude(n=24, seed=3, base={"sim.horizon": 0.5, "gain.*.is_L": 3.0}, law="integral_smc")
    df = sweep(d, chunk_size=10)
    k = L.METRIC_NAMES.index("rms_e_roll")
    np.testing.assert_array_equal(df["rms_e_roll"].to_numpy(),
                                  _sweep_direct(df, "integral_smc", {"gain.*.is_L": 3.0})[:, k])
    rec = d.to_dict()
    assert rec["law"] == "integral_smc" and rec["base"]["gain.yaw.is_L"] == 3.0
    assert len(rec["law_record"]["source_sha256"]) == 64
    assert d.digest != amplitude(n=24, seed=3, base={"sim.horizon": 0.5}, law="integral_smc").digest
    # the sweep file names its law file beside it; --set reaches the law's parameters
    (tmp_path / "mine.py").write_text((__import__("pathlib").Path(__file__).parent
                                       / "laws_for_tests.py").read_text())
    (tmp_path / "s.toml").write_text(
        'name = "s"\nn = 6\nlaw = "mine.py:blows_up"\n[base]\n"sim.horizon" = 0.3\n'
        '[vary."dist.*.amplitude"]\ndist = "uniform"\nlow = 0.0\nhigh = 1.0\n')
    from typer.testing import CliRunner

    from quadsmc.cli import app
    out = tmp_path / "s.parquet"
    r = CliRunner().invoke(app, ["run", str(tmp_path / "s.toml"), "--set", "gain.*.t_bad=0.1",
                                 "-o", str(out), "-q"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    got, meta = result_files.read_results(out)
    assert got["diverged"].all() and np.allclose(got["t_diverged"], 0.101)
    assert meta["sweep"]["law_record"]["name"] == "blows_up"
    assert pq.read_schema(out).metadata is not None
    assert (got["controller"] == "blows_up").all() and got["control.kind"].isna().all()
    np.testing.assert_allclose(got["t_law_nonfinite"], 0.1)    # the reason, in the file
    assert (got["gain.alt.t_bad"] == 0.1).all()


def test_the_dask_backend_runs_a_law_on_its_workers(tmp_path):
    """Tasks get the sweep's dict, law name included; the worker resolves the
    law (a module it imports, or a law file at the same path) and compiles or
    loads its drivers (a cluster of threads in this process, test_dask.py's
    fast form)."""
    distributed = pytest.importorskip("distributed")
    from typer.testing import CliRunner

    import quadsmc.results.files as result_files
    from quadsmc.cli import app
    from quadsmc.study.builtin import amplitude
    from quadsmc.study.sweep import sweep
    local = sweep(amplitude(n=20, seed=4, base={"sim.horizon": 0.3}, law="super_twisting"),
                  chunk_size=10)
    out = tmp_path / "d.parquet"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster):
        r = CliRunner().invoke(app, ["amplitude", "--law", "super_twisting", "--n", "20",
                                     "--seed", "4", "--set", "sim.horizon=0.3", "--backend",
                                     "dask", "--scheduler", cluster.scheduler_address,
                                     "--chunk-size", "10", "--quiet", "--out", str(out)],
                               catch_exceptions=False)
    assert r.exit_code == 0, r.output
    import pandas as pd
    df, meta = result_files.read_results(out)
    pd.testing.assert_frame_equal(df, local)
    assert meta["sweep"]["law"] == "super_twisting"


# --------------------------------------------------------------------------
# compiled once per law: the cache follows the law's source
# --------------------------------------------------------------------------
_PD = ('@law("pd_cache", params=[("kp_c", 16.0, "-", "pos", "")])\n'
       f"def pd_cache({GOOD_SIG}):\n"
       "    return -(a + 8.0 * (x2 + dhat - rd) + p[0] * (x1 - r)) / b, x1 - r, ()\n")


def test_the_same_law_file_finds_the_same_drivers_and_an_edited_one_new_ones(tmp_path):
    from quadsmc.laws.build import module_path
    one = laws.resolve(f"{_law_file(tmp_path, _PD, 'one.py')}:pd_cache")
    (tmp_path / "b").mkdir()
    two = laws.resolve(f"{_law_file(tmp_path / 'b', _PD, 'one.py')}:pd_cache")
    edited = laws.resolve(f"{_law_file(tmp_path, _PD.replace('8.0', '9.0'), 'two.py')}:pd_cache")
    assert one.origin != two.origin and one.source_hash == two.source_hash
    assert module_path(one)[0] == module_path(two)[0]
    assert edited.source_hash != one.source_hash
    assert module_path(edited)[0] != module_path(one)[0]


_CACHE_RUN = """
import sys
from quadsmc import laws
from quadsmc.scenario.params import make_table
from quadsmc.laws.build import drivers
law = laws.resolve(sys.argv[1])
laws.run_table(make_table(2, {"sim.horizon": 0.01}), law)
d = drivers(law)
print(sum(d._phase.stats.cache_hits.values()), sum(d._phase.stats.cache_misses.values()))
"""


@pytest.mark.slow
def test_an_unchanged_law_loads_from_the_cache_and_an_edited_one_compiles(tmp_path):
    """Real processes with an empty law cache: the first compiles the law's
    drivers, the second loads them, an edit of the file compiles again."""
    import os
    import subprocess
    import sys
    f = _law_file(tmp_path, _PD, "cached.py")
    env = {**os.environ, "QUADSMC_LAW_CACHE": str(tmp_path / "cache")}
    env.pop("QUADSMC_OPTION_LOOPS", None)

    def run():
        p = subprocess.run([sys.executable, "-c", _CACHE_RUN, f"{f}:pd_cache"], env=env,
                           capture_output=True, text=True, check=True)
        return tuple(int(x) for x in p.stdout.split()[-2:])
    assert run() == (0, 1)        # compiled
    assert run() == (1, 0)        # loaded
    f.write_text(f.read_text().replace("8.0", "9.0"))
    assert run() == (0, 1)        # the edit compiles once more
    assert run() == (1, 0)


def test_a_shipped_law_name_is_taken(tmp_path):
    f = _law_file(tmp_path, f"@law('super_twisting')\ndef st({GOOD_SIG}):\n    return 0.0, 0.0, ()\n")
    with pytest.raises(laws.LawError) as e:
        laws.resolve(f"{f}:st")
    _one_line(e, "super_twisting", "shipped")


# three law compiles (15 s each cold): the slow tier; the fast tier holds the
# interface to do_ntsmc bit for bit (test_ntsmc_law_is_bit_identical_...)
@pytest.mark.slow
@pytest.mark.parametrize("kind, twin, extra", [
    ("ntsmc_no_observer", "ntsmc_no_observer_twin", {}),
    ("linear_smc", "linear_smc_twin", {}),
    ("pid", "pid_twin", {"rotor.omega_max": 640.0, "control.every": 2}),
])
def test_the_other_builtin_laws_through_the_interface_are_bit_identical(kind, twin, extra):
    """The interface says what every built-in law says: each written as a
    law (quadsmc/laws/twins.py) gives its control.kind's metrics bit for bit
    (PID with clipping rotors, so that its anti-windup freeze runs)."""
    table = make_table(16, {"dist.*.amplitude": np.linspace(0.0, 4.0, 16), "sim.horizon": 2.0,
                            **extra})
    builtin = table.copy()
    builtin[:, L.GLOBAL_PARAMS.index("control.kind")] = L.CONTROLLERS.index(kind)
    want = run_table(builtin, paths=SESSION_PATHS).metrics
    got = laws.run_table(table, f"quadsmc.laws.twins:{twin}", trace_rows=[5],
                         paths=table_paths(table)).metrics
    if kind == "pid":
        assert want[:, L.M_SAT].max() > 0      # the freeze is exercised
    np.testing.assert_array_equal(got, want)


# --------------------------------------------------------------------------
# control.kind naming a law; compare, sweeps, tune and warmup under user laws.
# Every law here is one the tests above compile already (super_twisting,
# blows_up): these add no compile to the fast tier.
# --------------------------------------------------------------------------
@pytest.fixture(scope="session")
def st_law():
    """The shipped super-twisting law, compiled once for the session."""
    from quadsmc.laws.build import compile_law
    law = laws.resolve("super_twisting")
    compile_law(law)
    return law


HERE = __import__("pathlib").Path(__file__).parent


def _cli(*args):
    from typer.testing import CliRunner

    from quadsmc.cli import app
    return CliRunner().invoke(app, [str(a) for a in args])


def test_control_kind_naming_a_law_is_law(st_law, tmp_path):
    import pandas as pd
    from conftest import one_line_refusal

    import quadsmc
    from quadsmc.study.definition import SweepDef
    over = {"sim.horizon": 0.5, "dist.roll.amplitude": 1.0, "gain.*.st_k1": 3.0}
    by_kind = quadsmc.simulate({**over, "control.kind": "super_twisting"}, every=50)
    by_law = quadsmc.simulate(over, law=st_law, every=50)
    np.testing.assert_array_equal(list(by_kind.metrics.values()), list(by_law.metrics.values()))
    assert by_kind.frame.attrs["law"]["name"] == st_law.name
    df = pd.DataFrame({"control.kind": "super_twisting", "gain.*.st_k1": [3.0, 2.0],
                       "sim.horizon": 0.5})
    a, b = quadsmc.run(df), quadsmc.run(df.drop(columns="control.kind"), law=st_law)
    np.testing.assert_array_equal(a["rms_e_roll"], b["rms_e_roll"])
    assert (a["controller"] == "super_twisting").all() and a["control.kind"].isna().all()
    vary = {"dist.roll.amplitude": {"dist": "uniform", "low": 0.0, "high": 1.0}}
    one = SweepDef.from_dict({"name": "k", "n": 2, "vary": vary,
                              "base": {"control.kind": "super_twisting"}})
    two = SweepDef.from_dict({"name": "k", "n": 2, "vary": vary, "law": "super_twisting"})
    assert one.digest == two.digest and one.law == "super_twisting"
    # the command line: --set control.kind=<law> is --law; the two must agree
    r = _cli("simulate", "--set", "control.kind=super_twisting", "--set", "sim.horizon=0.2",
             "-o", tmp_path / "s", "-q")
    assert r.exit_code == 0, r.output
    for args, words in (
            (["simulate", "--law", "integral_smc", "--set", "control.kind=super_twisting"],
             "control.kind: names law super_twisting and --law"),
            (["simulate", "--law", "super_twisting", "--set", "control.kind=pid"],
             "control.kind: is set and law super_twisting runs instead"),
            (["simulate", "--set", "control.kind=nonesuch"], "control.kind: cannot read 'nonesuch': not a controller; known: ")):
        one_line_refusal(_cli(*args, "-o", tmp_path / "x"), words)
        assert not (tmp_path / "x").exists()
    with pytest.raises(Exception) as e:
        quadsmc.run(pd.DataFrame({"control.kind": ["super_twisting", "pid"]}))
    _one_line(e, "control.kind", "one law per call")


def test_compare_runs_user_laws_beside_builtin_ones_under_the_same_disturbances(st_law,
                                                                                tmp_path):
    """compare --controllers do_ntsmc,super_twisting,FILE:blows_up: sample i
    of every law sees the same amplitude; each law's rows are what the law
    alone gives them (built-in drivers, laws.run_table); the blowing-up
    law's rows diverged, with the reason in the file."""
    import pandas as pd
    from conftest import one_line_refusal

    import quadsmc.results.files as result_files
    f = HERE / "laws_for_tests.py"
    out = tmp_path / "c.parquet"
    r = _cli("compare", "--n", 6, "--controllers", f"do_ntsmc,super_twisting,{f}:blows_up",
             "--set", "sim.horizon=0.3", "--set", "gain.*.t_bad=0.1", "--set", "gain.*.st_k1=3",
             "-o", out, "-q")
    assert r.exit_code == 0, r.output
    df, _ = result_files.read_results(out)
    by = {k: g.reset_index(drop=True) for k, g in df.groupby("controller", observed=True)}
    assert list(by) == ["do_ntsmc", "super_twisting", "blows_up"]
    amp = by["do_ntsmc"]["dist.roll.amplitude"].to_numpy()
    for g in by.values():
        np.testing.assert_array_equal(g["dist.alt.amplitude"], amp)
    table = make_table(6, {"dist.*.amplitude": amp, "sim.horizon": 0.3})
    k = [L.METRIC_NAMES.index(m) for m in ("rms_e_roll", "tv_u_alt", "t_end")]
    want = run_table(table, paths=SESSION_PATHS).metrics[:, k]
    np.testing.assert_array_equal(by["do_ntsmc"][["rms_e_roll", "tv_u_alt", "t_end"]], want)
    vals = laws.law_table(st_law, 6, {"gain.*.st_k1": 3.0})
    want = laws.run_table(table, st_law, vals, paths=SESSION_PATHS).metrics[:, k]
    np.testing.assert_array_equal(by["super_twisting"][["rms_e_roll", "tv_u_alt", "t_end"]], want)
    assert by["blows_up"]["diverged"].all()
    np.testing.assert_allclose(by["blows_up"]["t_law_nonfinite"], 0.1)
    assert by["super_twisting"]["t_law_nonfinite"].isna().all()
    assert by["do_ntsmc"]["gain.roll.st_k1"].isna().all()
    assert pd.read_csv(tmp_path / "c-compare.csv")["controller"].tolist() == list(by)
    for ctl, words in (("do_ntsmc,nonesuch", "--controllers: unknown controller 'nonesuch'; known: "),
                       ("super_twisting,super_twisting", "name each controller once")):
        one_line_refusal(_cli("compare", "--n", 2, "--controllers", ctl, "-o",
                              tmp_path / "bad.parquet"), words)
        assert not (tmp_path / "bad.parquet").exists()


def test_the_laws_studies_run_compares_sweep(st_law):
    """python -m quadsmc.laws.studies is quadsweep compare's sweep: one frame per law."""
    from quadsmc.laws import studies
    frames = studies.amplitude(["do_ntsmc", "super_twisting"], n=4, horizon=0.3)
    amp = np.random.default_rng(0).uniform(0.0, 6.0, 4)      # the study's documented draws
    for df in frames.values():
        np.testing.assert_array_equal(df["dist.yaw.amplitude"], amp)
    assert (frames["super_twisting"]["controller"] == "super_twisting").all()


def test_a_sweep_varies_a_laws_own_parameters(st_law, tmp_path):
    from conftest import one_line_refusal

    import quadsmc.results.files as result_files
    sweep = tmp_path / "v.toml"
    text = ('name = "v"\nn = 3\nseed = 5\nlaw = "super_twisting"\n[base]\n"sim.horizon" = 0.3\n'
            '[vary."gain.*.st_k1"]\ndist = "grid"\nvalues = [1.0, 3.0]\n'
            '[vary."gain.roll.st_k2"]\ndist = "uniform"\nlow = LOW\nhigh = 3.0\n')
    sweep.write_text(text.replace("LOW", "1.0"))
    out = tmp_path / "v.parquet"
    r = _cli("run", sweep, "-o", out, "-q")
    assert r.exit_code == 0, r.output
    df, meta = result_files.read_results(out)
    assert "gain.alt.st_k1" in meta["varied"] and "gain.roll.st_k2" in meta["varied"]
    assert sorted(set(df["gain.pitch.st_k1"])) == [1.0, 3.0]
    k2 = np.random.default_rng(5).uniform(1.0, 3.0, 3)        # the sweep's documented draws
    np.testing.assert_array_equal(df["gain.roll.st_k2"], np.tile(k2, 2))
    assert (df["gain.pitch.st_k2"] == 2.2).all()             # the default, not varied
    own = {"gain.*.st_k1": df["gain.roll.st_k1"].to_numpy(),
           "gain.roll.st_k2": df["gain.roll.st_k2"].to_numpy()}
    table = make_table(len(df), {"sim.horizon": 0.3})
    want = laws.run_table(table, st_law, laws.law_table(st_law, len(df), own),
                          paths=SESSION_PATHS).metrics
    np.testing.assert_array_equal(df["rms_e_late_roll"],
                                  want[:, L.METRIC_NAMES.index("rms_e_late_roll")])
    sweep.write_text(text.replace("LOW", "-1.0"))
    one_line_refusal(_cli("run", sweep, "-o", tmp_path / "bad.parquet"),
                     "gain.roll.st_k2: must be > 0 and finite (a parameter of law super_twisting)")
    sweep.write_text(text.replace("LOW", "1.0"))
    one_line_refusal(_cli("run", sweep, "--set", "gain.roll.st_k2=2", "-o",
                          tmp_path / "bad.parquet"), "gain.roll.st_k2: is both fixed")
    assert not (tmp_path / "bad.parquet").exists()


def test_tune_tunes_a_laws_parameters(st_law, tmp_path):
    """A tune file naming its law tunes the law's parameter; a trial's score
    is the law's run on the scenario set at that value; best.toml runs again
    with --law."""
    pytest.importorskip("optuna")
    import pandas as pd
    from conftest import one_line_refusal
    text = ('name = "tl"\ntrials = 3\nsampler = "random"\nlaw = "super_twisting"\n'
            '[params."gain.*.st_k1"]\nlow = LOW\nhigh = 5.0\nlog = true\n'
            '[scenarios]\nn = 4\nseed = 1\n[scenarios.base]\n"sim.horizon" = 0.5\n'
            '[scenarios.vary."dist.*.amplitude"]\ndist = "uniform"\nlow = 0.0\nhigh = 2.0\n'
            '[[objectives]]\nmetric = "rms_e_late_roll"\naggregate = "mean"\n'
            'direction = "minimize"\n')
    f = tmp_path / "t.toml"
    f.write_text(text.replace("LOW", "0.5"))
    out = tmp_path / "o"
    r = _cli("tune", f, "--out", out, "-q", "--no-validate")
    assert r.exit_code == 0, r.output
    trials = pd.read_parquet(out / "trials.parquet")
    row = trials.iloc[0]
    assert 0.5 <= row["gain.*.st_k1"] <= 5.0
    amp = np.random.default_rng(1).uniform(0.0, 2.0, 4)
    table = make_table(4, {"dist.*.amplitude": amp, "sim.horizon": 0.5})
    m = laws.run_table(table, st_law, laws.law_table(st_law, 4, {"gain.*.st_k1": row["gain.*.st_k1"]}),
                       paths=SESSION_PATHS).metrics
    assert row["value:rms_e_late_roll.mean"] == pytest.approx(
        m[:, L.METRIC_NAMES.index("rms_e_late_roll")].mean(), rel=1e-12)
    assert '"gain.*.st_k1" = ' in (out / "best.toml").read_text()
    assert "--law super_twisting" in (out / "best.toml").read_text()
    r = _cli("run", out / "scenarios.toml", "--params", out / "best.toml", "-o",
             tmp_path / "again.parquet", "-q")
    assert r.exit_code == 0, r.output
    f.write_text(text.replace("LOW", "-1.0"))
    one_line_refusal(_cli("tune", f, "--out", tmp_path / "bad"),
                     "gain.roll.st_k1: low -1 breaks the rule of law super_twisting")
    assert not (tmp_path / "bad").exists()


def test_warmup_compiles_a_law_ahead(st_law):
    import json

    from conftest import one_line_refusal
    r = _cli("warmup", "--law", "super_twisting", "--json")
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)["laws"]
    assert [g["law"] for g in got] == ["super_twisting"] and set(got[0]["kernels"]) == {
        "_phase", "_run_traced"}
    one_line_refusal(_cli("warmup", "--law", "nonesuch"), "law nonesuch: unknown")
