"""A cold compile on two cores: a helper process and this one share out the
lane loops of a step, each compiled by exactly one of them.

numba compiles one function at a time: a cold compile of what a run needs is
about 27 s of one core on the 2-CPU machine we measure on
(benchmarks/README.md). The kernels are cached on disk (``cache=True``), and a
dispatcher asked for a signature looks in the cache first, so two processes
can share the work through the cache:

* **the helper** (``python -m quadsmc._precompile``) starts on the lane
  loops every step runs (:data:`COMMON`) while this process compiles the
  set-up kernels, then reads the option-path mask on its stdin and goes on
  with the mask's loops (:data:`OPTION` and what is left of :data:`COMMON`);
  once every loop of the mask is cached (its own and this process's), it
  compiles the step function ``_run_steps`` and the sweep driver's ``_phase``;
* **this process** starts it at once, compiles the set-up kernels (finding a
  study's mask needs them), sends the mask, and then compiles from the same
  lists whatever the helper has not taken; once the helper has cached
  ``_run_steps`` it compiles the trace driver (which calls it) while the
  helper compiles ``_phase``;
* then it waits for the helper and loads what the helper cached.

**Claims.** Each lane loop is compiled by whichever process
claims it first: a claim is a file created with ``O_EXCL`` in a directory
this process makes for the helper (:func:`claim`), and a loop's ``.done``
file beside it says it is compiled and saved (:func:`mark_done`; numba saves
before ``compile`` returns). Both take them largest first
(:data:`COMPILE_HINT`), so no loop is compiled twice, neither waits while
loops are left, and what one may still be compiling when the other runs out
is a short one; the helper then waits only for the loops this process is
still compiling, before the step function that calls them. (Until
2026-12-21 each process walked the lists from its own end and stopped at the
first loop the other had cached: a loop both were compiling was compiled
twice, and a study with one option loop left it to the helper while this
process idled; benchmarks/README.md has the times.)

The helper prints ``steps`` once ``_run_steps`` is saved, and ``loops
NAME,...`` (the lane loops it compiled) and ``compiled K`` (its own
compiles) at the end; it checks first that it would cache where
this process looks, for the same CPU key (else it exits at once), and stops
if this process is gone. Of the kernels that have several versions in the
cache (``_run_steps`` and ``_phase`` per option-path mask, ``_run_traced``,
``_finish_lane``, ``_fold``), each is compiled by one of the two processes
only: numba rewrites a kernel's whole index at each save, so two processes
saving different versions of one kernel could drop one of them. Its stderr
goes to :data:`LOG_FILE` beside the cache; :data:`HELPER_ENV` turns it off.

Whatever goes wrong in the helper (killed, no second core, an unwritable
cache), this process compiles the rest itself: the helper can only save
time, never change a result (the same bits: numba caches by signature).
Used by :func:`quadsmc.warm.warm` when a compile is coming: by the CLI and
``quadsweep warmup``, and by :func:`quadsmc.run_table` (so every library call,
sweeps and ``simulate`` included) before a call that would compile.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time

#: The lane loops every step runs, in the order ``_run_steps`` calls them,
#: each with the names of the arguments it takes there; a name gives the
#: type (:func:`signature`). ``tests/test_precompile.py`` checks the names
#: against each loop's parameters and a cold compile's signatures.
COMMON = (
    ("_loop_disturbance", ("w", "dd", "n")),
    ("_fix_disturbance", ("w", "dd", "n")),
    ("_loop_trig", ("w",)),
    ("_fix_trig", ("w",)),
    ("_loop_law1", ("w",)),
    ("_loop_law2", ("w",)),
    ("_loop_law3", ("w", "n")),
    ("_loop_metrics", ("w", "n", "late")),
    ("_loop_stage", ("w", "dd")),
    ("_loop_last", ("w", "n", "h")),
)

#: Each option loop (``layout.BLOCK_PATHS`` name -> the loops that path runs).
OPTION = {
    "REF": (("_loop_ref", ("w", "t")),),
    "STEP": (("_loop_steps", ("w", "dd", "n")),),
    "HARM2": (("_loop_harmonic2", ("w", "dd", "n")),),
    "MATCHED": (("_loop_matched", ("w", "dd", "n")),),
    "DNOISE": (("_loop_disturbance_noise", ("w", "dd")),),
    "NOISE": (("_loop_noise", ("w",)), ("_loop_measured_trig", ("w",))),
    "POS": (("_loop_position", ("w", "n", "t")),),
    "POW": (("_loop_pow", ("w",)),),
    "TANH": (("_loop_tanh", ("w",)),),
    "BASELINE": (("_loop_baselines", ("w",)),),
    "LAG": (("_loop_lag", ("w", "n")),),
}

#: Seconds each lane loop took to compile, with the jitted helpers it calls
#: (``python -m benchmarks.compile_times``: one process compiling every
#: option loop, the 2-CPU AMD EPYC of benchmarks/README.md, 2026-12-21,
#: benchmarks/results/2026-12-21-compile-times.json; they move by a third
#: with the machine's load): both processes claim them largest
#: first, so that what either is still compiling when the other runs out is
#: a short one. A hint for the order only: a wrong figure costs time, never a
#: result; ``tests/test_precompile.py`` requires one for every lane loop.
COMPILE_HINT = {
    "_loop_disturbance_noise": 7.2, "_loop_baselines": 4.0, "_loop_pow": 4.0,
    "_loop_law3": 3.7, "_loop_noise": 3.3, "_loop_metrics": 2.7, "_loop_law1": 2.6,
    "_loop_position": 2.4, "_loop_stage": 2.3, "_loop_harmonic2": 2.2,
    "_loop_matched": 2.1, "_loop_tanh": 1.9, "_loop_ref": 1.9, "_loop_disturbance": 1.7,
    "_loop_lag": 1.0, "_loop_steps": 1.0, "_loop_law2": 0.9, "_loop_trig": 0.9,
    "_fix_disturbance": 0.7, "_loop_last": 0.7, "_loop_measured_trig": 0.6, "_fix_trig": 0.2,
}


def largest_first(entries) -> list[tuple[str, tuple]]:
    """``entries`` ((name, argument names)) in the order the two processes
    claim them: by :data:`COMPILE_HINT`, largest first (2 s for a name
    without one)."""
    return sorted(entries, key=lambda e: -COMPILE_HINT.get(e[0], 2.0))


def shared(mask=None) -> list[tuple[str, tuple]]:
    """What the two processes share out for option-path ``mask``: its lane
    loops (:func:`loops`), largest first; without a mask (the helper, before
    this process has sent it), :data:`COMMON`'s."""
    return largest_first(COMMON if mask is None else loops(mask))


