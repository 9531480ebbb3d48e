"""The other half of a cold compile: the step loop's option loops, last first.

On a cold cache most of a first run's compile is numba typing the lane loops
that the step loop (``core/blocked.py`` ``_run_steps``) calls, one after
another, in the order it calls them, on one core. Each of those loops is a
cached numba function of its own, so a second process that compiles them in
the opposite order leaves in the cache the ones the first process has not
reached yet; when it reaches them it loads them. The two meet in the middle.
:func:`quadsmc.engine.warmup.warm` starts ``python -m quadsmc.engine.reverse
MASK`` beside its own compile when one is coming (``QUADSMC_COMPILE_HELPER=0``
turns it off) and stops it when its own compile ends.

The reverse pass is a function built from the step loop's own source: every
call of a numba function in its loop body, last first, each once, and of the
calls guarded by an option switch (``if pow_on is not None and ...``) only
those the mask compiles in. It is typed with the step loop's argument types
and never run. If it ever typed a call differently from the step loop, the
first process would compile that loop itself, as it would without it: the
helper can cost time, never change a result.
"""
from __future__ import annotations

import ast
import inspect
import sys
import textwrap


def _guards(node: ast.AST) -> set[str]:
    """The switch names (``pow_on`` ...) an ``if`` test requires to be on."""
    return {n.left.id for n in ast.walk(node) if isinstance(n, ast.Compare)
            and isinstance(n.left, ast.Name) and any(isinstance(o, ast.IsNot) for o in n.ops)}


def reverse_source(run_steps, on: set[str]) -> str:
    """``run_steps``' source with its step loop replaced by the calls of
    kernels in the loop body, last first, each once; a call under an ``if``
    that tests a switch (``X is not None``) only if ``X`` is in ``on``."""
    from numba.core.registry import CPUDispatcher
    func = ast.parse(textwrap.dedent(inspect.getsource(run_steps))).body[0]
    assert isinstance(func, ast.FunctionDef)
    func.decorator_list = []
    func.name = "_reverse_steps"
    glb = run_steps.__globals__
    loop = next(s for s in func.body if isinstance(s, ast.For))
    off: set[int] = set()
    for node in ast.walk(loop):
        if isinstance(node, ast.If) and not _guards(node.test) <= on:
            off |= {id(c) for stmt in node.body for c in ast.walk(stmt)}
    calls, seen = [], set()
    for node in sorted((n for n in ast.walk(loop) if isinstance(n, ast.Call)),
                       key=lambda n: (n.lineno, n.col_offset)):
        if (id(node) not in off and isinstance(node.func, ast.Name)
                and isinstance(glb.get(node.func.id), CPUDispatcher)):
            key = ast.dump(node)
            if key not in seen:
                seen.add(key)
                calls.append(node)
    assert isinstance(loop.target, ast.Name) and isinstance(loop.iter, ast.Call)
    start = [ast.parse(f"{loop.target.id} = {ast.unparse(loop.iter.args[0])}").body[0],
             ast.parse("n_far = 0").body[0]]
    at = func.body.index(loop)
    func.body[at:at + 1] = start + [ast.Expr(c) for c in reversed(calls)]
    return ast.unparse(ast.fix_missing_locations(func))


def compile_reverse(mask) -> None:
    """Compile (into numba's cache) the option loops the step loop calls
    under ``mask`` (one bool per ``core.layout.BLOCK_PATHS``), last first."""
    import numba
    import numpy as np
    from numba import types

    from quadsmc.core import blocked
    from quadsmc.core import layout as L
    steps = blocked._run_steps.py_func
    params = list(inspect.signature(steps).parameters)
    switches = params[-L.N_PATHS:]          # pow_on ... wind_on, in BLOCK_PATHS order
    on = {s for s, m in zip(switches, mask) if m}
    namespace = dict(steps.__globals__)
    exec(reverse_source(steps, on), namespace)  # noqa: S102 - the package's own source
    rev = numba.njit(nogil=True, error_model="numpy")(namespace["_reverse_steps"])
    arr = numba.typeof(np.zeros(4))
    ints = numba.typeof(np.zeros(4, dtype=np.int64))
    # the step loop's arguments as _phase passes them (core.blocked.switches: 1 or None)
    rev.compile((arr, arr, types.int64, types.int64, types.int64, types.int64, ints)
                + tuple(types.int64 if m else types.none for m in mask))


def _exit_with(parent: int) -> None:
    """End this process when its parent has (killed before it could stop us)."""
    import os
    import threading
    import time

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)
    threading.Thread(target=watch, daemon=True).start()


def main(argv: list[str]) -> int:
    """``python -m quadsmc.engine.reverse 010011000000 PID``: the mask as 0/1
    and the parent's process id (given, not read: a parent killed before this
    process started must still end it)."""
    import quadsmc.engine  # noqa: F401 - numba set up as the parent has it, before numba loads
    _exit_with(int(argv[1]))
    compile_reverse(tuple(c == "1" for c in argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
