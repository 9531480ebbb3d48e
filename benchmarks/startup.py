"""Start-up of the command line against the imports it cannot avoid, measured
in one run: ``python -m benchmarks.startup [--rounds 5] [--json PATH]``.

Each round runs, in fresh processes and alternating so that a busy machine
slows both sides alike:

* ``python -c "import typer, rich"`` against ``quadsweep --help`` and
  ``quadsweep params gain.roll.L`` (target: at most 1.5x);
* ``python -c "import numpy, numba, pandas, pyarrow.parquet"`` against a
  warm-cache ``quadsweep simulate --set sim.horizon=0.1`` (target: 1.6x).

Then one more process says where a simulate's time goes: the imports of
``quadsmc.cli`` and of what simulate needs, the numba cache loads and
set-up (its first run), the run itself (a second run) and writing the
trajectory. Medians over the rounds; the ratios are of medians.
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

QUADSWEEP = [sys.executable, "-m", "quadsmc.cli"]

#: (name, command, baseline name): each command is timed against its baseline
_TYPER_FLOOR = ("import typer, rich\napp = typer.Typer()\n@app.command()\n"
                "def params(name: str):\n    print(name)\n@app.command()\ndef other(): pass\n"
                "app(['params', __import__('sys').argv[1]])")

CASES = [
    ("typer+rich", [sys.executable, "-c", "import typer, rich"], None),
    ("--help", [*QUADSWEEP, "--help"], "typer+rich"),
    ("params NAME", [*QUADSWEEP, "params", "gain.roll.L"], "typer+rich"),
    # the floor of any Typer command that takes an argument: Typer 0.29 converts
    # every parameter through a pydantic TypeAdapter (typer/_adapters.py)
    ("typer command, 1 arg", [sys.executable, "-c", _TYPER_FLOOR, "gain.roll.L"], "typer+rich"),
    ("numpy+numba+pandas+pyarrow", [sys.executable, "-c",
                                    "import numpy, numba, pandas, pyarrow.parquet"], None),
    ("simulate 0.1 s", [*QUADSWEEP, "simulate", "--set", "sim.horizon=0.1", "--out", "{out}",
                        "-q"], "numpy+numba+pandas+pyarrow"),
]
TARGETS = {"--help": 1.5, "params NAME": 1.5, "simulate 0.1 s": 1.6}

_PHASES = r"""
import sys, time, json, tempfile, pathlib
t0 = time.perf_counter()
import quadsmc.cli
t1 = time.perf_counter()
import quadsmc.results.files as result_files
from quadsmc.scenario.params import Scenario
from quadsmc.engine.runner import simulate
t2 = time.perf_counter()
s = Scenario.from_assignments(["sim.horizon=0.1"])
t3 = time.perf_counter()
traj = simulate(s)
t4 = time.perf_counter()
traj = simulate(s)
t5 = time.perf_counter()
with tempfile.TemporaryDirectory() as d:
    result_files.write_parquet(traj.frame, pathlib.Path(d) / "t.parquet", {"kind": "trajectory"})
t6 = time.perf_counter()
print(json.dumps({"import quadsmc.cli": t1 - t0, "import simulate's modules": t2 - t1,
                  "scenario": t3 - t2, "cache loads and set-up (first run - run)":
                  (t4 - t3) - (t5 - t4), "run": t5 - t4, "write": t6 - t5}))
"""


def _wall(cmd: list[str], cwd: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   timeout=600)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error("--rounds: at least 1")
    times: dict[str, list[float]] = {name: [] for name, _, _ in CASES}
    with tempfile.TemporaryDirectory() as work:
        env_cmd = lambda c, k: [a.replace("{out}", os.path.join(work, f"s{k}")) for a in c]  # noqa: E731
        _wall(env_cmd(CASES[-1][1], "warm"), work)          # the kernels' cache is warm
        for k in range(args.rounds):
            for name, cmd, _ in CASES:
                times[name].append(_wall(env_cmd(cmd, k), work))
        phases = json.loads(subprocess.run([sys.executable, "-c", _PHASES], cwd=work, check=True,
                                           capture_output=True, text=True).stdout)
    med = {n: statistics.median(v) for n, v in times.items()}
    rows = {}
    print(f"{'command':32s} {'median s':>9s} {'min s':>7s} {'ratio':>6s} {'target':>6s}")
    for name, _, base in CASES:
        ratio = med[name] / med[base] if base else None
        rows[name] = {"median_s": med[name], "min_s": min(times[name]), "all_s": times[name],
                      "baseline": base, "ratio": ratio, "target": TARGETS.get(name)}
        print(f"{name:32s} {med[name]:9.3f} {min(times[name]):7.3f} "
              f"{'' if ratio is None else f'{ratio:6.2f}':>6s} "
              f"{'' if name not in TARGETS else f'{TARGETS[name]:6.1f}':>6s}")
    print("where a simulate's time goes (one process, s):")
    for k, v in phases.items():
        print(f"  {k:44s} {v:7.3f}")
    if args.json:
        args.json.write_text(json.dumps({"rounds": args.rounds, "commands": rows,
                                         "simulate_phases_s": phases}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
