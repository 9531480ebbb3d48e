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


def test_both_processes_claim_the_loops_largest_first():
    """Every lane loop has a compile-time hint (a loop added without one
    fails here) and no hint names a loop that is gone; what the two
    processes share for a mask is exactly its loops, largest first, and the
    helper's list before it has the mask is COMMON's."""
    every = {n for n, _ in P.loops((True,) * L.N_PATHS)}
    assert set(P.COMPILE_HINT) == every
    assert all(v > 0 for v in P.COMPILE_HINT.values())
    for mask in ((False,) * L.N_PATHS, (True,) * L.N_PATHS,
                 tuple(p in ("BASELINE", "DNOISE") for p in L.BLOCK_PATHS)):
        order = P.shared(mask)
        assert sorted(order) == sorted(P.loops(mask))
        hints = [P.COMPILE_HINT[n] for n, _ in order]
        assert hints == sorted(hints, reverse=True)
    assert sorted(P.shared()) == sorted(P.COMMON)
    assert P.shared((True,) * L.N_PATHS)[0][0] == max(P.COMPILE_HINT, key=P.COMPILE_HINT.get)


def test_the_helper_refuses_a_bad_mask_and_stops_without_one(monkeypatch, tmp_path):
    monkeypatch.setattr(P, "COMMON", ())
    me = [*P._cache_identity(), str(os.getppid()), str(tmp_path)]
    for text, code in (("", 0), ("01\n", 2), ("x" * L.N_PATHS + "\n", 2)):
        monkeypatch.setattr(sys, "stdin", io.StringIO(text))
        assert P._helper(me) == code


def test_a_dead_helper_leaves_the_work_to_this_process():
    proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    dead = P.Helper(proc)
    proc.wait()
    P.send_mask(dead, (False,) * L.N_PATHS)          # no error for a helper that is gone
    assert P.compile_share(dead, (True,) * L.N_PATHS) == []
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


def test_the_helper_checks_the_cache_and_the_parent(monkeypatch, capsys, tmp_path):
    """It exits at once (3) when it would cache elsewhere, or for another CPU
    key, than its parent, or is not given a claims directory; 4 when the
    parent is gone; without a mask it only reports what it compiled."""
    monkeypatch.setattr(P, "COMMON", ())
    path, magic = P._cache_identity()
    claims = str(tmp_path / "claims")
    os.mkdir(claims)
    assert P._helper([path + "-elsewhere", magic, str(os.getppid()), claims]) == 3
    assert P._helper([path, magic + "x", str(os.getppid()), claims]) == 3
    assert P._helper([path, magic, str(os.getppid())]) == 3
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    before = P._misses()        # what this process compiled before (a cold suite)
    assert P._helper([path, magic, str(os.getppid()), claims]) == 0
    assert capsys.readouterr().out.splitlines() == ["loops ", f"compiled {before}"]
    monkeypatch.setattr(sys, "stdin", io.StringIO("1" * L.N_PATHS + "\n"))
    monkeypatch.setattr(P, "OPTION", {p: (("_loop_pow", ("w",)),) for p in L.BLOCK_PATHS})
    assert P._helper([path, magic, str(os.getpid() + 999999), claims]) == 4
    assert not os.path.exists(claims)       # an orphan clears the claims: nobody else will


def test_the_helper_waits_for_the_loops_the_parent_claimed(monkeypatch, capsys, tmp_path):
    """A loop the parent claimed is not compiled by the helper: it waits for
    the parent's .done before the step function, and gives up (4) if the
    claims directory goes while it waits."""
    import threading
    import time
    path, magic = P._cache_identity()
    monkeypatch.setattr(P, "COMMON", (("_loop_law2", ("w",)),))
    monkeypatch.setattr(P, "_cached", lambda name, mask=None: False)     # as on a cold cache
    compiled = []
    monkeypatch.setattr(P, "_walk", _counting_walk(P._walk, compiled))
    for ending in ("done", "gone"):
        claims = str(tmp_path / ending)
        os.mkdir(claims)
        assert P.claim(claims, "_loop_law2")          # the parent's
        monkeypatch.setattr(sys, "stdin", io.StringIO("0" * L.N_PATHS + "\n"))
        if ending == "done":
            later = threading.Timer(0.5, P.mark_done, (claims, "_loop_law2"))
        else:
            later = threading.Timer(0.5, __import__("shutil").rmtree, (claims,))
        t0 = time.perf_counter()
        later.start()
        code = P._helper([path, magic, str(os.getppid()), claims])
        later.join()
        assert time.perf_counter() - t0 >= 0.5 and compiled == []
        assert code == (0 if ending == "done" else 4)
        out = capsys.readouterr().out.splitlines()
        assert (out[0] == "steps") if ending == "done" else (out == [])


def _counting_walk(walk, compiled):
    def counted(entries, stop, done, claims, theirs=None):
        mine: list = []
        ok = walk(entries, stop, mine, claims, theirs)
        compiled.extend(mine)
        done.extend(mine)
        return ok
    return counted


