"""The two-core cold compile (quadsmc/_precompile.py): its lists of lane
loops match the calls of the step function, the claims give each loop to
one process, a helper that fails leaves the work to this process, and a
cold warm-up shares the compile with the helper and leaves a cache that the
next process only loads."""
import ast
import inspect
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
        assert name in P.COMPILE_HINT, name
        assert len(inspect.signature(getattr(B, name).py_func).parameters) == len(kinds), name


def test_a_mask_runs_its_loops_largest_first():
    """A mask's loops are COMMON's and its option loops, largest first by
    the hint; no hint names a loop that is gone."""
    every = {n for n, _ in P.loops((True,) * L.N_PATHS)}
    assert set(P.COMPILE_HINT) == every
    mask = tuple(p in ("NOISE", "LAG") for p in L.BLOCK_PATHS)
    order = P.loops(mask)
    assert sorted(order) == sorted(P.COMMON + P.OPTION["NOISE"] + P.OPTION["LAG"])
    hints = [P.COMPILE_HINT[n] for n, _ in order]
    assert hints == sorted(hints, reverse=True)
    assert sorted(P.loops()) == sorted(P.COMMON)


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


def test_a_claim_is_taken_once_and_a_done_loop_ends_the_wait(tmp_path):
    """The first claim of a name wins, in any process; a claims directory
    that is gone gives the claim (nobody waits for it). wait_done returns
    once each name is marked done, and False at once if the other process
    is gone, the directory is removed or the deadline passes."""
    import shutil
    import threading
    claims = str(tmp_path / "claims")
    os.mkdir(claims)
    assert P.claim(claims, "_loop_law1") is True
    assert P.claim(claims, "_loop_law1") is False
    other = subprocess.run([sys.executable, "-c",
                            "import sys; from quadsmc._precompile import claim; "
                            "print(claim(sys.argv[1], '_loop_law1'), claim(sys.argv[1], '_loop_law2'))",
                            claims], capture_output=True, text=True, check=True)
    assert other.stdout.split() == ["False", "True"]
    assert P.claim(str(tmp_path / "gone"), "_loop_law3") is True
    assert oct(os.stat(os.path.join(claims, "_loop_law1")).st_mode & 0o777) == oct(0o600)
    assert P.wait_done(claims, [], lambda: False) is True
    assert P.wait_done(claims, ["_loop_law1"], lambda: False) is False     # the other is gone
    assert P.wait_done(claims, ["_loop_law1"], lambda: True, timeout=0.2) is False
    P.claim(claims, "_loop_law1", done=True)
    t = threading.Timer(0.3, P.claim, (claims, "_loop_law2"), {"done": True})
    t.start()
    assert P.wait_done(claims, ["_loop_law1", "_loop_law2"], lambda: True) is True
    t.join()
    shutil.rmtree(claims)
    assert P.wait_done(claims, ["_loop_law3"], lambda: True) is False
    P.claim(claims, "_loop_law3", done=True)            # nobody waits: no error


def test_the_helper_leaves_the_parents_loops_and_stops_without_a_mask(monkeypatch, tmp_path):
    """The helper compiles no loop the parent claimed; without a mask it
    stops after COMMON (0), a bad mask is 2, and a parent gone while it
    waits for the parent's loops is 4."""
    import io
    compiled = []
    monkeypatch.setattr(P, "COMMON", (("_loop_law2", ("w",)),))
    monkeypatch.setattr(P, "OPTION", {p: () for p in L.BLOCK_PATHS})
    monkeypatch.setattr(P, "_share", lambda entries, claims, alive, log=None: [
        n for n, _ in entries if not P.claim(claims, n) or compiled.append(n)])
    for text, code in (("", 0), ("01\n", 2), ("0" * L.N_PATHS + "\n", 4)):
        claims = str(tmp_path / str(code))
        os.mkdir(claims)
        assert P.claim(claims, "_loop_law2")          # the parent's, never done
        monkeypatch.setattr(sys, "stdin", io.StringIO(text))
        parent = os.getppid() if code != 4 else os.getpid() + 999999
        assert P._helper(claims, parent) == code
    assert compiled == []


def test_a_dead_helper_leaves_the_work_to_this_process(monkeypatch, tmp_path):
    """share() with a helper that is gone returns at once (no wait, no
    trace driver), and stop() removes the claims of a live or dead helper."""
    import time
    monkeypatch.setattr(P, "COMMON", ())        # nothing to compile: only the protocol
    for script in ("raise SystemExit(3)", "import time; time.sleep(60)"):
        proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, text=True)
        proc.claims = str(tmp_path / "claims")
        os.mkdir(proc.claims)
        if script.startswith("raise"):
            proc.wait()
            t0 = time.perf_counter()
            P.share(proc, (False,) * L.N_PATHS)
            assert time.perf_counter() - t0 < 5
        P.stop(proc)
        assert proc.poll() is not None and not os.path.exists(proc.claims)
    P.stop(None)


@pytest.mark.parametrize("error", [OSError, KeyboardInterrupt])
def test_a_helper_that_cannot_start_leaves_no_claims(monkeypatch, tmp_path, error):
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(P, "enabled", lambda: True)

    def refuse(*a, **k):
        raise error("no")
    monkeypatch.setattr(subprocess, "Popen", refuse)
    if error is OSError:
        assert P.start() is None
    else:
        with pytest.raises(KeyboardInterrupt):
            P.start()
    assert not [p for p in os.listdir(tmp_path) if p.startswith("quadsmc-claims-")]


