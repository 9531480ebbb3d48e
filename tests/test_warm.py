"""The kernels' one-time compile: the stale-cache guard under NUMBA_CACHE_DIR,
``quadsweep warmup`` and the compile notice, and a sweep's clock that starts
after the compile (quadsmc/engine/cache.py, quadsmc/engine/warmup.py)."""
import inspect
import json
import os
import subprocess
import sys
import time

import numba
import pytest

from quadsmc.engine import cache as _cache
from quadsmc.engine.warmup import entry_kernels, needs_compile, warm
from quadsmc.study.builtin import amplitude
from quadsmc.study.sweep import run_sweep

TINY = {"sim.horizon": 0.05}


def test_stale_guard_finds_numbas_directory_under_NUMBA_CACHE_DIR(tmp_path, monkeypatch):
    """With NUMBA_CACHE_DIR set the stamp goes where numba will cache the core
    (even before that directory exists), so the first compile's files are
    kept by the next start and a changed core's files are dropped."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    root = _cache.kernel_cache_dir()
    assert root.parent == tmp_path and root.name.startswith("core_")
    # numba's own locator for a core kernel names the same directory
    from numba.core.caching import UserProvidedCacheLocator

    from quadsmc.core import blocked
    loc = UserProvidedCacheLocator.from_function(blocked._phase.py_func, blocked.__file__)
    assert loc.get_cache_path() == str(root)

    _cache.drop_stale_kernel_cache()                       # empty cache: stamp written ahead
    stamp = root / "quadsmc-core-sources.sha256"
    assert stamp.is_file()
    kernel = root / "blocked._phase-1064.py311.nbi"
    kernel.write_bytes(b"compiled")
    _cache.drop_stale_kernel_cache()                       # same sources: kept
    assert kernel.exists()
    stamp.write_text("another core")
    _cache.drop_stale_kernel_cache()                       # changed sources: dropped
    assert not kernel.exists() and stamp.read_text() != "another core"


def test_entry_kernels_are_what_the_drivers_call():
    ks = entry_kernels()
    assert {"_phase", "_init_blocks", "_compact", "_run_traced"} <= set(ks)


def test_warm_in_a_warm_process_loads_and_says_nothing():
    warm()                                          # this session's first compile or load
    assert not needs_compile()
    said = []
    w = warm(said.append)
    assert not w.compiled and said == []
    assert set(w.kernels) == set(entry_kernels())


def test_sweep_clock_starts_after_on_start(tmp_path, monkeypatch):
    """What the CLI compiles in on_start is not counted in the sweep's seconds;
    bad input is refused before on_start (no compile for a refusal)."""
    monkeypatch.delenv("QUADSMC_OPTION_LOOPS", raising=False)    # the default: loops used
    calls = []

    def slow_start(paths):
        calls.append(paths())       # the study's option loops: none for the amplitude study
        warm(paths=paths)           # as the CLI does: compile (or load) what the study runs
        time.sleep(1.5)
    res = run_sweep(amplitude(n=4, base=TINY), tmp_path / "a.parquet", on_start=slow_start)
    assert calls == [(False,) * len(calls[0])] and res.complete and res.seconds < 1.5
    from quadsmc import UserError
    with pytest.raises(UserError):
        run_sweep(amplitude(n=4, base=TINY), tmp_path / "a.parquet", on_start=slow_start)
    assert len(calls) == 1


def _warmup(env):
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", "warmup", "--json"], env=env,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_warmup_compiles_into_an_empty_cache_then_loads_it(tmp_path):
    """The one cold compile of the suite (about a minute): an empty
    NUMBA_CACHE_DIR, as on a fresh worker image."""
    cache = tmp_path / "numba-cache"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    env.pop("QUADSMC_NO_JIT", None)
    env.pop("QUADSMC_OPTION_LOOPS", None)           # the default: the loops a study uses
    first = _warmup(env)
    assert first.returncode == 0, first.stderr
    w1 = json.loads(first.stdout)
    assert w1["compiled"] is True and w1["cache_dir"].startswith(str(cache))
    assert "compiling the simulation kernels, first run only, about" in first.stderr
    assert "\x1b" not in first.stderr                        # a log line, not a spinner
    assert list(cache.rglob("*.nbi")) and list(cache.rglob("quadsmc-compile-seconds"))

    second = _warmup(env)
    assert second.returncode == 0, second.stderr
    w2 = json.loads(second.stdout)
    assert w2["compiled"] is False, second.stderr            # loaded from the cache
    assert w2["cache_dir"] == w1["cache_dir"]
    assert "compiling" not in second.stderr
    assert w2["seconds"] < w1["seconds"]

    assert w1["paths"] == []                                 # the paper scenario: no option loop
    plain = subprocess.run([sys.executable, "-m", "quadsmc.cli", "warmup"], env=env,
                           capture_output=True, text=True, timeout=300)
    assert plain.returncode == 0 and "loaded from the cache" in plain.stdout

    # a named sweep compiles its own option loops (compare: the baselines), once
    third = subprocess.run([sys.executable, "-m", "quadsmc.cli", "warmup", "--json", "compare"],
                           env=env, capture_output=True, text=True, timeout=900)
    assert third.returncode == 0, third.stderr
    w3 = json.loads(third.stdout)["sweeps"]["compare"]
    assert w3["compiled"] is True and w3["paths"] == ["BASELINE"]
    assert "compiling the simulation kernels" in third.stderr
    again = subprocess.run([sys.executable, "-m", "quadsmc.cli", "warmup", "compare"],
                           env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "compare: kernels loaded from the cache" in again.stdout
    assert "option loops: BASELINE" in again.stdout and "compiling" not in again.stderr


def test_warmup_refuses_an_unknown_sweep_before_compiling_in_process(monkeypatch):
    """The fast tier's form of the next test: the command in this process, with
    every compile or load it would start recorded."""
    from typer.testing import CliRunner

    from quadsmc.cli import app
    from quadsmc.engine import warmup as W
    started = []
    real = W.warm

    def spy(*a, **kw):
        started.append(a)
        return real(*a, **kw)
    monkeypatch.setattr(W, "warm", spy)
    r = CliRunner().invoke(app, ["warmup", "no_such_sweep"], catch_exceptions=False)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "no_such_sweep" in r.stderr and "compiling" not in r.stderr
    assert started == []


@pytest.mark.slow
def test_warmup_refuses_an_unknown_sweep_before_compiling():
    r = subprocess.run([sys.executable, "-m", "quadsmc.cli", "warmup", "no_such_sweep"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "no_such_sweep" in r.stderr and "compiling" not in r.stderr


# --------------------------------------------------------------------------
# the reverse helper of a cold compile (quadsmc/engine/reverse.py)
# --------------------------------------------------------------------------
#: the lane loops the step loop calls only when an option loop is compiled in
#: (read off core/blocked.py's _run_steps: each sits under `if X_on is not None`)
OPTION_ONLY = {"_loop_ref", "_loop_steps", "_loop_harmonic2", "_loop_matched",
               "_loop_disturbance_noise", "_loop_wind", "_loop_noise", "_loop_measured_trig",
               "_loop_position", "_loop_lag", "_wind_stage"}


def _called(src: str) -> list[str]:
    import ast
    body = ast.parse(src).body[0].body
    return [s.value.func.id for s in body if isinstance(s, ast.Expr)
            and isinstance(s.value, ast.Call)]


def test_the_reverse_pass_calls_every_lane_loop_of_the_step_loop_last_first():
    from numba.core.registry import CPUDispatcher

    from quadsmc.core import blocked
    from quadsmc.core import layout as L
    from quadsmc.engine.reverse import reverse_source
    steps = blocked._run_steps.py_func
    kernels = {n for n in steps.__code__.co_names
               if isinstance(getattr(blocked, n, None), CPUDispatcher)}
    switches = list(inspect.signature(steps).parameters)[-L.N_PATHS:]
    every = _called(reverse_source(steps, set(switches)))
    assert set(every) == kernels                     # the bytecode's kernels, none left out
    assert every[0] == "_loop_last" and every[-1] == "_loop_ref"     # last first
    paper = _called(reverse_source(steps, set()))
    assert set(paper) == kernels - OPTION_ONLY       # the paper mask compiles no option loop
    assert paper == [n for n in every if n not in OPTION_ONLY]
    compile(reverse_source(steps, set(switches)), "<reverse>", "exec")    # valid Python


def test_compile_helper_setting():
    from quadsmc.settings import compile_helper, problem
    for v, on in (("", True), ("1", True), ("on", True), ("0", False), ("off", False),
                  ("No", False), ("false", False)):
        os.environ["QUADSMC_COMPILE_HELPER"] = v
        try:
            assert compile_helper() is on, v
        finally:
            del os.environ["QUADSMC_COMPILE_HELPER"]
    assert "QUADSMC_COMPILE_HELPER" in problem({"QUADSMC_COMPILE_HELPER": "maybe"})


@pytest.mark.slow
def test_the_reverse_helper_ends_with_its_parent(tmp_path):
    """A cold compile starts the helper; a parent killed (SIGKILL, no chance
    to stop it) takes it along within a second or two; with
    QUADSMC_COMPILE_HELPER=0 no helper starts."""
    import signal

    import psutil
    code = "import quadsmc.engine\nfrom quadsmc.engine.warmup import warm\nwarm()\n"

    def helpers(parent):
        return [c for c in parent.children(recursive=True)
                if "quadsmc.engine.reverse" in " ".join(c.cmdline())]
    for setting, wanted in (("1", True), ("0", False)):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache-{setting}"),
                   QUADSMC_COMPILE_HELPER=setting)
        env.pop("QUADSMC_OPTION_LOOPS", None)
        proc = subprocess.Popen([sys.executable, "-c", code], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        parent = psutil.Process(proc.pid)
        # a helper starts within a few seconds (imports, then the mask); look for 8 s
        found, deadline = [], time.monotonic() + (60 if wanted else 8)
        while not found and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            found = helpers(parent)
        if not wanted:
            assert found == [] and proc.poll() is None      # still compiling, alone
            proc.kill()
            proc.wait()
            continue
        assert found, "no reverse helper beside a cold compile"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        gone, alive = psutil.wait_procs(found, timeout=10)
        assert not alive, "the helper outlived its parent"
