"""A cold compile on two cores: a helper process compiles lane loops from the
start of a step while this one compiles the set-up kernels and loops from the
end of a step.

numba compiles one function at a time: a cold compile of what a run needs is
about 27 s of one core on the 2-CPU machine we measure on
(benchmarks/README.md). The kernels are cached on disk (``cache=True``), and a
dispatcher asked for a signature looks in the cache first, so two processes
can share the work through the cache:

* **the helper** (``python -m quadsmc._precompile``) compiles the lane loops
  every step runs (:data:`COMMON`) in the order of a step, then reads the
  option-path mask on its stdin, compiles that mask's option loops
  (:data:`OPTION`), the step function ``_run_steps`` and the sweep driver's
  ``_phase``;
* **this process** starts it at once, compiles the set-up kernels (finding a
  study's mask needs them), sends the mask, and then compiles the same lists
  from their other ends, each loop only while the helper has not cached it;
  once the helper has cached ``_run_steps`` it compiles the trace driver
  (which calls it) while the helper compiles ``_phase``;
* then it waits for the helper and loads what the helper cached.

Where the two meet, a loop may be compiled by both (a few seconds lost; the
same bits, numba caches by signature). Whatever goes wrong in the helper
(killed, no second core, an unwritable cache), this process compiles the rest
itself: the helper can only save time, never change a result. Used by
:func:`quadsmc.warm.warm` (the CLI, ``quadsweep warmup``) when a compile is
coming; a program that calls :func:`quadsmc.run_table` directly compiles on
one core, as numba does.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

#: The lane loops every step runs, in the order ``_run_steps`` calls them,
#: each with the names of the arguments it takes there; a name gives the
#: type (:func:`signature`). ``tests/test_precompile.py`` checks the names
#: against each loop's parameters and a cold compile's signatures.
COMMON = (
    ("_loop_disturbance", ("w", "dd", "nl", "n")),
    ("_fix_disturbance", ("w", "dd", "n")),
    ("_loop_trig", ("w", "nl")),
    ("_fix_trig", ("w",)),
    ("_loop_law1", ("w", "nl")),
    ("_loop_law2", ("w", "nl")),
    ("_loop_law3", ("w", "nl", "n")),
    ("_loop_metrics", ("w", "nl", "n", "late")),
    ("_loop_stage", ("w", "dd", "nl")),
    ("_loop_last", ("w", "nl", "n", "h")),
)

#: Each option loop (``layout.BLOCK_PATHS`` name -> the loops that path runs).
OPTION = {
    "REF": (("_loop_ref", ("w", "nl", "t")),),
    "STEP": (("_loop_steps", ("w", "dd", "nl", "n")),),
    "HARM2": (("_loop_harmonic2", ("w", "dd", "nl", "n")),),
    "MATCHED": (("_loop_matched", ("w", "dd", "nl", "n")),),
    "DNOISE": (("_loop_disturbance_noise", ("w", "dd", "nl")),),
    "NOISE": (("_loop_noise", ("w", "nl")), ("_loop_measured_trig", ("w", "nl"))),
    "POS": (("_loop_position", ("w", "nl", "n", "t")),),
    "POW": (("_loop_pow", ("w", "nl")),),
    "TANH": (("_loop_tanh", ("w", "nl")),),
    "BASELINE": (("_loop_baselines", ("w", "nl")),),
    "LAG": (("_loop_lag", ("w", "nl", "n")),),
}

#: Seconds to wait for the helper before compiling the rest here.
WAIT_SECONDS = 900


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def signature(names) -> tuple:
    """numba argument types for argument names of :data:`COMMON` /
    :data:`OPTION`: the block's work array ``w`` and a stage slice ``dd``
    (1-D C-contiguous float64), ``nl`` and ``n`` (int64), ``t`` and ``h``
    (float64), ``late`` (bool)."""
    from numba import types
    arr = types.Array(types.float64, 1, "C")
    kinds = {"w": arr, "dd": arr, "nl": types.int64, "n": types.int64, "t": types.float64,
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


def _cache_writable() -> bool:
    from ._cache import kernel_cache_dir
    root = kernel_cache_dir()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(root, os.W_OK)


def start() -> subprocess.Popen | None:
    """Start the helper, or None where it cannot help: one usable CPU,
    kernels not compiled (``QUADSMC_NO_JIT``), or no on-disk cache to share.
    It waits for :func:`send_mask` after its common loops."""
    from .core.jit import DISABLED
    if DISABLED or usable_cpus() < 2 or not _cache_writable():
        return None
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    try:
        return subprocess.Popen([sys.executable, "-m", "quadsmc._precompile"], env=env,
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, text=True)
    except OSError:
        return None


def send_mask(helper: subprocess.Popen, mask) -> None:
    """Tell the helper which option loops to compile (and for which mask the
    step function)."""
    try:
        helper.stdin.write("".join("1" if m else "0" for m in mask) + "\n")
        helper.stdin.close()
    except (OSError, ValueError):   # the helper is gone: this process compiles it all
        pass


def _cached(name) -> bool:
    from .core import blocked
    from .warm import _cached as cached
    return cached(getattr(blocked, name))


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


def compile_from_end(helper: subprocess.Popen, mask) -> list[str]:
    """Compile the option loops of ``mask`` and then :data:`COMMON`, each list
    from its end, stopping in each at the first loop the helper has cached
    (and altogether once the helper has exited); the first loop of each list
    is the helper's, so that a list of one is not compiled twice. Returns the
    names compiled here."""
    from .core import blocked
    option = loops(mask)[len(COMMON):]
    done = []
    for part in (option, list(COMMON)):
        for name, names in reversed(part[1:]):
            if helper.poll() is not None:
                return done
            if _cached(name):
                break
            getattr(blocked, name).compile(signature(names))
            done.append(name)
    return done


def compile_traced(helper: subprocess.Popen, mask, poll: float = 0.1) -> bool:
    """Once the helper has cached ``_run_steps`` for ``mask``, compile the
    trace driver here (on no row: nothing runs); False (nothing compiled) if
    the helper exits first."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    from .warm import _cached as cached
    while not cached(blocked._run_steps, mask):
        if helper.poll() is not None:
            return False
        time.sleep(poll)
    blocked._run_traced(np.zeros((0, L.N_PARAMS)), np.zeros(0, dtype=np.int64), 1,
                        np.zeros((0, 1, L.N_TRACE)), np.zeros(0, dtype=np.int64),
                        np.zeros((0, L.N_METRICS)), *blocked.switches(mask))
    return True


