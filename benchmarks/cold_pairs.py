"""Cold first runs of two set-ups, alternating, in one run.

    python -m benchmarks.cold_pairs (--python OTHER/.venv/bin/python | --env NAME=VALUE ...)
        [--pairs 4] [--jobs warmup warmup-compare] [--json PATH]

"this" is this interpreter with the current environment; "other" is
``--python`` (another checkout's venv; default this interpreter) with the
``--env`` settings added. Each measurement is one fresh process, whole wall
(start-up included), with an empty ``NUMBA_CACHE_DIR`` of its own, so it
compiles everything its job needs (the core-source stamp of
``quadsmc/engine/cache.py`` lives in that directory too, so it starts empty as
well). The jobs (:data:`JOBS`): ``warmup`` and ``warmup-compare``
(``quadsweep warmup [compare]``: the compile alone), ``amplitude`` and
``compare`` (``quadsweep amplitude --n 200``, ``compare --n 50``: a study's
first run) and ``library`` (a first ``quadsmc.simulate``). A cold compile
takes 15-30 s on the 2-CPU machine we measure on and moves by several
seconds with the machine's load, so the two set-ups alternate: pair k runs
this then other, pair k+1 other then this, each job in turn. The table gives
each one's median, min and max, and the median of the per-pair differences,
of the wall and of the CPU time (user + system, of the process and its children:
what the machine's load does not move much).
The JSON records each interpreter's checkout (``git describe --always
--dirty`` of the directory its ``quadsmc`` comes from), the settings and
every run, and is written even when a run fails.

e.g. yesterday's ``main``: ``git worktree add /tmp/headk main``, a venv
there (``pip install -e .``), then ``--python /tmp/headk/.venv/bin/python``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .endtoend import _cli, _wall

_LIBRARY = "import quadsmc; quadsmc.simulate({'sim.horizon': 1.0})"

#: job name -> arguments after the interpreter's ``quadsweep`` (or, for
#: ``library``, after the interpreter), and whether it takes ``--out``
JOBS = {
    "warmup": (["warmup"], False),
    "warmup-compare": (["warmup", "compare"], False),
    "amplitude": (["amplitude", "--n", "200"], True),
    "compare": (["compare", "--n", "50"], True),
    "library": (["-c", _LIBRARY], False),
}


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cold_run(python: str, job: str, extra_env: dict) -> tuple[float, float]:
    """Wall and CPU seconds (the process and its children) of one fresh
    process running ``job`` with an empty cache."""
    args, out = JOBS[job]
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as tmp:
        cache = Path(tmp) / "cache"
        cache.mkdir()
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg")
        env.pop("QUADSMC_OPTION_LOOPS", None)
        env.update(extra_env)
        cmd = ([python] if job == "library" else _cli(python)) + args
        if out:
            cmd += ["--out", str(Path(tmp) / f"{job}.parquet")]
        cpu = _cpu()
        wall = _wall(cmd, Path(tmp), env)
        return wall, _cpu() - cpu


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


def _stats(v: list[float]) -> dict:
    return {"n": len(v), "median": statistics.median(v), "min": min(v), "max": max(v),
            "mean": statistics.fmean(v)}


def _summarise(runs: dict, summary: dict) -> None:
    """Each job's median, min and max per set-up and the median per-pair
    difference (this - other), into ``summary`` and printed."""
    print(f"{'job':15s} {'this median [min-max]':>24s} {'other median [min-max]':>24s}"
          f" {'pair diff median [min-max]':>28s}")
    for job, r in runs.items():
        k = min(len(r["this"]), len(r["other"]))
        if not k:
            continue
        s = {who: _stats(v) for who, v in r.items()}
        diffs = [a - b for a, b in zip(r["this"][:k], r["other"][:k])]
        s["pair_difference"] = _stats(diffs)
        summary[job] = s
        d = s["pair_difference"]
        print(f"{job:15s} {s['this']['median']:8.1f} [{s['this']['min']:5.1f}-{s['this']['max']:5.1f}] s"
              f" {s['other']['median']:8.1f} [{s['other']['min']:5.1f}-{s['other']['max']:5.1f}] s"
              f" {d['median']:+10.1f} [{d['min']:+5.1f} to {d['max']:+5.1f}] s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cold_pairs",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", default=sys.executable,
                    help="the other set-up's interpreter (default: this one)")
    ap.add_argument("--env", action="append", default=[], metavar="NAME=VALUE",
                    help="a setting added to the other set-up's environment")
    ap.add_argument("--pairs", type=int, default=4, help="alternating pairs per job")
    ap.add_argument("--jobs", nargs="*", default=["warmup", "warmup-compare"],
                    choices=sorted(JOBS))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.pairs < 1:
        ap.error("--pairs must be at least 1")
    if any("=" not in e for e in args.env):
        ap.error("--env takes NAME=VALUE")
    other_env = dict(e.split("=", 1) for e in args.env)
    if args.python == sys.executable and not other_env:
        ap.error("give --python or --env: the two set-ups would be the same")
    pythons = {"this": sys.executable, "other": args.python}
    envs = {"this": {}, "other": other_env}
    runs = {j: {"this": [], "other": []} for j in args.jobs}
    cpu = {j: {"this": [], "other": []} for j in args.jobs}
    out = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "pythons": pythons,
           "env": envs, "checkouts": {who: _checkout(py) for who, py in pythons.items()},
           "cpus": len(os.sched_getaffinity(0)), "jobs": {j: JOBS[j][0] for j in args.jobs},
           "pairs": args.pairs, "seconds": runs, "cpu_seconds": cpu, "load_before_pair": [],
           "summary": {}, "cpu_summary": {}}
    try:
        for k in range(args.pairs):
            out["load_before_pair"].append(os.getloadavg()[0])
            for job in args.jobs:
                for who in (("this", "other") if k % 2 == 0 else ("other", "this")):
                    t, c = cold_run(pythons[who], job, envs[who])
                    runs[job][who].append(t)
                    cpu[job][who].append(c)
                    print(f"  pair {k + 1}: {who:5s} {job:15s} {t:5.1f} s wall, {c:5.1f} s CPU",
                          flush=True)
    finally:            # what was measured, even if a run failed
        print("wall:")
        _summarise(runs, out["summary"])
        print("CPU (user + system, the process and its children):")
        _summarise(cpu, out["cpu_summary"])
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
