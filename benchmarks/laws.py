"""Cost of a user law on the sweep driver, against the built-in law it is
compared with, and the compile time of a new law.

    python -m benchmarks.laws [--quick] [--n 4000] [--horizon 10] [--threads 2]
                              [--repeats 3] [--cold] [--json PATH]

Rows: the built-in ``control.kind = do_ntsmc`` (the paper scenario), then the
shipped laws of ``quadsmc.laws.examples`` on the same table: ``ntsmc`` (the
built-in's arithmetic through the law interface: the 1.2× row of issue 26;
its metrics are checked bit for bit against the built-in's), super_twisting
and integral_smc. Everything runs in this one process after a warm-up that
compiles or loads each law's drivers, interleaved (for each repeat, for each
law: the built-in, then the law), and a law's ratio is its best run over the
best of the built-in runs next to it, as benchmarks/options.py does.

``--cold`` adds the compile time of a law no cache holds: a fresh process
with an empty law cache (``QUADSMC_LAW_CACHE``), timing its first
``quadsmc.laws.run_table`` of 16 samples, against the same first run of the
built-in with an empty numba cache (``NUMBA_CACHE_DIR``), the first run of a
study today.

The workload is benchmarks/options.py's: the paper scenario, disturbance
phases U(−π, π) per sample and channel; ns per sample-step is wall time /
(N · nominal steps).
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

import numpy as np

import quadsmc.engine  # noqa: F401 - numba set up (wide vectors), the worker threads installed

REPO = Path(__file__).resolve().parents[1]
LAWS = ("ntsmc", "super_twisting", "integral_smc")


def measure(n: int, horizon: float, threads: int, repeats: int) -> dict:
    import numba

    from benchmarks.options import table_of
    from quadsmc import laws
    from quadsmc.core import layout as L
    from quadsmc.core.blocked import run_batch_blocked
    from quadsmc.laws.build import drivers
    numba.set_num_threads(threads)
    table = table_of(n, horizon, {})
    n_steps = int(round(horizon / 1e-3))
    drv = {name: drivers(laws.resolve(name)) for name in LAWS}
    vals = {name: laws.law_table(name, n) for name in LAWS}
    full = {name: np.ascontiguousarray(np.hstack([table, vals[name]])) for name in LAWS}
    t0 = time.perf_counter()
    small = table_of(16, 0.01, {})
    run_batch_blocked(small, np.zeros((16, L.N_METRICS)))
    for name in LAWS:
        run_batch_blocked(np.hstack([small, laws.law_table(name, 16)]),
                          np.zeros((16, L.N_METRICS + 1)), drivers=drv[name])
    warm_s = time.perf_counter() - t0
    metrics = np.zeros((n, L.N_METRICS + 1))     # a law's drivers add one (lawloop)
    builtin_metrics = np.zeros((n, L.N_METRICS))

    def timed(name):
        out = builtin_metrics if name == "builtin" else metrics
        t0 = time.perf_counter()
        if name == "builtin":
            run_batch_blocked(table, out)
        else:
            run_batch_blocked(full[name], out, drivers=drv[name])
        return time.perf_counter() - t0, int(out[:, L.M_DIVERGED].sum())

    times = {k: [] for k in ("builtin",) + LAWS}
    paired = {k: [] for k in LAWS}
    diverged, same = {}, {}
    for _ in range(repeats):
        for name in LAWS:
            s, diverged["builtin"] = timed("builtin")
            times["builtin"].append(s)
            paired[name].append(s)
            s, diverged[name] = timed(name)
            times[name].append(s)
            if name == "ntsmc":
                same[name] = bool(np.array_equal(metrics[:, :L.N_METRICS], builtin_metrics,
                                                 equal_nan=True))
    best_b = min(times["builtin"])
    rows = [{"law": "control.kind=do_ntsmc (built-in)", "ns_per_sample_step":
             best_b / (n * n_steps) * 1e9, "ratio": 1.0, "diverged": diverged["builtin"],
             "spread": max(times["builtin"]) / best_b, "check": ""}]
    for name in LAWS:
        best = min(times[name])
        rows.append({"law": name, "ns_per_sample_step": best / (n * n_steps) * 1e9,
                     "ratio": best / min(paired[name]), "diverged": diverged[name],
                     "spread": max(times[name]) / best,
                     "check": ("bit-identical to do_ntsmc" if same[name] else "DIFFERS")
                     if name in same else ""})
    return {"n": n, "horizon": horizon, "threads": threads, "repeats": repeats,
            "warmup_s": warm_s, "rows": rows}


_COLD = """
import sys, time
t0 = time.perf_counter()
import numpy as np
from quadsmc import laws
from quadsmc.scenario.params import make_table
import quadsmc
table = make_table(16, {"sim.horizon": 0.1})
t1 = time.perf_counter()
if sys.argv[1] == "builtin":
    quadsmc.run_table(table)
else:
    laws.run_table(table, sys.argv[1])
print(time.perf_counter() - t1)
"""


def cold(which: str) -> float:
    """Seconds of the first run of 16 samples in a fresh process, with an
    empty law cache (a law) or an empty numba cache (the built-in)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
        env.pop("QUADSMC_OPTION_LOOPS", None)
        if which == "builtin":
            env["NUMBA_CACHE_DIR"] = tmp
        else:
            env["QUADSMC_LAW_CACHE"] = tmp
        proc = subprocess.run([sys.executable, "-c", _COLD, which], cwd=REPO, env=env,
                              capture_output=True, text=True, check=True)
        return float(proc.stdout.strip().splitlines()[-1])


def format_table(res: dict) -> str:
    head = ("law", "ns/sample-step", "x built-in", "spread", "diverged", "check")
    lines = [(r["law"], f"{r['ns_per_sample_step']:.1f}", f"{r['ratio']:.2f}",
              f"{r['spread']:.2f}", f"{r['diverged']}/{res['n']}", r["check"])
             for r in res["rows"]]
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]

    def fmt(cells):
        return "  ".join(c.ljust(w) if i in (0, 5) else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([fmt(head), "  ".join("-" * w for w in widths)] + [fmt(c) for c in lines])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.laws",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 1000, T = 2 s, 2 repeats")
    ap.add_argument("--n", type=int, default=None, help="samples (default 4000)")
    ap.add_argument("--horizon", type=float, default=None, help="simulated s (default 10)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=None, help="runs of each law (default 3)")
    ap.add_argument("--cold", action="store_true", help="add the cold compile times")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    n = args.n or (1000 if args.quick else 4000)
    horizon = args.horizon or (2.0 if args.quick else 10.0)
    repeats = args.repeats or (2 if args.quick else 3)
    from benchmarks.baselines import machine
    info = machine()
    print(f"laws on the sweep driver: N = {n}, T = {horizon:g} s, dt = 1 ms, {args.threads} "
          f"threads, best of {repeats}, interleaved with the built-in do_ntsmc", flush=True)
    res = measure(n, horizon, args.threads, repeats)
    res["machine"] = info
    res["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"machine: {info['cpu']}; {info['usable_cpus']} usable CPUs; numba {info['numba']}; "
          f"warm-up {res['warmup_s']:.1f} s")
    print()
    print(format_table(res))
    if args.cold:
        res["cold"] = {"builtin": cold("builtin"), "super_twisting": cold("super_twisting")}
        print()
        print(f"first run of 16 samples, cold: built-in (empty numba cache) "
              f"{res['cold']['builtin']:.1f} s; a new law (super_twisting, empty law cache) "
              f"{res['cold']['super_twisting']:.1f} s")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