#: Seconds to wait for the helper before compiling the rest here.
WAIT_SECONDS = 900

#: Seconds between looks at the claims directory while the helper waits for
#: the loops this process is compiling.
POLL_SECONDS = 0.05


def claim(claims: str, name: str) -> bool:
    """Claim lane loop ``name`` for this process: True if no process had (the
    file ``claims/name`` is created here, atomically), False if another
    process has it. Any other failure to create the file (the directory gone,
    no file handles or inodes left) also says True: this process compiles
    the loop, at worst a second time, which costs time, never a result, and
    nobody waits for a claim that was never made."""
    try:
        os.close(os.open(os.path.join(claims, name), os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        return True
    except FileExistsError:
        return False
    except OSError:
        return True


def mark_done(claims: str, name: str) -> None:
    """Say that loop ``name``, claimed here, is compiled and in the cache."""
    try:
        os.close(os.open(os.path.join(claims, name + ".done"), os.O_CREAT | os.O_WRONLY, 0o600))
    except OSError:         # the directory is gone: nobody is waiting
        pass


def wait_done(claims: str, names, stop) -> bool:
    """Wait until every loop of ``names`` (claimed by the other process) is
    done; False if ``stop()`` says the other process is gone first, or the
    claims directory disappears."""
    left = list(names)
    while left:
        if not os.path.isdir(claims) or stop():
            return False
        left = [n for n in left if not os.path.exists(os.path.join(claims, n + ".done"))]
        if left:
            time.sleep(POLL_SECONDS)
    return True


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def signature(names) -> tuple:
    """numba argument types for argument names of :data:`COMMON` /
    :data:`OPTION`: the block's work array ``w`` and a stage slice ``dd``
    (1-D C-contiguous float64), ``n`` (int64), ``t`` and ``h``
    (float64), ``late`` (bool)."""
    from numba import types
    arr = types.Array(types.float64, 1, "C")
    kinds = {"w": arr, "dd": arr, "n": types.int64, "t": types.float64,
             "h": types.float64, "late": types.boolean}
    return tuple(kinds[a] for a in names)


def loops(mask) -> list[tuple[str, tuple]]:
    """The lane loops a step with option-path ``mask`` runs, as (name,
    argument names), in :data:`COMMON`'s order followed by the mask's
    option loops (in ``layout.BLOCK_PATHS`` order)."""
    from .core import layout as L
    out = list(COMMON)
    for path, on in zip(L.BLOCK_PATHS, mask):
        if on:
            out += OPTION[path]
    return out


#: ``QUADSMC_COMPILE_HELPER=0`` (or off/no/false) compiles on one core, in
#: the calling process: for a machine short of memory (the helper is a second
#: process of several hundred MB while it compiles) or a CPU quota below the
#: CPUs the process may run on.
HELPER_ENV = "QUADSMC_COMPILE_HELPER"

#: The file the helper's stderr goes to, beside the kernel cache.
LOG_FILE = "quadsmc-compile-helper.log"


def enabled() -> bool:
    """Whether :func:`start` may start a helper: the kernels are compiled
    (not ``QUADSMC_NO_JIT``), :data:`HELPER_ENV` does not turn it off, and
    there are two CPUs to use (usable CPUs and numba's thread limit)."""
    import numba

    from .core.jit import DISABLED
    off = os.environ.get(HELPER_ENV, "").strip().lower() in ("0", "off", "no", "false")
    return not (DISABLED or off or min(usable_cpus(), numba.config.NUMBA_NUM_THREADS) < 2)


def _cache_identity() -> tuple[str, str]:
    """Where numba caches the step function and the key of this CPU and
    numba build: a helper that would cache elsewhere or for another key
    cannot help (another checkout first on its path, other CPU features)."""
    from .core import blocked
    d = blocked._run_steps
    return str(d._cache._cache_path), repr(d.targetctx.codegen().magic_tuple())


def _cache_writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


class Helper:
    """The helper process and what it has said: it prints ``steps`` once
    ``_run_steps`` is in the cache, and at the end ``loops NAME,...`` (the
    lane loops it compiled) and ``compiled K`` (its own compiles); a reader
    thread queues its lines."""

    def __init__(self, proc: subprocess.Popen, claims: str | None = None):
        import queue
        import threading
        self.proc = proc
        #: the claims directory shared with the helper (:func:`claim`)
        self.claims = claims
        #: the lane loops the helper compiled (its ``loops`` line)
        self.loops: list[str] = []
        self.lines: queue.Queue = queue.Queue()
        self.compiled = 0
        self._said: set[str] = set()
        threading.Thread(target=self._read, daemon=True, name="quadsmc-helper-reader").start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.strip())
        self.lines.put(None)            # the helper's stdout closed: it has exited

    def poll(self):
        return self.proc.poll()

    def wait_for(self, word: str, timeout: float) -> bool:
        """True once the helper has said ``word``; False if it exits or
        ``timeout`` seconds pass first."""
        import queue
        deadline = time.monotonic() + timeout
        while word not in self._said:
            left = deadline - time.monotonic()
            if left <= 0 or None in self._said:
                return False
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                return False
            if line is None:
                self._said.add(None)
            else:
                self._said.add(line.split()[0] if line else "")
                if line.startswith("compiled "):
                    self.compiled = int(line.split()[1])
                elif line.startswith("loops"):
                    self.loops = [n for n in line[len("loops"):].strip().split(",") if n]
        return True


def start() -> Helper | None:
    """Start the helper, or None where it cannot help (:func:`enabled`; or no
    writable on-disk cache to share). It waits for :func:`send_mask` after
    its common loops."""
    if not enabled():
        return None
    cache_path, magic = _cache_identity()
    if not _cache_writable(cache_path):
        return None
    # this quadsmc first on the helper's path (-P: not the current directory)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    try:
        claims = tempfile.mkdtemp(prefix="quadsmc-claims-")
    except OSError:
        return None
    log = subprocess.DEVNULL
    try:
        try:
            log = open(os.path.join(cache_path, LOG_FILE), "w")
        except OSError:
            pass
        proc = subprocess.Popen(
            [sys.executable, "-P", "-m", "quadsmc._precompile", cache_path, magic, str(os.getpid()),
             claims],
            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True)
        return Helper(proc, claims)
    except OSError:
        shutil.rmtree(claims, ignore_errors=True)
        return None
    except BaseException:       # Ctrl-C, say: no helper, no claims left behind
        shutil.rmtree(claims, ignore_errors=True)
        raise
    finally:
        if log is not subprocess.DEVNULL:
            log.close()


def send_mask(helper: Helper, mask) -> None:
    """Tell the helper which option loops to compile (and for which mask the
    step function)."""
    try:
        helper.proc.stdin.write("".join("1" if m else "0" for m in mask) + "\n")
        helper.proc.stdin.close()
    except (OSError, ValueError):   # the helper is gone: this process compiles it all
        pass


def _cached(name, mask=None) -> bool:
    from .core import blocked
    from .warm import _cached as cached
    return cached(getattr(blocked, name), mask)


def compile_setup(table) -> None:
    """This process's first share: the kernels that set blocks up (finding
    ``table``'s option paths compiles them) and the packing between phases
    (``_compact`` on no block: compiled, nothing run)."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    blocked.table_paths(table)
    W = blocked._zeros_aligned(1, L.N_ROWS * L.LANES)
    slot = np.full(L.LANES, -1, dtype=np.int64)
    blocked._compact(W, 0, 1, slot, np.zeros(1, dtype=np.int64),
                     np.zeros((1, L.N_PATHS), dtype=np.int64), np.zeros((0, L.N_METRICS)), True)


def _walk(entries, stop, done: list, claims: str | None, theirs: list | None = None) -> bool:
    """Compile each lane loop of ``entries`` ((name, argument names)) that is
    not cached yet and that this process claims first (:func:`claim`; with
    no ``claims`` directory, every one), in order, appending the names
    compiled to ``done`` and those the other process has claimed to
    ``theirs``; False if ``stop()`` said to stop altogether."""
    from .core import blocked
    for name, names in entries:
        if stop():
            return False
        if _cached(name):
            continue
        if claims is not None and not claim(claims, name):
            if theirs is not None and name not in theirs:
                theirs.append(name)
            continue
        getattr(blocked, name).compile(signature(names))
        done.append(name)
        if claims is not None:
            mark_done(claims, name)
    return True


def compile_share(helper: Helper, mask) -> list[str]:
    """Compile what the two processes share for ``mask`` (:func:`shared`:
    largest first, as the helper does), each kernel only if this process
    claims it first; stop once the helper has exited. Returns the names
    compiled here."""
    done: list[str] = []
    _walk(shared(mask), lambda: helper.poll() is not None, done, helper.claims)
    return done


def compile_traced(helper: Helper, mask) -> bool:
    """Once the helper says ``_run_steps`` for ``mask`` is in the cache,
    compile the trace driver here (on no row: nothing runs); False (nothing
    compiled) if the helper exits or :data:`WAIT_SECONDS` pass first."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    if not helper.wait_for("steps", WAIT_SECONDS):
        return False
    blocked._run_traced(np.zeros((0, L.N_PARAMS)), np.zeros(0, dtype=np.int64), 1,
                        np.zeros((0, 1, L.N_TRACE)), np.zeros(0, dtype=np.int64),
                        np.zeros((0, L.N_METRICS)), *blocked.switches(mask))
    return True


def finish(helper: Helper | None, *, wait: bool = True) -> bool:
    """Wait for the helper (``wait=False``: stop it now), killing it after
    :data:`WAIT_SECONDS`; True if it compiled its share. Its own compile
    count is then ``helper.compiled``."""
    if helper is None:
        return False
    proc = helper.proc
    try:
        if not wait:
            proc.kill()
        code = proc.wait(timeout=WAIT_SECONDS)
        helper.wait_for("compiled", 5.0)        # its last line, if it got there
        return code == 0
    except subprocess.TimeoutExpired:
        return False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if helper.claims is not None:
            shutil.rmtree(helper.claims, ignore_errors=True)
        if proc.stdin is not None and not proc.stdin.closed:
            try:
                proc.stdin.close()
            except OSError:
                pass


def _misses() -> int:
    """Kernels compiled in this process (numba's cache-miss counters)."""
    from numba.core.registry import CPUDispatcher

    from .core import blocked
    from .warm import _hits_and_misses
    return _hits_and_misses({n: d for n, d in vars(blocked).items()
                             if isinstance(d, CPUDispatcher)})[1]


def _missed(entries) -> list[str]:
    """The lane loops of ``entries`` that this process compiled (numba's
    cache-miss counters: by its own walk, or inside a caller's compile)."""
    from .core import blocked
    return [n for n, _ in entries if sum(getattr(blocked, n).stats.cache_misses.values())]


def _helper(argv) -> int:
    """The helper's share (see the module's docstring); its arguments are the
    cache path and key it must share, the parent's pid and the claims
    directory. Its exit code: 0 done, 2 a bad mask, 3 a cache that is not
    the parent's, 4 the parent is gone."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    if len(argv) != 4 or (argv[0], argv[1]) != _cache_identity():
        return 3        # it would compile into another cache, or for another key
    parent, claims = int(argv[2]), argv[3]

    def orphaned() -> bool:
        if os.getppid() == parent:
            return False
        shutil.rmtree(claims, ignore_errors=True)       # nobody else will now
        return True

    def out(text: str) -> None:
        print(text, flush=True)
    theirs: list[str] = []          # loops the parent claimed first
    if not _walk(shared(), orphaned, [], claims, theirs):
        return 4
    text = sys.stdin.readline().strip()
    if len(text) != L.N_PATHS or set(text) - {"0", "1"}:
        out(f"loops {','.join(_missed(COMMON))}")
        out(f"compiled {_misses()}")
        return 0 if text == "" else 2      # no mask: nothing more to do
    mask = tuple(c == "1" for c in text)
    if not _walk(shared(mask), orphaned, [], claims, theirs):
        return 4
    # the step function calls them all: wait for the parent's share
    if not wait_done(claims, theirs, orphaned):
        return 4
    # the step function and the sweep driver, each called on no step or no
    # block: compiled for exactly the types the drivers pass, nothing run
    W = blocked._zeros_aligned(1, L.N_ROWS * L.LANES)
    paths = np.zeros((1, L.N_PATHS), dtype=np.int64)
    flags = blocked.switches(mask)
    blocked._run_steps(W[0], np.zeros(3 * L.DD_AT), 0, 0, 1, 0, paths[0], *flags)
    out("steps")                # cached (numba saves before the call returns)
    if orphaned():
        return 4
    blocked._phase(W, 0, 0, 0, 0, 1, paths, np.zeros(1, dtype=np.int64), *flags)
    out(f"loops {','.join(_missed(loops(mask)))}")
    out(f"compiled {_misses()}")
    return 0


if __name__ == "__main__":
    sys.exit(_helper(sys.argv[1:]))
