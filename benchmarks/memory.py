"""Peak memory of a streamed sweep against its size (issue: Sweeps).

Runs ``quadsweep amplitude`` in a fresh process for each n (short horizon: the
memory of a sweep depends on n and the chunk size, not on the horizon) and
reads the child's peak RSS from ``getrusage``. Streaming holds when the peak
for n = 200,000 is within 100 MB of the peak for n = 10,000.

    python -m benchmarks.memory [--n 10000 200000] [--horizon 0.05] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = r"""
import resource, subprocess, sys
rc = subprocess.run(sys.argv[1:]).returncode
peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(f"{rc} {peak_kb}")
"""


def peak_rss_mb(n: int, horizon: float, out: Path) -> tuple[float, float]:
    cmd = [sys.executable, "-m", "quadsmc.cli", "amplitude", "--n", str(n), "--quiet",
           "--set", f"sim.horizon={horizon}", "--out", str(out)]
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", _CHILD, *cmd], capture_output=True, text=True,
                         check=True)
    seconds = time.perf_counter() - t0
    rc, kb = res.stdout.strip().splitlines()[-1].split()
    if rc != "0":
        raise SystemExit(f"sweep of n={n} failed: {res.stdout}")
    return int(kb) / 1024.0, seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10_000, 200_000])
    ap.add_argument("--horizon", type=float, default=0.05, help="simulated seconds per sample")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    ap.add_argument("--limit-mb", type=float, default=100.0,
                    help="fail when the largest n's peak exceeds the smallest's by more")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            mb, s = peak_rss_mb(n, args.horizon, Path(tmp) / f"amp-{n}.parquet")
            size = (Path(tmp) / f"amp-{n}.parquet").stat().st_size / 2 ** 20
            rows.append({"n": n, "peak_rss_mb": round(mb, 1), "seconds": round(s, 2),
                         "file_mb": round(size, 1)})
    print(f"{'n':>8} {'peak RSS [MB]':>14} {'wall [s]':>9} {'file [MB]':>10}")
    for r in rows:
        print(f"{r['n']:8d} {r['peak_rss_mb']:14.1f} {r['seconds']:9.2f} {r['file_mb']:10.1f}")
    growth = rows[-1]["peak_rss_mb"] - rows[0]["peak_rss_mb"]
    ok = growth <= args.limit_mb
    print(f"peak RSS growth from n={rows[0]['n']} to n={rows[-1]['n']}: {growth:.1f} MB "
          f"({'within' if ok else 'OVER'} {args.limit_mb:.0f} MB)")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "growth_mb": growth, "ok": ok}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
