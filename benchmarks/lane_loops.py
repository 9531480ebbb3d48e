"""Each lane loop of the paper scenario's step on its own: ns per lane, and what
LLVM made of it.

    python -m benchmarks.lane_loops [--calls 20000] [--only NAME ...] [--json PATH]

A fresh process with an empty ``NUMBA_CACHE_DIR`` (numba shows no machine code
for a kernel loaded from its cache) builds one block of ``layout.LANES``
paper-scenario samples (random disturbance phases), runs 500 steps of it with
``_run_steps`` so that its numbers are those of a flight, then, for each lane
loop, times a jitted loop that calls it ``--calls`` times on a copy of that
block (best of 5, one thread), in ns per lane and call. A step calls
``_loop_trig`` and ``_loop_stage`` four times and ``_fold`` three times, the
others once; ``step`` is one whole ``_run_steps`` step. The figures are a
guide to where a step's time goes, not a sum: a loop called alone on a
block that stays in the L1 cache runs faster than within a step.

Then, for the compiled step function of every option path, it counts per lane
loop in the machine code: masked stores (``vmaskmovpd``, which cost several
cycles each on AMD Zen; see ``fmath.update``), run-time overlap checks (a
``setb``/``setae`` per pair of address ranges LLVM could not prove disjoint),
and packed against scalar double-precision instructions. A loop that
vectorises shows packed ones in its body; ~1 min on the 2-CPU machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_SNIPPET = r"""
import json, re, sys, time
import quadsmc.engine  # numba set up (wide vectors) before numba is imported
import numba
import numpy as np
from quadsmc.core import blocked as B
from quadsmc.core import layout as L
from quadsmc.scenario.params import make_table

calls, only = int(sys.argv[1]), json.loads(sys.argv[2])
numba.set_num_threads(1)
n = L.LANES
over = {"sim.horizon": 4.0}
for k, ch in enumerate(L.CHANNELS):
    over[f"dist.{ch}.phase"] = np.random.default_rng([2018, k, 1]).uniform(-np.pi, np.pi, n)
table = make_table(n, over)
W = B._zeros_aligned(1, L.N_ROWS * L.LANES)
slot = np.empty(L.LANES, np.int64)
alive = np.zeros(1, np.int64)
paths = np.zeros((1, L.N_PATHS), np.int64)
B._init_blocks(table, np.arange(n), W, slot, alive, paths)
w, dd = W[0], np.zeros(3 * L.DD_AT)
off = (None,) * L.N_PATHS
n_total = 4000
B._run_steps(w, dd, 0, 500, n_total, alive[0], paths[0], *off)
w0, dd0 = w.copy(), dd.copy()
zero = np.zeros(L.N_PATHS, np.int64)

CASES = {
    "_loop_disturbance": "B._loop_disturbance(w, dd, 500)",
    "_loop_trig": "B._loop_trig(w)",
    "_loop_law1": "B._loop_law1(w)",
    "_loop_law2": "B._loop_law2(w)",
    "_loop_law3": "B._loop_law3(w, 500)",
    "_loop_metrics": "B._loop_metrics(w, 500, True)",
    "_loop_stage": "B._loop_stage(w, dd[:L.DD_AT])",
    "_fold": "B._fold(w, 0.0005, False)",
    "_loop_last": "B._loop_last(w, 500, 0.0)",
    "step": "B._run_steps(w, dd, 500, 501, 4000, L.LANES, zero, " + ", ".join(["None"] * L.N_PATHS) + ")",
}
per_lane = {}
for name, call in CASES.items():
    if only and name not in only:
        continue
    g = {"numba": numba, "B": B, "L": L}
    exec("@numba.njit\ndef f(w, dd, zero, k):\n    for _ in range(k):\n        " + call + "\n", g)
    f = g["f"]
    w[:], dd[:] = w0, dd0
    f(w, dd, zero, 1)
    best = float("inf")
    for _ in range(5):
        w[:], dd[:] = w0, dd0
        t0 = time.perf_counter()
        f(w, dd, zero, calls)
        best = min(best, time.perf_counter() - t0)
    per_lane[name] = best / calls / L.LANES * 1e9

audit = {}
on = (1,) * L.N_PATHS
B._run_steps(w, dd, 500, 501, n_total, L.LANES, zero, *on)
asm = "".join(B._run_steps.inspect_asm().values())
name = None
for line in asm.splitlines():
    if re.match(r"^[^.\s]\S*:", line):       # a function's label: which one is it?
        m = re.match(r"^_ZN7quadsmc4core7blocked\d+(\w+?)B\d", line)
        name = m.group(1) if m else None
        if name:
            audit.setdefault(name, {"masked_stores": 0, "overlap_checks": 0, "packed": 0, "scalar": 0})
        continue
    if name is None:
        continue
    a = audit[name]
    a["masked_stores"] += "vmaskmov" in line
    a["overlap_checks"] += bool(re.search(r"\bset(b|ae)\b", line))
    a["packed"] += bool(re.search(r"\bv\w+pd\s.*%ymm|\bv\w+pd\s.*%zmm", line))
    a["scalar"] += bool(re.search(r"\bv\w+sd\b", line))
print(json.dumps({"ns_per_lane": per_lane, "asm": {k: v for k, v in audit.items() if k.startswith(("_loop", "_fix", "_fold"))}}))
"""


def measure(calls: int = 20000, only=(), python: str = sys.executable) -> dict:
    with tempfile.TemporaryDirectory(prefix="quadsmc-lanes-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([python, "-c", _SNIPPET, str(calls), json.dumps(list(only))],
                             capture_output=True, text=True, env=env, cwd=cache)
    if out.returncode != 0:
        raise SystemExit(out.stderr.strip().splitlines()[-1] if out.stderr else "failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.lane_loops",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20000, help="calls per timing")
    ap.add_argument("--only", nargs="*", default=(), help="time only these loops")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.calls < 1:
        ap.error("--calls must be at least 1")
    res = measure(args.calls, args.only)
    print("ns per lane and call (one thread, paper scenario):")
    for name, ns in res["ns_per_lane"].items():
        print(f"  {name:20s} {ns:7.2f}")
    print("machine code per lane loop (every option path compiled):")
    print(f"  {'loop':26s} {'masked':>6s} {'checks':>6s} {'packed':>6s} {'scalar':>6s}")
    for name, a in sorted(res["asm"].items()):
        print(f"  {name:26s} {a['masked_stores']:6d} {a['overlap_checks']:6d} {a['packed']:6d} "
              f"{a['scalar']:6d}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
