"""End-to-end wall times of the CLI and cold compile times, each in a fresh process.

    python -m benchmarks.endtoend [--python PATH] [--repo DIR] [--repeats 2] [--json PATH]
        [--no-cold | --only-cold-commands | --only-library-cold]

* ``quadsweep compare --plot`` (its shipped defaults: 4 controllers x 500 scenarios,
  T = 20 s; table and figures) and ``quadsweep run sweeps/frequency_mismatch.toml``
  (3 x 13 x 100 samples, T = 20 s), each in a fresh process with numba's cache
  warm, best of ``--repeats``; output goes to a temporary directory.
* cold compile: a fresh process whose ``NUMBA_CACHE_DIR`` is an empty
  temporary directory times (import not counted) its first ``run_table`` on a
  one-step table with one row per option of :mod:`benchmarks.options` (so
  every option path a sweep can take is compiled), then its first
  ``simulate`` (the trace driver, a traced run's extra compile). A second
  fresh process times a first ``simulate`` alone (``quadsweep simulate``'s
  cold start).
* cold commands: ``quadsweep amplitude``, ``compare`` and ``run
  sweeps/frequency_mismatch.toml`` with a few samples each, a one-second
  ``quadsweep simulate`` and ``QUADSMC_OPTION_LOOPS=all quadsweep warmup``
  (every option loop), each a fresh process with an empty
  ``NUMBA_CACHE_DIR``, whole process wall: the compile of everything that
  command needs (since the drivers are compiled per set of option loops, only
  the loops the study uses), plus start-up and a tiny run.

``--python`` and ``--repo`` run all of it with another checkout and its venv
(e.g. the kernel before the rewrite: ``git worktree add /tmp/oldk cc6fbb0``,
a venv there, then ``--python /tmp/oldk/.venv/bin/python --repo /tmp/oldk``);
only the installed ``quadsmc`` package of that interpreter is used.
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

REPO = Path(__file__).resolve().parents[1]

#: Run in the measured interpreter: the per-option overrides are passed as JSON.
_COLD = r"""
import json, sys, time
opts = json.loads(sys.argv[1])
import numpy as np
import quadsmc
from quadsmc.scenario.params import make_table
out = {}
if sys.argv[2] == "all":
    rows = [make_table(1, {"sim.horizon": 1e-3, **o}) for o in opts]
    table = np.concatenate(rows)
    t0 = time.perf_counter()
    quadsmc.run_table(table)
    out["run_table_s"] = time.perf_counter() - t0
