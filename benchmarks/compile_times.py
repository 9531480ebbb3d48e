"""What each kernel costs to compile: one process, an empty cache.

    python -m benchmarks.compile_times [--paths all | BASELINE,LAG | ""]
        [--json PATH]

A fresh process with an empty ``NUMBA_CACHE_DIR`` runs ``quadsmc.engine.warmup.warm`` for the option-path
mask (``--paths``: ``all``, a comma-separated list of ``layout.BLOCK_PATHS``
names, or ``""`` for the paper scenario's) while a listener on numba's
``numba:compile`` events times each compile, inclusive and exclusive of the
compiles it triggers (a caller's compile types its callees). The exclusive
times add up to the whole. ~45 s for ``BASELINE``, ~90 s for ``all`` on the
2-CPU machine we measure on.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_SNIPPET = r"""
import json, sys, time
from numba.core import event
from quadsmc.core import layout as L
from quadsmc.engine.warmup import warm
arg = sys.argv[1]
if arg == "all":
    mask = (True,) * L.N_PATHS
else:
    names = {p for p in arg.split(",") if p}
    mask = tuple(p in names for p in L.BLOCK_PATHS)
stack, excl, incl = [], {}, {}
class Timer(event.Listener):
    def on_start(self, e):
        stack.append([e.data["dispatcher"].py_func.__qualname__, time.perf_counter(), 0.0])
    def on_end(self, e):
        name, t0, child = stack.pop()
        d = time.perf_counter() - t0
        excl[name] = excl.get(name, 0.0) + d - child
        incl[name] = incl.get(name, 0.0) + d
        if stack:
            stack[-1][2] += d
event.register("numba:compile", Timer())
t0 = time.perf_counter()
warm(paths=mask)
print(json.dumps({"seconds": time.perf_counter() - t0, "exclusive": excl, "inclusive": incl,
                  "paths": [p for p, m in zip(L.BLOCK_PATHS, mask) if m]}))
"""


def measure(paths: str, python: str = sys.executable) -> dict:
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for k in ("QUADSMC_OPTION_LOOPS", "QUADSMC_NO_JIT"):
            env.pop(k, None)
        r = subprocess.run([python, "-c", _SNIPPET, paths], capture_output=True, text=True,
                           env=env, cwd=cache)
        if r.returncode != 0:
            raise SystemExit(f"compile_times --paths {paths!r} failed: {r.stderr.strip()[-300:]}")
        return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compile_times",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", action="append", default=None,
                    help="option-path mask: all, NAME,NAME or '' (repeatable; default: '' and all)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    out = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "runs": {}}
    for paths in args.paths if args.paths is not None else ["", "all"]:
        res = measure(paths)
        out["runs"][paths or "(paper)"] = res
        loops = {n: t for n, t in res["exclusive"].items() if n.startswith(("_loop_", "_fix_"))}
        print(f"paths {paths or '(paper)'}: {res['seconds']:.1f} s in all, lane loops "
              f"{sum(loops.values()):.1f} s")
        for n, t in sorted(res["exclusive"].items(), key=lambda kv: -kv[1]):
            if t >= 0.3:
                print(f"  {n:32s} {t:6.2f} s  (with callees {res['inclusive'][n]:6.2f} s)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
