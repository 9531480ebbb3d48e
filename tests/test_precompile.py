"""The two-core cold compile (quadsmc/_precompile.py): its lists of lane
loops match the calls of the step function, a helper that fails leaves the
work to this process, and a cold warm-up shares the compile with the helper
and leaves a cache that the next process only loads."""
import ast
import inspect
import io
import json
import os
import subprocess
import sys

import pytest

from quadsmc import _precompile as P
from quadsmc.core import blocked as B
from quadsmc.core import layout as L


def _kind(node) -> str:
    """The argument name :data:`P.signature` knows for a call argument of
    ``_run_steps``."""
    text = ast.unparse(node)
    if text.startswith("dd"):
        return "dd"        # dd or a stage slice of it
    return {"w": "w", "n": "n", "n * dt": "t", "h6": "h", "n >= half": "late"}[text]


def _calls_of_run_steps():
    """(name, argument kinds, option path or None) of every lane-loop call in
    ``_run_steps``, in source order."""
    tree = ast.parse(inspect.getsource(B._run_steps.py_func))
    found = []

    def visit(node, path):
        if isinstance(node, ast.If):
            names = {n.id for n in ast.walk(node.test) if isinstance(n, ast.Name)}
            switch = [n for n in names if n.endswith("_on")]
            inner = switch[0][:-3].upper() if switch else path
            visit(node.test, inner)       # `if _loop_trig(...) > 0:` calls before its body
            for child in node.body:
                visit(child, inner)
            for child in node.orelse:
                visit(child, path)
            return
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id.startswith(("_loop_", "_fix_")):
                found.append((node.func.id, tuple(_kind(a) for a in node.args), path))
        for child in ast.iter_child_nodes(node):
            visit(child, path)
    visit(tree, None)
    return found


def test_the_lists_are_the_step_functions_calls():
    """COMMON is every loop _run_steps runs unconditionally, in its order (the
    RK4 stages repeat; the first call counts), with the arguments it passes;
    OPTION[path] the loops behind that path's switch. A loop added to the step
    without its entry, or called with other arguments, fails here."""
    calls = _calls_of_run_steps()
    common = []
    for name, kinds, path in calls:
        if path is None and name not in [c[0] for c in common]:
            common.append((name, kinds))
    assert tuple(common) == P.COMMON
    option = {}
    for name, kinds, path in calls:
        if path is not None:
            option.setdefault(path, []).append((name, kinds))
    assert set(P.OPTION) == set(L.BLOCK_PATHS) == set(option)
    for path, entries in option.items():
        assert tuple(entries) == P.OPTION[path], path
    for name, kinds in P.loops((True,) * L.N_PATHS):
        assert len(inspect.signature(getattr(B, name).py_func).parameters) == len(kinds), name


def test_a_mask_runs_its_own_option_loops_after_the_common_ones():
    mask = tuple(p in ("NOISE", "LAG") for p in L.BLOCK_PATHS)
    names = [n for n, _ in P.loops(mask)]
    assert names == [n for n, _ in P.COMMON] + ["_loop_noise", "_loop_measured_trig", "_loop_lag"]


def test_the_helper_refuses_a_bad_mask_and_stops_without_one(monkeypatch):
    monkeypatch.setattr(P, "COMMON", ())
    me = [*P._cache_identity(), str(os.getppid())]
    for text, code in (("", 0), ("01\n", 2), ("x" * L.N_PATHS + "\n", 2)):
        monkeypatch.setattr(sys, "stdin", io.StringIO(text))
        assert P._helper(me) == code


def test_a_dead_helper_leaves_the_work_to_this_process():
    proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    dead = P.Helper(proc)
    proc.wait()
    P.send_mask(dead, (False,) * L.N_PATHS)          # no error for a helper that is gone
    assert P.compile_from_end(dead, (True,) * L.N_PATHS) == []
    assert P.compile_traced(dead, (False,) * L.N_PATHS) is False     # and no wait
    assert P.finish(dead) is False and dead.compiled == 0 and P.finish(None) is False


