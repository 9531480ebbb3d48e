"""The drivers are compiled per option-path mask (core/blocked.py): a study
compiles only the option loops its rows use. Which loop a parameter needs is
stated here from the parameters' meaning (SPEC §10), not read from the kernel;
a specialisation never changes a row's numbers; a mask that leaves out a loop
the table needs is refused."""
import json
import subprocess
import sys

import numpy as np
import pytest

from quadsmc.core import blocked as B
from quadsmc.core import layout as L
from quadsmc.engine.runner import run_table
from quadsmc.scenario.params import make_table

H = {"sim.horizon": 0.2}

#: a moved parameter -> the one option loop it needs (SPEC §10)
NEEDS = {
    "POW": {"gain.roll.p": 7.0, "gain.roll.q": 5.0},                      # p/q != 5/3: the general sig-power
    "TANH": {"control.switching": "tanh"},
    "NOISE": {"noise.angle_std": 1e-4},
    "MATCHED": {"dist.pitch.matched_amplitude": 0.3},
    "HARM2": {"dist.yaw.amplitude2": 0.2},
    "DNOISE": {"dist.alt.noise_std": 0.1},
    "STEP": {"dist.roll.step": 0.5},
    "BASELINE": {"control.kind": "pid"},
    "LAG": {"rotor.time_constant": 0.01},
    "REF": {"ref.alt.kind": "sine"},
    "POS": {"control.position": "on"},
    "WIND": {"plant.drag": "on", "wind.speed": 3.0, "wind.w20": 7.7},     # Dryden turbulence
}
#: moved parameters that need no option loop: they change numbers the paper
#: path already computes
NONE = [{"dist.roll.amplitude": 3.0}, {"plant.drag": "on"}, {"control.switching": "sat"},
        {"control.kind": "ntsmc_no_observer"}, {"plant.ixx_scale": 1.2},
        {"plant.drag": "on", "wind.speed": 3.0, "wind.vertical": -1.0}]   # a steady wind: rows set at init


def _row(over):
    return make_table(1, {**H, **over})


def test_the_paper_scenario_needs_no_option_loop():
    assert B.table_paths(_row({})) == (False,) * L.N_PATHS
    for over in NONE:
        assert B.path_names(B.table_paths(_row(over))) == (), over


@pytest.mark.parametrize("path", L.BLOCK_PATHS)
def test_each_option_needs_its_own_loop(path):
    # the position loop sets the roll and pitch references: it needs REF too
    want = ("REF", "POS") if path == "POS" else (path,)
    assert B.path_names(B.table_paths(_row(NEEDS[path]))) == want


def test_every_path_is_covered_here():
    assert set(NEEDS) == set(L.BLOCK_PATHS)


def test_a_table_needs_the_union_of_its_rows():
    t = np.concatenate([_row({}), _row(NEEDS["LAG"]), _row(NEEDS["BASELINE"])])
    assert B.path_names(B.table_paths(t)) == ("BASELINE", "LAG")


ALL = (True,) * L.N_PATHS


@pytest.fixture
def used(monkeypatch):
    """The default: each table on the loops it uses (conftest sets ``all``)."""
    monkeypatch.delenv("QUADSMC_OPTION_LOOPS", raising=False)


def test_a_wider_mask_gives_the_same_bits_on_the_paper_path(used):
    """The fast tier's form of the next test: rows that need no option loop,
    on their own mask (the paper path's specialisation, which the amplitude
    study's warm-up in test_warm.py compiles too) and on the one with every
    loop, swept and traced: identical metrics and traces, NaN-aware."""
    rows = np.concatenate([_row({"dist.roll.amplitude": 2.0}), _row(NONE[1]),
                           _row({"control.kind": "ntsmc_no_observer", "dist.alt.amplitude": 1.0})])
    assert B.path_names(B.table_paths(rows)) == ()
    own = run_table(rows, trace_rows=[1])
    wide = run_table(rows, trace_rows=[1], paths=ALL)
    assert np.array_equal(own.metrics, wide.metrics, equal_nan=True)
    assert np.array_equal(own.traces[1], wide.traces[1], equal_nan=True)


@pytest.mark.slow
def test_a_wider_mask_gives_the_same_bits(used):
    """compare's rows on compare's own mask (BASELINE: one specialisation
    more for the session) and on the one with every loop, swept and traced:
    identical metrics and traces, NaN-aware. The paper row alone runs on a
    mask that it does not need."""
    rows = np.concatenate([_row({"dist.roll.amplitude": 2.0}), _row(NEEDS["BASELINE"]),
                           _row({"control.kind": "linear_smc", "dist.alt.amplitude": 1.0}),
                           _row({"control.kind": "ntsmc_no_observer"})])
    assert B.path_names(B.table_paths(rows)) == ("BASELINE",)
    own = run_table(rows, trace_rows=[1])
    wide = run_table(rows, trace_rows=[1], paths=ALL)
    assert np.array_equal(own.metrics, wide.metrics, equal_nan=True)
    assert np.array_equal(own.traces[1], wide.traces[1], equal_nan=True)
    paper = run_table(rows[:1], paths={"BASELINE"}).metrics
    assert np.array_equal(paper, own.metrics[:1], equal_nan=True)


