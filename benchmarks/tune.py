"""Cost of a robust tuning: where the time of ``quadsweep tune`` goes.

    python -m benchmarks.tune [--trials 100] [--n 500] [--horizon 20] [--json PATH]

A tuning of the five gains of ``sweeps/tune.toml`` (β, L, observer pole, λ0,
λ1, tied across channels; one objective, the success rate, so TPE) over
``--n`` scenarios of the amplitude study (each channel's amplitude uniform on
[0, 10]) of ``--horizon`` seconds, ``--trials`` trials, in a fresh SQLite study
in a temporary directory, followed by the held-out validation (``--n``
scenarios, another seed) and the outputs. Prints the wall time and its shares:
the kernel (``run_table`` of the trials), Optuna (counting, ``ask`` with the
sampling, ``tell``, attributes — its SQLite storage included), scoring (table
building and aggregates), I/O (trials.parquet, figures, best.toml,
validation.csv) and the rest (validation runs, setup). The defaults are the
issue's 100 trials over 500 scenarios of 20 s.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def definition(n: int, horizon: float, trials: int, seed: int = 0) -> dict:
    amp = {"dist": "uniform", "low": 0.0, "high": 10.0}
    return {
        "name": "bench", "trials": trials, "seed": seed, "sampler": "tpe",
        "params": {"gain.*.beta": {"low": 0.5, "high": 8.0, "log": True},
                   "gain.*.L": {"low": 0.3, "high": 10.0, "log": True},
                   "gain.*.observer_pole": {"low": 1.0, "high": 20.0, "log": True},
                   "gain.*.lambda0": {"low": 2.0, "high": 15.0},
                   "gain.*.lambda1": {"low": 2.0, "high": 30.0}},
        "scenarios": {"n": n, "seed": 1, "base": {"sim.horizon": horizon},
                      "vary": {f"dist.{ch}.amplitude": dict(amp)
                               for ch in ("roll", "pitch", "yaw", "alt")}},
        "objectives": [{"metric": "success", "aggregate": "rate", "direction": "maximize"}],
        "validation": {"n": n, "seed": 2},
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)

    import quadsmc
    from quadsmc.tuning.definition import TuneDef
    from quadsmc.tuning.run import run_tune

    quadsmc.run_table(quadsmc.make_table(2, {"sim.horizon": 0.01}))   # kernel loaded once
    tdef = TuneDef.from_dict(definition(args.n, args.horizon, args.trials))
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_tune(tdef, Path(tmp) / "bench", validate=True, echo=lines.append)
        wall = time.perf_counter() - t0
    t = res.timing
    rest = max(0.0, wall - t.kernel - t.optuna - t.evaluate - t.io)
    out = {
        "trials": args.trials, "scenarios": args.n, "horizon_s": args.horizon,
        "wall_s": wall, "search_s": t.search,
        "kernel_s": t.kernel, "optuna_s": t.optuna, "scoring_s": t.evaluate, "io_s": t.io,
        "rest_s": rest,
        "share": {k: v / wall for k, v in (("kernel", t.kernel), ("optuna", t.optuna),
                                            ("scoring", t.evaluate), ("io", t.io), ("rest", rest))},
        "optuna_ms_per_trial": 1e3 * t.optuna / max(t.trials, 1),
        "kernel_ms_per_trial": 1e3 * t.kernel / max(t.trials, 1),
        "best_success_rate": float(res.trials["value:success.rate"].max()),
    }
    print(f"tuning: {args.trials} trials x {args.n} scenarios x {args.horizon:g} s "
          f"(TPE, SQLite), then validation on {args.n} held-out scenarios")
    print(f"wall {wall:.1f} s (search {t.search:.1f} s)")
    for k in ("kernel", "optuna", "scoring", "io", "rest"):
        print(f"  {k:8} {out[k + '_s'] if k != 'rest' else rest:8.2f} s  {out['share'][k]:6.1%}")
    print(f"per trial: kernel {out['kernel_ms_per_trial']:.0f} ms, Optuna "
          f"{out['optuna_ms_per_trial']:.1f} ms; best tuning success rate "
          f"{out['best_success_rate']:.1%}")
    for line in lines:
        if line.startswith(("defaults", "best", "validation")):
            print(line)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
