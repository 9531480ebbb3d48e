"""Cost of each option on the sweep driver, against the paper scenario.

    python -m benchmarks.options [--quick] [--n 5000] [--horizon 20] [--threads 2]
                                 [--repeats 3] [--only NAME ...] [--json PATH]

One row per option: the paper scenario with that one option changed (on every
row of the table), run by ``quadsmc.core.blocked.run_batch_blocked``. Every
row is measured in this one process, after a warm-up that compiles (or loads)
the driver and runs each option once, so compile time is not counted.

The machine this runs on is shared and its speed wanders, so the runs are
interleaved: for each repeat, for each option, the paper table then the
option's table. An option's time is the best of its repeats, and its ratio is
that over the best of the paper runs interleaved with it (its neighbours in
time); the table also gives the spread of all paper runs (max/min), the run's
noise figure.

The workload: the paper scenario (dt = 1 ms) with each sample's disturbance
phases drawn U(−π, π) per channel, so samples differ but none diverges in the
paper scenario; a row reports how many of its samples diverged (a diverged
sample stops costing time, which makes its ns per sample-step an under-count).
ns per sample-step is wall time / (N · nominal steps).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import quadsmc.engine  # noqa: F401 - numba set up (wide vectors), the worker threads installed

#: (row name, overrides) — the paper scenario first, then one option each.
OPTIONS = (
    ("paper", {}),
    ("control.switching=tanh", {"control.switching": "tanh"}),
    ("control.switching=sat", {"control.switching": "sat"}),
    ("control.every=2", {"control.every": 2}),
    ("control.delay=on", {"control.delay": "on"}),
    ("rotor.time_constant=0.01", {"rotor.time_constant": 0.01}),
    ("noise.angle_std=1e-5", {"noise.angle_std": 1e-5}),
    ("control.kind=ntsmc_no_observer", {"control.kind": "ntsmc_no_observer"}),
    ("control.kind=linear_smc", {"control.kind": "linear_smc"}),
    ("control.kind=pid", {"control.kind": "pid"}),
    ("gain.*.p=7, gain.*.q=5 (pow)", {"gain.*.p": 7, "gain.*.q": 5}),
    ("dist.*.amplitude2=0.3", {"dist.*.amplitude2": 0.3}),
    ("dist.*.noise_std=0.2", {"dist.*.noise_std": 0.2}),
    ("dist.*.matched_amplitude=0.3", {"dist.*.matched_amplitude": 0.3}),
    ("dist.*.step=0.3, step_time=1", {"dist.*.step": 0.3, "dist.*.step_time": 1.0}),
    ("plant.drag=on", {"plant.drag": "on"}),
    ("model error (plant.*_scale)", {"plant.mass_scale": 1.1, "plant.ixx_scale": 1.1,
                                     "plant.iyy_scale": 0.9, "plant.izz_scale": 1.2,
                                     "plant.thrust_scale": 0.95, "plant.torque_scale": 1.05}),
    ("rotor.omega_max=700", {"rotor.omega_max": 700.0}),
    ("ref.*.kind=sine (tracking)", {"ref.*.kind": "sine", "ref.*.amplitude": 0.05,
                                    "ref.alt.amplitude": 1.0, "ref.*.frequency": 0.5}),
    ("ref.path=helix (position loop)", {"control.position": "on", "ref.path": "helix"}),
    # wind through the drag (SPEC §14): a steady mean wind costs the drag only; the
    # turbulence and the gust are the WIND loop
    ("wind.speed=5 (mean wind)", {"plant.drag": "on", "wind.speed": 5.0}),
    ("wind.w20=7.7 (Dryden turbulence)", {"plant.drag": "on", "wind.speed": 5.0, "wind.w20": 7.7}),
    # (the warm-up runs 0.01 s, so the gust fits in it; the loop costs the same
    # at every step, in the gust or not)
    ("wind.gust.amplitude=3", {"plant.drag": "on", "wind.gust.amplitude": 3.0,
                               "wind.gust.start": 0.0, "wind.gust.duration": 0.01}),
)


def table_of(n: int, horizon: float, overrides: dict, seed: int = 2018) -> np.ndarray:
    """The paper scenario, phases U(−π, π) per sample and channel, plus ``overrides``."""
    from quadsmc.core import layout as L
    from quadsmc.scenario.params import make_table
    over = {"sim.horizon": horizon}
    for k, ch in enumerate(L.CHANNELS):
        over[f"dist.{ch}.phase"] = np.random.default_rng([seed, k, 1]).uniform(-np.pi, np.pi, n)
    over.update(overrides)
    return make_table(n, over)


def measure(n: int, horizon: float, threads: int, repeats: int, names=None) -> dict:
    import numba

    from quadsmc.core import layout as L
    from quadsmc.core.blocked import run_batch_blocked
    numba.set_num_threads(threads)
    options = [o for o in OPTIONS if o[0] == "paper" or not names or o[0] in names]
    tables = {name: table_of(n, horizon, over) for name, over in options}
    t0 = time.perf_counter()
    for _name, over in options:                      # compile / load, and touch every path
        run_batch_blocked(table_of(16, 0.01, over), np.zeros((16, L.N_METRICS)))
    warm_s = time.perf_counter() - t0
    n_steps = int(round(horizon / 1e-3))
    metrics = np.zeros((n, L.N_METRICS))

    def timed(name):
        t0 = time.perf_counter()
        run_batch_blocked(tables[name], metrics)
        return time.perf_counter() - t0, int(metrics[:, L.M_DIVERGED].sum())

    times = {name: [] for name, _ in options}
    paired = {name: [] for name, _ in options}      # paper runs next to this option's
    diverged = {}
    for _ in range(repeats):
        for name, _ in options[1:] or options:
            s, diverged["paper"] = timed("paper")
            times["paper"].append(s)
            paired[name].append(s)
            if name != "paper":
                s, diverged[name] = timed(name)
                times[name].append(s)
    paper_best = min(times["paper"])
    rows = []
    for name, over in options:
        best = min(times[name])
        ref = min(paired[name]) if name != "paper" else paper_best
        rows.append({
            "option": name, "overrides": {k: v for k, v in over.items()},
            "seconds_best": best, "seconds_all": times[name],
            "ns_per_sample_step": best / (n * n_steps) * 1e9,
            "paired_paper_ns": ref / (n * n_steps) * 1e9,
            "ratio": best / ref, "diverged": diverged[name],
            "spread": max(times[name]) / best,
        })
    return {"n": n, "horizon": horizon, "dt": 1e-3, "threads": threads, "repeats": repeats,
            "warmup_s": warm_s, "paper_ns_best": paper_best / (n * n_steps) * 1e9,
            "paper_runs": len(times["paper"]),
            "paper_spread": max(times["paper"]) / paper_best, "rows": rows}


def format_table(res: dict) -> str:
    head = ("option", "ns/sample-step", "x paper", "paper next to it", "spread", "diverged")
    lines = [(r["option"], f"{r['ns_per_sample_step']:.1f}", f"{r['ratio']:.2f}",
              f"{r['paired_paper_ns']:.1f}", f"{r['spread']:.2f}", f"{r['diverged']}/{res['n']}")
             for r in res["rows"]]
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]

    def fmt(cells):
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([fmt(head), "  ".join("-" * w for w in widths)] + [fmt(c) for c in lines])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.options",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="N = 1000, T = 2 s, 2 repeats")
    ap.add_argument("--n", type=int, default=None, help="samples (default 5000)")
    ap.add_argument("--horizon", type=float, default=None, help="simulated s (default 20)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=None, help="runs of each option (default 3)")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME",
                    help="only these option rows (names as printed; paper always runs)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    n = args.n or (1000 if args.quick else 5000)
    horizon = args.horizon or (2.0 if args.quick else 20.0)
    repeats = args.repeats or (2 if args.quick else 3)

    from benchmarks.baselines import machine
    info = machine()
    print(f"options on the sweep driver: N = {n}, T = {horizon:g} s, dt = 1 ms, "
          f"{args.threads} threads, best of {repeats}, interleaved with the paper scenario",
          flush=True)
    t0 = time.perf_counter()
    res = measure(n, horizon, args.threads, repeats, args.only)
    res["wall_s"] = time.perf_counter() - t0
    res["machine"] = info
    res["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"machine: {info['cpu']}; {info['usable_cpus']} usable CPUs; numba {info['numba']}")
    print(f"warm-up (cache load + every path once) {res['warmup_s']:.1f} s; paper scenario "
          f"best {res['paper_ns_best']:.1f} ns/sample-step over {res['paper_runs']} runs, "
          f"spread (max/min) {res['paper_spread']:.2f}; total {res['wall_s']:.0f} s")
    print()
    print(format_table(res))
    print()
    print("x paper: best of the option's runs / best of the paper runs interleaved with them; "
          "spread: the option's max/min run")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
