"""A cold compile on two cores: a helper process compiles part of the lane
loops into numba's on-disk cache while this process compiles the rest (a
dispatcher asked for a signature looks in the cache first).

The helper (``python -m quadsmc._precompile``) compiles :data:`COMMON`'s
loops while this process compiles the set-up kernels (finding a study's
option-path mask needs them) and then sends it the mask on its stdin. Both
then take the mask's loops largest first (:func:`loops`), each going to
whichever process claims it first: a file created with ``O_EXCL`` in a
directory the two share, and ``NAME.done`` once it is saved. Once every loop
is done the helper compiles ``_run_steps`` (marking it done) and ``_phase``,
this process the trace driver. A kernel with several versions in the cache
(the drivers, one per mask) is compiled by one process only: numba rewrites
a kernel's whole index at each save. If the helper fails, this process
compiles what is missing itself: time, never a result. The helper's stderr
(``compiled NAME`` lines) goes to :data:`LOG_FILE` beside the cache.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time

#: The lane loops every step runs, in ``_run_steps``' order, with the names
#: of the arguments it passes (:func:`signature` gives their types);
#: ``tests/test_precompile.py`` checks both against its source.
COMMON = (("_loop_disturbance", ("w", "dd", "n")), ("_fix_disturbance", ("w", "dd", "n")),
          ("_loop_trig", ("w",)), ("_fix_trig", ("w",)), ("_loop_law1", ("w",)),
          ("_loop_law2", ("w",)), ("_loop_law3", ("w", "n")),
          ("_loop_metrics", ("w", "n", "late")), ("_loop_stage", ("w", "dd")),
          ("_loop_last", ("w", "n", "h")))

#: Each option path (``layout.BLOCK_PATHS``) -> the lane loops it runs.
OPTION = {
    "REF": (("_loop_ref", ("w", "t")),), "STEP": (("_loop_steps", ("w", "dd", "n")),),
    "HARM2": (("_loop_harmonic2", ("w", "dd", "n")),),
    "MATCHED": (("_loop_matched", ("w", "dd", "n")),),
    "DNOISE": (("_loop_disturbance_noise", ("w", "dd")),),
    "NOISE": (("_loop_noise", ("w",)), ("_loop_measured_trig", ("w",))),
    "POS": (("_loop_position", ("w", "n", "t")),), "POW": (("_loop_pow", ("w",)),),
    "TANH": (("_loop_tanh", ("w",)),), "BASELINE": (("_loop_baselines", ("w",)),),
    "LAG": (("_loop_lag", ("w", "n")),),
}

#: Seconds each lane loop took to compile, callees included (``python -m
#: benchmarks.compile_times``, benchmarks/results/2026-12-21-compile-times.json):
#: the order of the claims only; a wrong figure costs time, never a result.
COMPILE_HINT = {
    "_loop_disturbance_noise": 7.2, "_loop_baselines": 4.0, "_loop_pow": 4.0,
    "_loop_law3": 3.7, "_loop_noise": 3.3, "_loop_metrics": 2.7, "_loop_law1": 2.6,
    "_loop_position": 2.4, "_loop_stage": 2.3, "_loop_harmonic2": 2.2,
    "_loop_matched": 2.1, "_loop_tanh": 1.9, "_loop_ref": 1.9, "_loop_disturbance": 1.7,
    "_loop_lag": 1.0, "_loop_steps": 1.0, "_loop_law2": 0.9, "_loop_trig": 0.9,
    "_fix_disturbance": 0.7, "_loop_last": 0.7, "_loop_measured_trig": 0.6, "_fix_trig": 0.2,
}

#: ``QUADSMC_COMPILE_HELPER=0`` (or off/no/false) compiles in this process
#: alone: for a machine short of memory (the helper takes several hundred MB
#: while it compiles) or a CPU quota below the CPUs the process may use.
HELPER_ENV = "QUADSMC_COMPILE_HELPER"
LOG_FILE = "quadsmc-compile-helper.log"
#: Seconds this process waits for the helper before compiling the rest itself.
WAIT_SECONDS = 900


def usable_cpus() -> int:
    """CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def enabled() -> bool:
    """Whether :func:`start` may start a helper: the kernels are compiled
    (not ``QUADSMC_NO_JIT``), :data:`HELPER_ENV` does not turn it off, and
    there are two CPUs to use (usable CPUs and numba's thread limit)."""
    import numba

    from .core.jit import DISABLED
    off = os.environ.get(HELPER_ENV, "").strip().lower() in ("0", "off", "no", "false")
    return not (DISABLED or off or min(usable_cpus(), numba.config.NUMBA_NUM_THREADS) < 2)


def loops(mask=None) -> list[tuple[str, tuple]]:
    """The lane loops a step with option-path ``mask`` runs (:data:`COMMON`'s
    alone without one), largest first by :data:`COMPILE_HINT`."""
    from .core.layout import BLOCK_PATHS
    out = list(COMMON) + [e for p, on in zip(BLOCK_PATHS, mask or ()) if on for e in OPTION[p]]
    return sorted(out, key=lambda e: -COMPILE_HINT.get(e[0], 2.0))


def signature(names) -> tuple:
    """numba types of :data:`COMMON`'s argument names: ``w`` and ``dd``
    1-D C-contiguous float64, ``n`` int64, ``t`` and ``h`` float64, ``late``
    bool."""
    from numba import types
    arr = types.Array(types.float64, 1, "C")
    kinds = {"w": arr, "dd": arr, "n": types.int64, "t": types.float64,
             "h": types.float64, "late": types.boolean}
    return tuple(kinds[a] for a in names)


