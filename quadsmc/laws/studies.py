"""The amplitude and frequency-mismatch studies under any list of laws
(docs/robustness.md §7), through :func:`quadsmc.run`:

    python -m quadsmc.laws.studies [--n 200] [--laws do_ntsmc,super_twisting,...]

Every law sees the same scenarios (common random numbers): the amplitude
study is ``quadsweep compare``'s sweep (one disturbance amplitude per
scenario, tied across the four channels, uniform on [0, amax]); the
frequency-mismatch study crosses the observer's assumed frequency (a grid
from half to twice the true 1 rad/s) with amplitudes uniform on [0, 3]
(``sweeps/frequency_mismatch.toml``'s design). Paper scenario otherwise.
"""
from __future__ import annotations

import argparse

import numpy as np

#: the laws compared by default: the paper's, the linear SMC, and the shipped examples
DEFAULT_LAWS = ("do_ntsmc", "linear_smc", "super_twisting", "integral_smc")
MISMATCH = (0.5, 0.7, 0.9, 1.0, 1.1, 1.5, 2.0)


def _wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson interval of k successes in n."""
    if n == 0:
        return float("nan"), float("nan")
    z = 1.959963984540054
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return 100 * (c - h), 100 * (c + h)


def amplitude(laws, n: int = 200, seed: int = 0, amax: float = 6.0, horizon: float = 20.0):
    """One frame per law: the same n tied amplitudes U(0, amax), run as
    ``quadsweep compare`` runs them (:func:`quadsmc.study.builtin.compare`)."""
    from quadsmc.study.builtin import compare
    from quadsmc.study.sweep import sweep
    laws = tuple(laws)
    df = sweep(compare(n=n, seed=seed, amax=amax, controllers=laws,
                       base={"sim.horizon": horizon}))
    from .load import resolve
    named = {spec: resolve(spec).name for spec in laws}
    return {spec: df[df["controller"] == named[spec]].reset_index(drop=True) for spec in laws}


def frequency_mismatch(laws, n: int = 50, seed: int = 0, horizon: float = 20.0,
                       grid=MISMATCH):
    """One frame per law: each observer frequency of ``grid`` with the same n
    amplitudes U(0, 3)."""
    import pandas as pd

    import quadsmc
    amp = np.random.default_rng(seed).uniform(0.0, 3.0, n)
    w = np.repeat(np.asarray(grid, dtype=float), n)
    df = pd.DataFrame({"dist.*.amplitude": np.tile(amp, len(grid)),
                       "dist.*.observer_frequency": w, "sim.horizon": horizon})
    return {law: quadsmc.run(df, law=law) for law in laws}


def _rate(df) -> str:
    k, n = int(df["success"].sum()), len(df)
    lo, hi = _wilson(k, n)
    return f"{100 * k / n:5.1f}% [{lo:4.1f}, {hi:5.1f}]"


def amplitude_table(frames) -> str:
    lines = [f"{'law':<16} {'n':>4}  {'success [95 % CI]':<21} {'diverged':>8}  "
             f"{'p50 RMS e roll late':>19}  {'p50 RMS e alt late':>18}"]
    for law, df in frames.items():
        ok = df[~df["diverged"]]
        lines.append(f"{law:<16} {len(df):>4}  {_rate(df):<21} {100 * df['diverged'].mean():7.1f}%  "
                     f"{ok['rms_e_late_roll'].median():19.3g}  {ok['rms_e_late_alt'].median():18.3g}")
    return "\n".join(lines)


def mismatch_table(frames) -> str:
    any_df = next(iter(frames.values()))
    grid = sorted(set(any_df["dist.roll.observer_frequency"]))
    head = f"{'observer w [rad/s]':<19}" + "".join(f" {law:>22}" for law in frames)
    lines = [head]
    for w in grid:
        row = f"{w:<19g}"
        for df in frames.values():
            row += f" {_rate(df[df['dist.roll.observer_frequency'] == w]):>22}"
        lines.append(row)
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m quadsmc.laws.studies",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="amplitude draws (default 200)")
    ap.add_argument("--n-mismatch", type=int, default=50,
                    help="amplitude draws per observer frequency (default 50)")
    ap.add_argument("--laws", default=",".join(DEFAULT_LAWS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    laws = tuple(x.strip() for x in args.laws.split(",") if x.strip())
    print(f"amplitude study: n = {args.n} tied amplitudes U(0, 6), seed {args.seed}, T = 20 s")
    print(amplitude_table(amplitude(laws, args.n, args.seed)))
    print()
    print(f"frequency mismatch: true 1 rad/s; n = {args.n_mismatch} amplitudes U(0, 3) per "
          f"observer frequency, seed {args.seed}; success [95 % CI]")
    print(mismatch_table(frequency_mismatch(laws, args.n_mismatch, args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
