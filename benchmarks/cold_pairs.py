"""Cold compiles of this checkout against another's, alternating, in one run.

    python -m benchmarks.cold_pairs --python OTHER/.venv/bin/python
        [--rounds 3] [--sweeps "" compare] [--json PATH]

Each measurement is a fresh ``quadsweep warmup [SWEEP]`` (the compile a first
run of that study waits for, start-up included, nothing simulated but the
warm-up's tiny table) of one interpreter, with an empty ``NUMBA_CACHE_DIR``
of its own. A cold compile takes 15-30 s on the 2-CPU machine we measure on
and moves by several seconds with the machine's load, so the two
interpreters alternate: each round runs this, the other, the other, this
(ABBA, so that a drift of the load hits both alike), and the table gives
each one's mean and median over all its runs and the difference of the
means. The JSON records each interpreter's checkout (``git describe
--always --dirty`` of the directory its ``quadsmc`` comes from) and every
run, and is written even when a run fails.

e.g. yesterday's ``main``: ``git worktree add /tmp/headk main``, a venv
there (``pip install -e .``), then ``--python /tmp/headk/.venv/bin/python``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .endtoend import _cli, _wall


def cold_warmup(python: str, sweep: str) -> float:
    """Wall seconds of one ``quadsweep warmup [sweep]`` with an empty cache."""
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env.pop("QUADSMC_OPTION_LOOPS", None)
        return _wall(_cli(python) + ["warmup"] + ([sweep] if sweep else []), Path(cache), env)


def _checkout(python: str) -> str:
    """``git describe --always --dirty`` of the checkout ``python`` imports
    quadsmc from (or why not)."""
    r = subprocess.run([python, "-c", "import quadsmc, os; print(os.path.dirname(os.path.dirname("
                        "os.path.abspath(quadsmc.__file__))))"], capture_output=True, text=True,
                       cwd=tempfile.gettempdir())     # not this checkout's quadsmc by mistake
    if r.returncode != 0:
        return "quadsmc not importable"
    g = subprocess.run(["git", "-C", r.stdout.strip(), "describe", "--always", "--dirty"],
                       capture_output=True, text=True)
    return g.stdout.strip() or f"not a git checkout: {r.stdout.strip()}"


def _summarise(runs: dict, summary: dict) -> None:
    """Each command's mean and median per interpreter and the difference of
    the means, into ``summary`` and printed (commands with runs of both)."""
    print(f"{'warmup':12s} {'this mean/median':>17s} {'other mean/median':>18s} {'difference':>11s}")
    for sweep, r in runs.items():
        if not (r["this"] and r["other"]):
            continue
        s = {who: {"mean": statistics.fmean(v), "median": statistics.median(v)}
             for who, v in r.items()}
        s["mean_difference"] = s["this"]["mean"] - s["other"]["mean"]
        summary[sweep or "(paper)"] = s
        print(f"{sweep or '(paper)':12s} {s['this']['mean']:8.1f} /{s['this']['median']:5.1f} s"
              f" {s['other']['mean']:9.1f} /{s['other']['median']:5.1f} s {s['mean_difference']:+9.1f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cold_pairs",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", required=True, help="the other checkout's interpreter")
    ap.add_argument("--rounds", type=int, default=3, help="ABBA rounds (4 runs each per command)")
    ap.add_argument("--sweeps", nargs="*", default=["", "compare"],
                    help="studies to warm up ('' for the paper scenario's kernels)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    pythons = {"this": sys.executable, "other": args.python}
    runs = {s: {"this": [], "other": []} for s in args.sweeps}
    out = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "pythons": pythons,
           "checkouts": {who: _checkout(py) for who, py in pythons.items()},
           "rounds": args.rounds, "seconds": runs, "summary": {}}
    try:
        for k in range(args.rounds):
            for who in ("this", "other", "other", "this"):
                for sweep in args.sweeps:
                    t = cold_warmup(pythons[who], sweep)
                    runs[sweep][who].append(t)
                    print(f"  round {k + 1}: {who:5s} warmup {sweep or '(paper)':10s} {t:5.1f} s",
                          flush=True)
    finally:            # what was measured, even if a run failed
        _summarise(runs, out["summary"])
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