def test_a_helper_that_is_silent_is_not_waited_for_past_the_deadline():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    quiet = P.Helper(proc)
    try:
        assert quiet.wait_for("steps", 0.3) is False and quiet.poll() is None
    finally:
        assert P.finish(quiet, wait=False) is False and quiet.poll() is not None


@pytest.mark.parametrize("why", ["one cpu", "no jit", "switched off", "numba threads"])
def test_no_helper_where_it_cannot_help(monkeypatch, why):
    import numba

    from quadsmc.core import jit
    if why == "one cpu":
        monkeypatch.setattr(P, "usable_cpus", lambda: 1)
    elif why == "no jit":
        monkeypatch.setattr(jit, "DISABLED", True)
    elif why == "switched off":
        monkeypatch.setenv(P.HELPER_ENV, "0")
    else:
        monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 1)
    assert not P.enabled() and P.start() is None


def test_no_helper_without_a_writable_cache(monkeypatch):
    monkeypatch.setattr(P, "usable_cpus", lambda: 2)
    monkeypatch.setattr(P, "_cache_writable", lambda path: False)
    assert P.start() is None


def test_the_helper_checks_the_cache_and_the_parent(monkeypatch, capsys):
    """It exits at once (3) when it would cache elsewhere, or for another CPU
    key, than its parent; 4 when the parent is gone; without a mask it only
    reports what it compiled."""
    monkeypatch.setattr(P, "COMMON", ())
    path, magic = P._cache_identity()
    assert P._helper([path + "-elsewhere", magic, str(os.getppid())]) == 3
    assert P._helper([path, magic + "x", str(os.getppid())]) == 3
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    assert P._helper([path, magic, str(os.getppid())]) == 0
    assert capsys.readouterr().out.startswith("compiled ")
    monkeypatch.setattr(sys, "stdin", io.StringIO("1" * L.N_PATHS + "\n"))
    monkeypatch.setattr(P, "OPTION", {p: (("_loop_pow", ("w",)),) for p in L.BLOCK_PATHS})
    assert P._helper([path, magic, str(os.getpid() + 999999)]) == 4


_COLD = r"""
import json, sys
from numba.core import event
from quadsmc import _precompile as P
from quadsmc.core import blocked as B
from quadsmc.warm import warm, needs_compile
if sys.argv[1] == "first":
    with event.install_recorder("numba:compile") as rec:
        w = warm()
    here = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
                   if e.is_start and "dispatcher" in e.data})
    sigs = {n: len(getattr(B, n).signatures) for n, _ in P.COMMON}
    print(json.dumps({"compiled": w.compiled, "here": here, "sigs": sigs}))
else:
    print(json.dumps({"needs": needs_compile(), "compiled": warm().compiled}))
"""


