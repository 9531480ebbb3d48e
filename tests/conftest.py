"""Shared fixtures. The kernel is compiled (or loaded from numba's cache) once
per session by the first test that runs it; nothing here re-jits per test.

The suite runs with ``QUADSMC_OPTION_LOOPS=all`` (quadsmc/settings.py): its
tests move every parameter, and one specialisation with every option loop
compiles once, where the default (per table, only the loops it uses) would
compile one for each of the ~30 sets of options the tests use. The default
itself is tested in tests/test_paths.py and tests/test_warm.py, which unset
it; a row's numbers are the same either way (test_paths)."""
import os

os.environ.setdefault("QUADSMC_OPTION_LOOPS", "all")
# OpenBLAS's own threads (before numpy loads it): with numba's worker threads
# on the same two cores, a 2x2 solve in scipy.linalg.expm took 2-8 ms instead
# of microseconds (test_observer's closed form: 3-10 s instead of 0.7 s). The
# tests' matrices are tiny; one BLAS thread is what they need.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import quadsmc.engine  # noqa: E402, F401 - numba set up (wide vectors, threads) before a test imports the core
from quadsmc.core import layout as L  # noqa: E402

#: The option-loop mask of that one specialisation. Tests that call the
#: drivers directly (core.blocked.run_traced, run_batch_blocked) pass it, so
#: that they run on the code run_table compiled instead of compiling a
#: specialisation per table (each is 20-60 s on a cold cache). That the mask
#: never changes a row's numbers is tested in test_paths.py (and, row by row
#: on each row's own mask, in the slow tier of test_blocked.py).
SESSION_PATHS = (True,) * L.N_PATHS

TIERS = ("fast", "slow", "all")


def pytest_addoption(parser):
    # argparse's choices: an unknown tier is a usage error (exit 4), not an empty run
    parser.addoption("--tier", choices=TIERS, default="fast",
                     help="which tests to run: fast (default, every test not marked slow), "
                          "slow (only those marked slow) or all")


# --------------------------------------------------------------------------
# The session's compile, beside the first tests.
#
# On a cold cache the session's one specialisation takes 45-100 s to compile.
# The run's first process (the xdist controller, or the only process without
# xdist) starts that compile in a process of its own, ``quadsweep warmup``'s
# (which on a cold cache brings its reverse helper, quadsmc/engine/reverse.py),
# and every process that runs tests holds its first numba dispatch until that
# process has ended, then loads the kernels from the cache: no two processes
# compile the same kernel. On a warm cache it loads and exits in a second.
# --------------------------------------------------------------------------
_WARMUP_ENV = "QUADSMC_TEST_WARMUP_PID"
WARMUP = "import quadsmc.engine\nfrom quadsmc.engine.warmup import warm\nwarm()\n"


def _start_warmup(config):
    import subprocess
    import sys
    import tempfile
    if os.environ.get(_WARMUP_ENV) or os.environ.get("QUADSMC_NO_JIT", "") not in ("", "0"):
        return          # a worker (the controller started it) or no compile at all
    err = tempfile.TemporaryFile()  # noqa: SIM115 - read and closed in pytest_unconfigure
    proc = subprocess.Popen([sys.executable, "-c", WARMUP], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=err)
    proc.err = err
    config._quadsmc_warmup = [proc]
    os.environ[_WARMUP_ENV] = str(proc.pid)     # inherited by the workers


