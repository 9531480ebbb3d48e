"""Scaling of the sweep kernel (issue: Performance).

    python -m benchmarks.scaling [--json PATH]

Times ``quadsmc.run_table`` (the lane-blocked kernel) on the paper scenario:
1 against 2 threads at N = 5,000; N from 500 to 50,000 at T = 2 s; the number
of steps (T = 1, 2, 4, 8 s) at N = 5,000. Prints ns per sample-step (wall
time / (N · steps), best of 3) so that linearity shows as a flat column, and
the time from a fresh process's start to its first finished sample (numba's
cache warm).

Then the headline study as a user runs it: the 5,000 rows of
``quadsweep amplitude --n 5000`` (T = 20 s: 1e8 sample-steps nominal, of which
the 42 % of samples that diverge skip most) through ``run_table`` (best of 3),
and the command itself in a fresh process (import, sampling, the kernel,
Parquet, summary; cache warm), with the time the command reports for its
sweep. ``--no-study`` leaves the study out.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


def _best(fn, reps=3):
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _study() -> dict:
    """The amplitude study's kernel time and the CLI's wall time."""
    import re
    import tempfile

    import numpy as np

    from quadsmc import run_table
    from quadsmc.core import layout as L
    from quadsmc.study import builtin as studies
    defn = studies.amplitude(5000)
    table = defn.table(defn.varied_values(), 0, defn.n_total, defn.base_row(), validate=False)
    run_table(table[:16])
    res = []
    wall = _best(lambda: res.append(run_table(table, validate=False)))
    diverged = float(np.mean(res[-1].metrics[:, L.M_DIVERGED]))
    nominal = len(table) * 20000
    print(f"amplitude study, kernel (5000 x 20 s = 1e8 sample-steps nominal, {diverged:.1%} "
          f"diverge): {wall:.2f} s = {wall / nominal * 1e9:.1f} ns per nominal sample-step")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "quadsmc.cli", "amplitude", "--n", "5000", "--quiet",
               "--out", str(Path(tmp) / "amp.parquet")]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        cli = time.perf_counter() - t0
    m = re.search(r"samples in ([0-9.]+) s", proc.stdout)
    sweep_s = float(m.group(1)) if m else None
    print(f"quadsweep amplitude --n 5000 (fresh process, cache warm): {cli:.2f} s end to end; "
          f"its sweep (sampling, kernel, Parquet) {sweep_s} s")
    return {"kernel_s": wall, "ns_per_nominal_sample_step": wall / nominal * 1e9,
            "diverged": diverged, "cli_s": cli, "cli_sweep_s": sweep_s}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-study", action="store_true", help="skip the amplitude-study timings")
    args = ap.parse_args(argv)
    from quadsmc import make_table, run_table

    def ns(n, horizon, threads):
        table = make_table(n, {"sim.horizon": horizon})
        run_table(table[:16], n_threads=threads)          # compile / load first
        wall = _best(lambda: run_table(table, n_threads=threads, validate=False))
        return wall / (n * round(horizon / 1e-3)) * 1e9

    out = {"threads": {}, "samples": {}, "steps": {}}
    for t in (1, 2):
        out["threads"][t] = ns(5000, 4.0, t)
    speedup = out["threads"][1] / out["threads"][2]
    print(f"threads (N = 5000, T = 4 s): 1 -> {out['threads'][1]:.1f} ns, 2 -> "
          f"{out['threads'][2]:.1f} ns per sample-step; speed-up {speedup:.2f}x")
    print("samples (T = 2 s, 2 threads):   " + "  ".join(
        f"N={n}: {out['samples'].setdefault(n, ns(n, 2.0, 2)):.1f}" for n in (500, 5000, 50000)))
    print("steps (N = 5000, 2 threads):    " + "  ".join(
        f"T={h:g}s: {out['steps'].setdefault(h, ns(5000, h, 2)):.1f}" for h in (1.0, 2.0, 4.0, 8.0)))
    code = ("import time; t0 = time.perf_counter(); import quadsmc; "
            "quadsmc.run_table(quadsmc.make_table(1, {'sim.horizon': 0.001})); "
            "print(time.perf_counter() - t0)")
    t0 = time.perf_counter()
    inner = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True).stdout)
    outer = time.perf_counter() - t0
    out["startup_s"] = outer
    print(f"fresh process to its first sample (cache warm): {outer:.2f} s "
          f"(of which import + first run {inner:.2f} s)")
    out["speedup_2_threads"] = speedup
    if not args.no_study:
        out["amplitude_study"] = _study()
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