def test_the_all_setting_compiles_every_loop(monkeypatch):
    from quadsmc.engine.runner import option_paths
    from quadsmc.errors import UserError
    monkeypatch.setenv("QUADSMC_OPTION_LOOPS", "all")
    assert option_paths(_row({})) == ALL
    monkeypatch.setenv("QUADSMC_OPTION_LOOPS", "used")
    assert option_paths(_row(NEEDS["LAG"])) == B.table_paths(_row(NEEDS["LAG"]))
    monkeypatch.setenv("QUADSMC_OPTION_LOOPS", "some")
    with pytest.raises(UserError, match="QUADSMC_OPTION_LOOPS: must be 'used' or 'all'"):
        option_paths(_row({}))


def test_a_mask_that_leaves_out_a_needed_loop_is_refused():
    """Refused before anything runs (or compiles)."""
    with pytest.raises(ValueError, match="needs the option loop.*LAG"):
        run_table(_row(NEEDS["LAG"]), paths=set())
    with pytest.raises(ValueError, match="needs the option loop.*BASELINE"):
        run_table(_row(NEEDS["BASELINE"]), trace_rows=[0], paths={"LAG"})
    with pytest.raises(ValueError, match="unknown option path.*NOPE"):
        run_table(_row({}), paths={"NOPE"})
    with pytest.raises(ValueError, match=f"expected {L.N_PATHS} flags"):
        run_table(_row({}), paths=(True, False))


def test_a_study_passes_its_mask_to_every_chunk(used, monkeypatch, tmp_path):
    """compare in one-sample chunks: a chunk of do_ntsmc rows alone would need
    no loop, yet every chunk runs on the study's BASELINE mask (one compiled
    specialisation for the study). Recorded at run_table, then run on the
    session's all-loop specialisation to compile nothing new."""
    from quadsmc.study.builtin import compare
    from quadsmc.study.sweep import run_sweep
    defn = compare(n=2, base=H)
    assert B.path_names(defn.paths()) == ("BASELINE",)
    simulate = sys.modules["quadsmc.engine.runner"]     # the module (quadsmc.engine.runner is a function)
    seen, real = [], simulate.run_table

    def spy(table, **kw):
        seen.append((B.table_paths(table), kw.get("paths")))
        return real(table, **{**kw, "paths": ALL})
    monkeypatch.setattr(simulate, "run_table", spy)
    run_sweep(defn, tmp_path / "c.parquet", chunk_size=1)
    assert len(seen) == defn.n_total == 8
    assert {own for own, _ in seen} == {(False,) * L.N_PATHS, defn.paths()}
    assert {p for _, p in seen} == {defn.paths()}


_FRESH = r"""
import json
from numba.core import event
from quadsmc.scenario.params import make_table
from quadsmc.engine.runner import run_table
with event.install_recorder("numba:compile") as rec:
    run_table(make_table(2, {"sim.horizon": 0.05}), trace_rows=[0])
names = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
                if e.is_start and "dispatcher" in e.data})
print(json.dumps(names))
"""


@pytest.mark.slow
def test_a_paper_run_compiles_no_option_loop(tmp_path):
    """In a fresh process with an empty cache, a paper-scenario run, traced
    and swept, compiles the paper path's loops only: the option loops are
    never typed (about half a minute: the suite's second cold compile)."""
    import os
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("QUADSMC_NO_JIT", None)
    env.pop("QUADSMC_OPTION_LOOPS", None)
    r = subprocess.run([sys.executable, "-c", _FRESH], capture_output=True, text=True,
                       timeout=900, env=env)
    assert r.returncode == 0, r.stderr
    compiled = set(json.loads(r.stdout.strip().splitlines()[-1]))
    option = {"_loop_pow", "_loop_tanh", "_loop_noise", "_loop_measured_trig", "_loop_matched",
              "_loop_harmonic2", "_loop_disturbance_noise", "_loop_steps", "_loop_baselines",
              "_loop_lag", "_loop_ref", "_loop_position"}
    assert option <= {n for n in dir(B) if n.startswith("_loop_")}
    assert not option & compiled
    assert {"_loop_law3", "_loop_stage", "_loop_disturbance", "_phase", "_run_traced"} <= compiled