def test_a_claim_is_taken_once_and_a_done_loop_ends_the_wait(tmp_path):
    """Two processes share out the loops by claim files: the first claim of a
    name wins, every later one (any process) loses; a claims directory that
    is gone gives no claim. wait_done returns once each loop the other
    process claimed is marked done, and False at once if that process is
    gone or the directory is removed."""
    claims = str(tmp_path / "claims")
    os.mkdir(claims)
    assert P.claim(claims, "_loop_law1") is True
    assert P.claim(claims, "_loop_law1") is False
    other = subprocess.run([sys.executable, "-c",
                            "import sys; from quadsmc._precompile import claim; "
                            "print(claim(sys.argv[1], '_loop_law1'), claim(sys.argv[1], '_loop_law2'))",
                            claims], capture_output=True, text=True, check=True)
    assert other.stdout.split() == ["False", "True"]
    assert P.claim(claims, "_loop_law2") is False
    # any failure but "another has it" compiles here: nobody waits on a claim not made
    assert P.claim(str(tmp_path / "gone"), "_loop_law3") is True
    assert oct(os.stat(os.path.join(claims, "_loop_law1")).st_mode & 0o777) == oct(0o600)
    assert P.wait_done(claims, [], lambda: False) is True
    assert P.wait_done(claims, ["_loop_law1"], lambda: True) is False     # the other is gone
    P.mark_done(claims, "_loop_law1")
    assert P.wait_done(claims, ["_loop_law1"], lambda: False) is True
    # a loop marked done from another thread while waiting
    import threading
    t = threading.Timer(0.3, P.mark_done, (claims, "_loop_law2"))
    t.start()
    assert P.wait_done(claims, ["_loop_law1", "_loop_law2"], lambda: False) is True
    t.join()
    import shutil
    shutil.rmtree(claims)
    assert P.wait_done(claims, ["_loop_law3"], lambda: False) is False
    P.mark_done(claims, "_loop_law3")           # nobody waits: no error


@pytest.mark.parametrize("wait", [True, False])
def test_a_helper_removes_its_claims_when_it_ends(wait):
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.2)"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    import tempfile
    claims = tempfile.mkdtemp(prefix="quadsmc-claims-")
    P.claim(claims, "_loop_law1")
    assert P.finish(P.Helper(proc, claims), wait=wait) is wait and not os.path.exists(claims)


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
from quadsmc.core import blocked as B
from quadsmc.core import layout as L
from quadsmc.warm import warm, needs_compile
MASK = tuple(p in ("BASELINE", "LAG") for p in L.BLOCK_PATHS)
if sys.argv[1] == "first":
    helpers = []
    finish = P.finish
    def keep(helper, **kw):
        helpers.append(helper)
        return finish(helper, **kw)
    P.finish = keep
    with event.install_recorder("numba:compile") as rec:
        w = warm(paths=MASK)
    here = sorted({e.data["dispatcher"].py_func.__name__ for _, e in rec.buffer
                   if e.is_start and "dispatcher" in e.data})
    sigs = {n: len(getattr(B, n).signatures) for n, _ in P.loops(MASK)}
    print(json.dumps({"compiled": w.compiled, "here": here, "sigs": sigs,
                      "helper": [h.loops for h in helpers if h is not None]}))
else:
    print(json.dumps({"needs": needs_compile(MASK), "compiled": warm(paths=MASK).compiled}))
"""


@pytest.mark.slow
@pytest.mark.skipif(P.usable_cpus() < 2, reason="the helper needs a second CPU")
def test_a_cold_warmup_shares_the_compile_with_the_helper(tmp_path):
    """A fresh process with an empty cache: warm() for a mask with two option
    loops compiles, with each lane loop of that mask compiled exactly once,
    by the helper or by this process (the claims), and each process doing
    some; the signatures compiled here are the ones the step function asks
    for; the step function and the sweep driver are the helper's; the next
    process only loads."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("QUADSMC_NO_JIT", None)
    env.pop("QUADSMC_OPTION_LOOPS", None)

    def run(which):
        r = subprocess.run([sys.executable, "-c", _COLD, which], capture_output=True, text=True,
                           timeout=900, env=env)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])
    first = run("first")
    mask = tuple(p in ("BASELINE", "LAG") for p in L.BLOCK_PATHS)
    every = [n for n, _ in P.loops(mask)]
    here = set(first["here"]) & set(every)
    assert first["compiled"] and len(first["helper"]) == 1, first
    theirs = first["helper"][0]
    assert sorted(here) + sorted(theirs) != [] and here and theirs, first
    assert sorted(list(here) + theirs) == sorted(every), (sorted(here), theirs)   # each once
    assert all(first["sigs"][n] == 1 for n in here), first["sigs"]
    # the step function and the sweep driver: the helper's, loaded here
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


@pytest.mark.slow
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
