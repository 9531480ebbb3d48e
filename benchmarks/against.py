"""The paper scenario's sweep driver against another checkout's, in one run.

    python -m benchmarks.against --python OTHER/.venv/bin/python [--pairs 4]
        [--n 5000] [--horizon 4] [--threads 2] [--json PATH]

e.g. the kernel before the rewrite: ``git worktree add /tmp/oldk cc6fbb0``, a
venv there (``pip install -e .``), then ``--python /tmp/oldk/.venv/bin/python``.

Each measurement is a fresh process of one interpreter (its own installed
``quadsmc``; run from a temporary directory so that this checkout is not
imported by mistake) that builds the benchmark table of
``benchmarks.baselines.bench_table`` (the paper scenario, amplitudes
U(0.1, 1) and phases U(−π, π) on every channel, the same draws), loads or
compiles ``run_batch_blocked`` on one row, then times it on the table, best of
``--repeats``. The two interpreters alternate (this one first in even pairs,
the other first in odd ones) so that a change of the machine's load hits both;
the table gives each one's best and median over the pairs, in ns per
sample-step, and their ratio. Both must give the same number of diverged
samples and the same sum of ``rms_e_alt``, to the bit (the two kernels'
metrics are bit-identical on this scenario).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: run in the measured interpreter; argv: n, horizon, threads, repeats
_SNIPPET = r"""
import json, sys, time
import numpy as np
import numba
import quadsmc
try:                      # this layout: numba set up and the worker threads installed by the engine
    import quadsmc.engine
    from quadsmc.scenario.params import make_table
except ImportError:       # a checkout from before the layout by stage: import quadsmc did it
    from quadsmc.params import make_table
from quadsmc.core import layout as L
from quadsmc.core.blocked import run_batch_blocked
n, horizon, threads, repeats = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
numba.set_num_threads(threads)
over = {"sim.horizon": horizon}
for k, ch in enumerate(("roll", "pitch", "yaw", "alt")):
    over[f"dist.{ch}.amplitude"] = np.random.default_rng([2018, k, 0]).uniform(0.1, 1.0, n)
    over[f"dist.{ch}.phase"] = np.random.default_rng([2018, k, 1]).uniform(-np.pi, np.pi, n)
table = make_table(n, over)
run_batch_blocked(table[:1].copy(), np.zeros((1, L.N_METRICS)))
best = float("inf")
for _ in range(repeats):
    m = np.zeros((n, L.N_METRICS))
    t0 = time.perf_counter()
    run_batch_blocked(table, m)
    best = min(best, time.perf_counter() - t0)
steps = int(round(horizon / table[0, L.P_DT]))
col = m[:, list(L.METRIC_NAMES).index("rms_e_alt")]
print(json.dumps({"seconds": best, "ns": best / (n * steps) * 1e9,
                  "check": [int(m[:, L.M_DIVERGED].sum()), float(np.nansum(col))]}))
"""


def _one(python: str, n: int, horizon: float, threads: int, repeats: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="against-") as cwd:
        proc = subprocess.run([python, "-c", _SNIPPET, str(n), str(horizon), str(threads),
                               str(repeats)], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{python} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _commit(python: str) -> str:
    """The git commit of the checkout ``python``'s quadsmc is installed from."""
    with tempfile.TemporaryDirectory() as cwd:
        src = subprocess.run([python, "-c", "import quadsmc, os; print(os.path.dirname("
                              "os.path.dirname(quadsmc.__file__)))"], cwd=cwd,
                             capture_output=True, text=True).stdout.strip()
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=src or ".",
                          capture_output=True, text=True).stdout.strip() or "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.against",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", required=True, help="the other checkout's interpreter")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--horizon", type=float, default=4.0, help="s (the study's T is 20 s)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="timed runs per process")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    names = {"this": sys.executable, "other": args.python}
    commits = {k: _commit(p) for k, p in names.items()}
    runs = {"this": [], "other": []}
    for k in range(args.pairs):
        order = ("this", "other") if k % 2 == 0 else ("other", "this")
        for who in order:
            r = _one(names[who], args.n, args.horizon, args.threads, args.repeats)
            runs[who].append(r)
            print(f"  pair {k + 1} {who} ({commits[who]}): {r['ns']:.1f} ns/sample-step, "
                  f"check {r['check']}", flush=True)
    ns = {who: [r["ns"] for r in rs] for who, rs in runs.items()}
    res = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "n": args.n,
           "horizon": args.horizon, "threads": args.threads, "pairs": args.pairs,
           "commits": commits, "pythons": names, "ns": ns,
           "best_ns": {w: min(v) for w, v in ns.items()},
           "median_ns": {w: statistics.median(v) for w, v in ns.items()}}
    res["ratio_best"] = res["best_ns"]["this"] / res["best_ns"]["other"]
    res["ratio_median"] = res["median_ns"]["this"] / res["median_ns"]["other"]
    checks = {json.dumps(r["check"]) for rs in runs.values() for r in rs}
    res["same_metrics"] = len(checks) == 1
    print(f"paper scenario, N = {args.n}, T = {args.horizon} s, {args.threads} threads, "
          f"{args.pairs} pairs (ns per sample-step):")
    print(f"  this  ({commits['this']}): best {res['best_ns']['this']:.1f}, "
          f"median {res['median_ns']['this']:.1f}")
    print(f"  other ({commits['other']}): best {res['best_ns']['other']:.1f}, "
          f"median {res['median_ns']['other']:.1f}")
    print(f"  this / other: {res['ratio_best']:.3f} (best), {res['ratio_median']:.3f} (median); "
          f"metrics {'agree' if res['same_metrics'] else 'DIFFER'}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0 if res["same_metrics"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