_COLD = r"""
import json, sys
from numba.core import event
from quadsmc import _precompile as P
from quadsmc._cache import kernel_cache_dir
from quadsmc.core import blocked as B
from quadsmc.core import layout as L
from quadsmc.warm import warm, needs_compile
MASK = tuple(p in ("BASELINE", "LAG") for p in L.BLOCK_PATHS)
if sys.argv[1] == "first":
    with event.install_recorder("numba:compile") as rec:
        w = warm(paths=MASK)
    here = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
                   if e.is_start and "dispatcher" in e.data})
    sigs = {n: len(getattr(B, n).signatures) for n, _ in P.loops(MASK)}
    log = (kernel_cache_dir() / P.LOG_FILE).read_text().split()
    print(json.dumps({"compiled": w.compiled, "here": here, "sigs": sigs,
                      "helper": [n for k, n in zip(log, log[1:]) if k == "compiled"]}))
else:
    print(json.dumps({"needs": needs_compile(MASK), "compiled": warm(paths=MASK).compiled}))
"""


@pytest.mark.skipif(P.usable_cpus() < 2, reason="the helper needs a second CPU")
def test_a_cold_warmup_shares_the_compile_with_the_helper(tmp_path):
    """A fresh process with an empty cache: warm() for a mask with two option
    loops compiles, with each lane loop of that mask compiled exactly once,
    by the helper or by this process (the claims), and each process doing
    some; the signatures compiled here are the ones the step function asks
    for; the step function and the sweep driver are the helper's; the next
    process only loads."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    for k in ("QUADSMC_NO_JIT", "QUADSMC_OPTION_LOOPS", P.HELPER_ENV):
        env.pop(k, None)

    def run(which):
        r = subprocess.run([sys.executable, "-c", _COLD, which], capture_output=True, text=True,
                           timeout=900, env=env)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])
    first = run("first")
    mask = tuple(p in ("BASELINE", "LAG") for p in L.BLOCK_PATHS)
    every = [n for n, _ in P.loops(mask)]
    here = set(first["here"]) & set(every)
    theirs = [n for n in first["helper"] if n in every]
    assert first["compiled"] and here and theirs, first
    assert sorted(list(here) + theirs) == sorted(every), (sorted(here), theirs)   # each once
    assert all(first["sigs"][n] == 1 for n in here), first["sigs"]
    # the step function and the sweep driver: the helper's, loaded here
    assert {"_run_steps", "_phase"} <= set(first["helper"]), first["helper"]
    assert not {"_run_steps", "_phase"} & set(first["here"]), first["here"]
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
            return simulate.run_table(table, paths=paths() if callable(paths) else paths)
    monkeypatch.setattr(warm, "warm", fake_warm)
    monkeypatch.setattr(simulate, "_WARM_MASKS", set())
    monkeypatch.setattr(simulate, "_setup_here", lambda: True)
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
    # the first call of a process whose set-up kernels are not compiled yet:
    # the warm-up finds the mask itself (the helper compiles meanwhile), once
    monkeypatch.setattr(warm, "warm", fake_warm)
    simulate._WARM_MASKS.clear()
    setup_here = simulate._setup_here
    monkeypatch.setattr(simulate, "_setup_here", lambda: False)
    monkeypatch.setattr(warm, "setup_ready", lambda kernels=None: False)
    np.testing.assert_array_equal(simulate.run_table(table).metrics, m)
    assert len(calls) == 3 and callable(calls[-1]) and calls[-1]() == simulate.option_paths(table)
    monkeypatch.setattr(simulate, "_setup_here", setup_here)    # the warm-up brought them here
    simulate.run_table(table)
    assert len(calls) == 3 and simulate._setup_here()
    # with the set-up kernels cached, the mask is found first and decides
    simulate._WARM_MASKS.clear()
    monkeypatch.setattr(simulate, "_setup_here", lambda: False)
    monkeypatch.setattr(warm, "setup_ready", lambda kernels=None: True)
    simulate.run_table(table)
    assert len(calls) == 4 and calls[-1] == simulate.option_paths(table)


_LIBRARY = r"""
import json, os, sys, time
import numpy as np
from numba.core import event
import quadsmc
from quadsmc import _precompile as P
started = []
start = P.start
def timed_start():
    started.append(time.time())
    return start()
P.start = timed_start
with event.install_recorder("numba:compile") as rec:
    m = quadsmc.run_table(quadsmc.make_table(3, {"sim.horizon": 0.2,
                                                 "dist.*.amplitude": [0, 3, 9]})).metrics
here = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
               if e.is_start and "dispatcher" in e.data})
setup = min(t for t, e in rec.buffer if e.is_start and "dispatcher" in e.data
            and e.data["dispatcher"].py_func.__name__ == "_table_paths")
print(json.dumps({"here": here, "metrics": np.asarray(m).tolist(),
                  "helper_first": bool(started) and started[0] < setup}))
"""


@pytest.mark.skipif(P.usable_cpus() < 2, reason="the helper needs a second CPU")
def test_a_cold_library_call_compiles_with_the_helper(tmp_path):
    """A fresh process with an empty cache and no CLI: run_table's first call
    starts the helper before it compiles the set-up kernels (finding the
    table's mask), leaves the step function and the sweep driver to the
    helper (it loads them) and gives the numbers this process gives."""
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
    assert "_table_paths" in got["here"] and got["helper_first"]
    want = quadsmc.run_table(quadsmc.make_table(3, {"sim.horizon": 0.2,
                                                    "dist.*.amplitude": [0, 3, 9]})).metrics
    np.testing.assert_array_equal(np.array(got["metrics"], dtype=float), np.asarray(want))