t0 = time.perf_counter()
quadsmc.simulate({"sim.horizon": 1e-3})
out["simulate_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def _cli(python: str) -> list[str]:
    """The ``quadsweep`` entry point beside ``python`` (else ``python -m quadsmc.cli``)."""
    exe = Path(python).parent / "quadsweep"
    return [str(exe)] if exe.exists() else [python, "-m", "quadsmc.cli"]


def _wall(cmd: list[str], cwd: Path, env: dict | None = None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return wall


def _cold(python: str, cwd: Path, mode: str) -> dict:
    from benchmarks.options import OPTIONS
    opts = json.dumps([over for _, over in OPTIONS])
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, MPLBACKEND="Agg")
        t0 = time.perf_counter()
        proc = subprocess.run([python, "-c", _COLD, opts, mode], cwd=cwd, env=env,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:    # e.g. an older checkout lacks some option: say so, go on
        last = proc.stderr.strip().splitlines()[-1:] or ["?"]
        print(f"  cold compile ({mode}) failed: {last[0]}", flush=True)
        return {"error": last[0], "run_table_s": float("nan"), "simulate_s": float("nan")}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = wall
    return out


#: name -> (CLI arguments of a tiny, compile-bound run, what its --out is
#: (a suffix; None: no --out), extra environment)
COLD_COMMANDS = {
    "amplitude": (["amplitude", "--n", "16"], ".parquet", {}),
    "compare": (["compare", "--n", "4"], ".parquet", {}),
    "frequency_mismatch": (["run", "sweeps/frequency_mismatch.toml", "--n", "1"], ".parquet", {}),
    "simulate": (["simulate", "--set", "sim.horizon=1"], "", {}),
    "warmup_all_loops": (["warmup"], None, {"QUADSMC_OPTION_LOOPS": "all"}),
}


def _cold_commands(cli: list[str], repo: Path, tmp: Path) -> dict:
    out = {}
    for name, (args, suffix, extra) in COLD_COMMANDS.items():
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, MPLBACKEND="Agg", **extra)
            args = [str(repo / a) if a.startswith("sweeps/") else a for a in args]
            if suffix is not None:
                args = args + ["--out", str(tmp / f"cold-{name}{suffix}")]
            try:
                out[name] = _wall(cli + args, repo, env)
            except SystemExit as e:     # an older checkout may lack the command: say so, go on
                print(f"  cold: {name} failed: {str(e).splitlines()[0]}", flush=True)
                out[name] = float("nan")
                continue
        print(f"  cold: {name} (empty cache, whole process) {out[name]:.1f} s", flush=True)
    return out


def _warm_commands(python: str, cli: list[str], repo: Path, env: dict) -> dict:
    """Warm numba's default cache (a compile the first time, not timed as a
    result); then the two end-to-end commands to time."""
    t = _wall([python, "-c", "import quadsmc; quadsmc.simulate({'sim.horizon': 1e-3}); "
               "quadsmc.run_table(quadsmc.make_table(1, {'sim.horizon': 1e-3}))"], repo, env)
    print(f"  warm-up of the default cache: {t:.1f} s", flush=True)
    # table and figures: --plot since figures are opt-in; before that, the default
    old_plots = "--plots / --no-plots" in subprocess.run(
        cli + ["compare", "--help"], capture_output=True, text=True, env=env, cwd=repo).stdout
    return {
        "compare": cli + ["compare"] + ([] if old_plots else ["--plot"]),
        "frequency_mismatch": cli + ["run", str(repo / "sweeps" / "frequency_mismatch.toml")],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.endtoend",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--python", default=sys.executable, help="interpreter to measure")
    ap.add_argument("--repo", type=Path, default=REPO,
                    help="checkout whose sweeps/ to use, and the working directory")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each CLI command")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-compile processes")
    ap.add_argument("--only-cold-commands", action="store_true",
                    help="only the cold commands (each study's first run with an empty cache)")
    ap.add_argument("--only-library-cold", action="store_true",
                    help="only the library's cold compiles (first run_table, first simulate)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    repo = args.repo.resolve()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True,
                          text=True).stdout.strip()
    res = {"repo": str(repo), "commit": head, "python": args.python,
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print(f"end to end: {repo} at {head}, {args.python}", flush=True)
    env = dict(os.environ, MPLBACKEND="Agg")
    cli = _cli(args.python)
    with tempfile.TemporaryDirectory(prefix="e2e-") as tmp:
        tmp = Path(tmp)
        if not (args.no_cold or args.only_library_cold):
            res["cold_commands_s"] = _cold_commands(cli, repo, tmp)
        if args.only_cold_commands:
            print(json.dumps(res, indent=1))
            if args.json:
                args.json.write_text(json.dumps(res, indent=1))
            return 0
        commands = {} if args.only_library_cold else _warm_commands(args.python, cli, repo, env)
        for name, cmd in commands.items():
            walls = []
            for k in range(args.repeats):
                walls.append(_wall(cmd + ["--out", str(tmp / f"{name}-{k}.parquet")], repo, env))
                print(f"  {name} run {k + 1}: {walls[-1]:.1f} s", flush=True)
            res[name] = {"cmd": " ".join(cmd), "wall_s": walls, "best_s": min(walls)}
    if not args.no_cold:
        res["cold_all_then_simulate"] = _cold(args.python, repo, "all")
        print(f"  cold: first run_table (every option path) "
              f"{res['cold_all_then_simulate']['run_table_s']:.1f} s, then first simulate "
              f"{res['cold_all_then_simulate']['simulate_s']:.1f} s", flush=True)
        res["cold_simulate_alone"] = _cold(args.python, repo, "simulate")
        print(f"  cold: first simulate alone {res['cold_simulate_alone']['simulate_s']:.1f} s",
              flush=True)
    print(json.dumps(res, indent=1))
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