def _pid_running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:     # a zombie has ended
            return fh.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def _hold_first_dispatch_until_warm():
    """Patch numba's compile-or-load entry so that this process's first call
    of any kernel waits for the warm-up process to end (then unpatch)."""
    import time

    from numba.core import dispatcher
    pid = int(os.environ.get(_WARMUP_ENV) or 0)
    if not pid:
        return
    real = dispatcher.Dispatcher._compile_for_args

    def first(self, *args, **kws):
        dispatcher.Dispatcher._compile_for_args = real
        deadline = time.monotonic() + 1800
        while _pid_running(pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        return real(self, *args, **kws)
    dispatcher.Dispatcher._compile_for_args = first


def pytest_configure(config):
    if not hasattr(config, "workerinput"):      # the controller, or a run without xdist
        _start_warmup(config)
    _hold_first_dispatch_until_warm()


def pytest_unconfigure(config):
    for proc in getattr(config, "_quadsmc_warmup", ()):
        if proc.poll() is None:     # a run that ended before the warm-up (one quick file)
            proc.terminate()
            proc.wait()
        elif proc.returncode != 0:  # said, though the tests that compiled again have run
            proc.err.seek(0)
            err = proc.err.read().decode(errors="replace").strip().splitlines()
            print(f"\nthe session's warm-up process failed ({proc.returncode}): "
                  f"{err[-1] if err else ''}")
        proc.err.close()


def pytest_collection_modifyitems(config, items):
    tier = config.getoption("--tier")
    if tier == "all":
        return
    keep, drop = [], []
    for item in items:
        slow = item.get_closest_marker("slow") is not None
        (keep if slow == (tier == "slow") else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture(scope="session")
def paper_run():
    """The paper scenario, traced at every step (one 20 s run for the session)."""
    from quadsmc import simulate
    return simulate(every=1)


def one_line_refusal(r, fragment=""):
    """A CliRunner result that is a refusal: exit 2, exactly one line on
    stderr (``error: ...``, holding ``fragment``), no traceback."""
    assert r.exit_code == 2, (r.exit_code, r.output)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.output
    assert fragment in lines[0], (fragment, lines[0])


def snapshot(root) -> dict:
    """Every path under ``root`` (links not followed): a file's bytes, a
    link's target, anything else its file type (stat.S_IFDIR for a directory)."""
    import stat
    from pathlib import Path
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode):
                out[str(p.relative_to(root))] = p.read_bytes()
            elif stat.S_ISLNK(st.st_mode):
                out[str(p.relative_to(root))] = ("link", os.readlink(p))
            else:
                out[str(p.relative_to(root))] = stat.S_IFMT(st.st_mode)
    return out


def stop_after(k):
    """A sweep executor that is interrupted (KeyboardInterrupt) before chunk ``k``."""
    def ex(todo, compute):
        for i, (a, b) in enumerate(todo):
            if i == k:
                raise KeyboardInterrupt
            yield a, b, compute(a, b)
    return ex


def quick_save(fig, path, fmt=("png",)):
    """A stand-in for quadsmc.figures.plots._save: a tiny PNG per format, written as
    the figure saver writes (atomically, with a write token), for tests about
    where figures go and what they may replace, not about drawing them."""
    from pathlib import Path

    from quadsmc.figures import plots
    from quadsmc.files import owned
    plots.release(fig)
    out = []
    for f in fmt:
        p = Path(f"{path}.{f}")
        plots.check_figure_target(p)
        with owned.OwnedWrite(p) as w:
            w.fh.write(b"\x89PNG\r\n\x1a\n" + w.token.encode())
        out.append(p)
    return out


def interrupted(defn, out, chunk_size, k):
    """Run ``defn`` into ``out`` and interrupt it before chunk ``k``; its
    parts directory."""
    from quadsmc.study.sweep import parts_dir, run_sweep
    with pytest.raises(KeyboardInterrupt):
        run_sweep(defn, out, chunk_size=chunk_size, executor=stop_after(k))
    return parts_dir(out)


def trace_col(name):
    return L.TRACE_NAMES.index(name)


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(20181031)


class FigureLog:
    """The sweep figures (quadsmc.figures.plots._save) a test made, in either tier."""

    def __init__(self, rendered):
        self.rendered = rendered
        self.paths = []

    def made(self, folder, pattern="*"):
        """The figure files made in ``folder`` whose names match ``pattern``;
        when rendered, each is checked to be on disk."""
        from fnmatch import fnmatch
        got = sorted(p for p in self.paths if p.parent == folder and fnmatch(p.name, pattern))
        if self.rendered:
            assert all(p.is_file() and p.stat().st_size > 1000 for p in got), got
        return got


@pytest.fixture(params=[pytest.param(False, id="built"),
                        pytest.param(True, id="rendered", marks=pytest.mark.slow)])
def figures(request, monkeypatch):
    """Run a test twice: in the fast tier with each sweep figure built (its
    data, axes, labels and legends made by the code under test) but not
    rendered (the PNG/SVG drawing, about 3/4 of a figure's cost, skipped: no
    file is written), and in the slow tier rendered as usual. The log holds
    the paths either way. The fast tier still renders figures for real in the
    tests that do not take this fixture (test_sweep, test_results, test_cli)."""
    from pathlib import Path

    from quadsmc.figures import plots
    from quadsmc.files import owned
    log = FigureLog(request.param)
    real = plots._save

    def where_it_lands(p):
        # figures are drawn in a temporary directory, then moved beside the result
        return p.parent.parent / p.name if owned.TEMP_PATTERN.fullmatch(p.parent.name) else p

    def save(fig, path, fmt):
        if log.rendered:
            out = real(fig, path, fmt)
        else:       # a stand-in file with quadsmc's write token, so that it is moved as a figure
            out = []
            for f in fmt:
                p = Path(f"{path}.{f}")
                plots.check_figure_target(p)
                out.append(owned.write_text_with_token(p, lambda token: token))
            plots.release(fig)
        log.paths.extend(where_it_lands(p) for p in out)
        return out
    monkeypatch.setattr(plots, "_save", save)
    return log