@pytest.mark.skipif(P.usable_cpus() < 2, reason="the helper needs a second CPU")
def test_a_cold_warmup_shares_the_compile_with_the_helper(tmp_path):
    """A fresh process with an empty cache: warm() compiles, part of the lane
    loops in the helper (this process compiles some of COMMON, not all, and
    none of them twice: the signatures it compiles them for are the ones the
    step function asks for); the next process only loads."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("QUADSMC_NO_JIT", None)
    env.pop("QUADSMC_OPTION_LOOPS", None)

    def run(which):
        r = subprocess.run([sys.executable, "-c", _COLD, which], capture_output=True, text=True,
                           timeout=900, env=env)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])
    first = run("first")
    common = {n for n, _ in P.COMMON}
    here = set(first["here"]) & common
    assert first["compiled"] and here != common, first
    assert all(first["sigs"][n] == 1 for n in here), first["sigs"]
    # the step function and the sweep driver: the helper's, loaded here
    assert not {"_run_steps", "_phase"} & set(first["here"]), first["here"]
    assert not {n for opts in P.OPTION.values() for n, _ in opts} & set(first["here"])
    assert run("second") == {"needs": False, "compiled": False}


def test_a_library_call_warms_first_only_when_a_compile_is_coming(monkeypatch):
    """run_table calls warm() (the two-core compile) only when the drivers
    would compile: once per mask, never with the helper off, on one thread,
    for an empty table or a mask the driver will refuse, and not from the run
    that warm() itself makes; a warm-up that fails costs nothing but time."""
    import numpy as np

    import quadsmc
    from quadsmc import warm
    simulate = sys.modules["quadsmc.simulate"]      # quadsmc.simulate is the function
    table = quadsmc.make_table(2, {"sim.horizon": 0.01})
    lag = quadsmc.make_table(1, {"sim.horizon": 0.01, "rotor.time_constant": 0.01})
    calls = []

    def fake_warm(paths=None, **kw):
        calls.append(paths)
        with simulate.warming():                   # as warm() runs its tiny table
            return simulate.run_table(table, paths=paths)
    monkeypatch.setattr(warm, "warm", fake_warm)
    monkeypatch.setattr(simulate, "_WARM_MASKS", set())
    monkeypatch.setattr(P, "enabled", lambda: True)
    n_threads = [2]     # what numba.get_num_threads says inside run_table
    monkeypatch.setattr(simulate.numba, "get_num_threads", lambda: n_threads[0])
    monkeypatch.setattr(warm, "needs_compile", lambda mask=None: True)
    m = simulate.run_table(table).metrics
    assert calls == [simulate.option_paths(table)]
    simulate.run_table(table)          # this mask is known warm now: not asked again
    assert len(calls) == 1
    simulate._WARM_MASKS.clear()
    simulate.run_table(table[:0])
    n_threads[0] = 1            # run_table(n_threads=1), a Dask worker's chunk
    simulate.run_table(table)
    n_threads[0] = 2
    with pytest.raises(ValueError, match="LAG"):
        simulate.run_table(lag, paths=set())       # refused by the driver, not warmed for
    assert len(calls) == 1
    simulate._WARM_MASKS.clear()
    monkeypatch.setattr(warm, "needs_compile", lambda mask=None: False)
    simulate.run_table(table)
    assert len(calls) == 1
    simulate._WARM_MASKS.clear()
    monkeypatch.setattr(warm, "needs_compile", lambda mask=None: True)
    monkeypatch.setattr(P, "enabled", lambda: False)
    np.testing.assert_array_equal(simulate.run_table(table).metrics, m)
    assert len(calls) == 1

    def broken_warm(paths=None, **kw):
        calls.append(paths)
        raise RuntimeError("the helper machinery moved")
    monkeypatch.setattr(P, "enabled", lambda: True)
    monkeypatch.setattr(warm, "warm", broken_warm)
    np.testing.assert_array_equal(simulate.run_table(table).metrics, m)
    simulate.run_table(table)
    assert len(calls) == 2 and simulate.option_paths(table) in simulate._WARM_MASKS


_LIBRARY = r"""
import json, os, sys
import numpy as np
from numba.core import event
import quadsmc
with event.install_recorder("numba:compile") as rec:
    m = quadsmc.run_table(quadsmc.make_table(3, {"sim.horizon": 0.2,
                                                 "dist.*.amplitude": [0, 3, 9]})).metrics
here = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
               if e.is_start and "dispatcher" in e.data})
print(json.dumps({"here": here, "metrics": np.asarray(m).tolist()}))
"""


@pytest.mark.skipif(P.usable_cpus() < 2, reason="the helper needs a second CPU")
def test_a_cold_library_call_compiles_with_the_helper(tmp_path):
    """A fresh process with an empty cache and no CLI: run_table's first call
    leaves the step function and the sweep driver to the helper (it loads
    them) and gives the numbers this process gives."""
    import numpy as np

    import quadsmc
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    for k in ("QUADSMC_NO_JIT", "QUADSMC_OPTION_LOOPS", P.HELPER_ENV):
        env.pop(k, None)
    r = subprocess.run([sys.executable, "-c", _LIBRARY], capture_output=True, text=True,
                       timeout=900, env=env)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert not {"_run_steps", "_phase"} & set(got["here"]), got["here"]
    want = quadsmc.run_table(quadsmc.make_table(3, {"sim.horizon": 0.2,
                                                    "dist.*.amplitude": [0, 3, 9]})).metrics
    np.testing.assert_array_equal(np.array(got["metrics"], dtype=float), np.asarray(want))