def claim(claims: str, name: str, done: bool = False) -> bool:
    """Claim ``name`` (``done``: say it is compiled and saved): True if this
    process was first. A failure other than "another has it" (the directory
    gone) also says True: a second compile costs time, and nobody waits for
    a claim never made."""
    flags = os.O_CREAT | os.O_WRONLY | (0 if done else os.O_EXCL)
    try:
        os.close(os.open(os.path.join(claims, name + (".done" if done else "")), flags, 0o600))
        return True
    except FileExistsError:
        return False
    except OSError:
        return True


def wait_done(claims: str, names, alive, timeout: float = WAIT_SECONDS) -> bool:
    """Wait until each of ``names`` is marked done; False once ``alive()``
    says the other process is gone, the directory is, or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while any(not os.path.exists(os.path.join(claims, n + ".done")) for n in names):
        if not (alive() and os.path.isdir(claims)) or time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _share(entries, claims: str, alive, log=None) -> list[str]:
    """Compile each lane loop of ``entries`` this process claims first, while
    ``alive()``; returns those the other process claimed."""
    from .core import blocked
    theirs = []
    for name, names in entries:
        if not alive():
            break
        if claim(claims, name):
            getattr(blocked, name).compile(signature(names))
            claim(claims, name, done=True)
            if log:
                print(f"compiled {name}", file=log, flush=True)
        else:
            theirs.append(name)
    return theirs


def start() -> subprocess.Popen | None:
    """Start the helper (its ``claims`` attribute: the directory the two
    share), or None where it cannot help: not :func:`enabled`, or no
    writable cache to share."""
    from ._cache import kernel_cache_dir
    if not enabled():
        return None
    cache = kernel_cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        claims = tempfile.mkdtemp(prefix="quadsmc-claims-")
    except OSError:
        return None
    # this quadsmc first on the helper's path (-P: not the current directory)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))
    try:
        with open(cache / LOG_FILE, "w") as log:
            proc = subprocess.Popen([sys.executable, "-P", "-m", __name__, claims, str(os.getpid())],
                                    env=env, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=log, text=True)
    except BaseException as e:      # no helper, no claims left behind (Ctrl-C included)
        shutil.rmtree(claims, ignore_errors=True)
        if isinstance(e, OSError):
            return None
        raise
    proc.claims = claims
    return proc


def compile_setup(table) -> None:
    """The set-up kernels (finding ``table``'s mask compiles them) and the
    packing between phases (``_compact`` on no block: compiled, nothing run)."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    blocked.table_paths(table)
    W = blocked._zeros_aligned(1, L.N_ROWS * L.LANES)
    blocked._compact(W, 0, 1, np.full(L.LANES, -1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                     np.zeros((1, L.N_PATHS), dtype=np.int64), np.zeros((0, L.N_METRICS)), True)


def share(helper: subprocess.Popen, mask) -> None:
    """This process's part once the set-up kernels are here: send the helper
    ``mask``, compile the lane loops it claims first, then the trace driver
    once the helper's ``_run_steps`` is saved, and wait for the helper."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    try:
        helper.stdin.write("".join("1" if m else "0" for m in mask) + "\n")
        helper.stdin.close()
    except OSError:     # the helper is gone: this process compiles it all
        return
    alive = lambda: helper.poll() is None       # noqa: E731
    _share(loops(mask), helper.claims, alive)
    if wait_done(helper.claims, ["_run_steps"], alive):
        blocked._run_traced(np.zeros((0, L.N_PARAMS)), np.zeros(0, dtype=np.int64), 1,
                            np.zeros((0, 1, L.N_TRACE)), np.zeros(0, dtype=np.int64),
                            np.zeros((0, L.N_METRICS)), *blocked.switches(mask))
        try:
            helper.wait(timeout=WAIT_SECONDS)
        except subprocess.TimeoutExpired:
            pass


def stop(helper: subprocess.Popen | None) -> None:
    """Stop the helper if it still runs and remove the claims."""
    if helper is not None:
        if helper.poll() is None:
            helper.kill()
            helper.wait()
        try:
            helper.stdin.close()
        except OSError:     # a mask it never read
            pass
        shutil.rmtree(helper.claims, ignore_errors=True)


def _helper(claims: str, parent: int) -> int:
    """The helper's part; exit code 0 done, 2 a bad mask, 4 the parent gone."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    alive = lambda: os.getppid() == parent      # noqa: E731
    theirs = _share(loops(), claims, alive, sys.stderr)
    text = sys.stdin.readline().strip()
    if len(text) != L.N_PATHS or set(text) - {"0", "1"}:
        return 0 if text == "" else 2           # no mask: nothing more to do
    mask = tuple(c == "1" for c in text)
    theirs += _share(loops(mask), claims, alive, sys.stderr)
    if not (alive() and wait_done(claims, theirs, alive)):   # _run_steps calls them all
        return 4
    # each driver on no step or no block: compiled for the types the drivers pass
    W = blocked._zeros_aligned(1, L.N_ROWS * L.LANES)
    paths = np.zeros((1, L.N_PATHS), dtype=np.int64)
    flags = blocked.switches(mask)
    blocked._run_steps(W[0], np.zeros(3 * L.DD_AT), 0, 0, 1, 0, paths[0], *flags)
    claim(claims, "_run_steps", done=True)
    print("compiled _run_steps", file=sys.stderr, flush=True)
    blocked._phase(W, 0, 0, 0, 0, 1, paths, np.zeros(1, dtype=np.int64), *flags)
    print("compiled _phase", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_helper(sys.argv[1], int(sys.argv[2])))