def finish(helper: subprocess.Popen | None, *, wait: bool = True) -> bool:
    """Wait for the helper (``wait=False``: stop it now), killing it after
    :data:`WAIT_SECONDS`; True if it compiled its share."""
    if helper is None:
        return False
    try:
        if not wait:
            helper.kill()
        return helper.wait(timeout=WAIT_SECONDS) == 0
    except subprocess.TimeoutExpired:
        return False
    finally:
        if helper.poll() is None:
            helper.kill()
            helper.wait()
        if helper.stdin is not None and not helper.stdin.closed:
            try:
                helper.stdin.close()
            except OSError:
                pass


def _helper() -> int:
    """The helper's share (see the module's docstring); its exit code."""
    import numpy as np

    from .core import blocked
    from .core import layout as L
    for name, names in COMMON:
        if _cached(name):       # this process got there from the other end
            break
        getattr(blocked, name).compile(signature(names))
    text = sys.stdin.readline().strip()
    if len(text) != L.N_PATHS or set(text) - {"0", "1"}:
        return 0 if text == "" else 2      # no mask: nothing more to do
    mask = tuple(c == "1" for c in text)
    for name, names in loops(mask)[len(COMMON):]:
        if _cached(name):
            break
        getattr(blocked, name).compile(signature(names))
    # the step function and the sweep driver, each called on no step or no
    # block: compiled for exactly the types the drivers pass, nothing run
    W = blocked._zeros_aligned(1, L.N_ROWS * L.LANES)
    paths = np.zeros((1, L.N_PATHS), dtype=np.int64)
    flags = blocked.switches(mask)
    blocked._run_steps(W[0], np.zeros(3 * L.DD_AT), 0, 0, 1, L.LANES, 0, paths[0], *flags)
    blocked._phase(W, 0, 0, 0, 0, 1, L.LANES, paths, np.zeros(1, dtype=np.int64), *flags)
    return 0


if __name__ == "__main__":
    sys.exit(_helper())
