"""Throughput of the Dask backend against the local one (issue: Scale-out).

    python -m benchmarks.dask_throughput [--n 20000] [--horizon 20] [--chunks 250 1000 5000]

Runs the amplitude study at n samples with the local backend (2 numba threads)
and with a LocalCluster of 2 single-threaded worker processes, for each chunk
size, and reports samples/s. The per-task overhead is measured with chunks of
one short sample (the kernel's own time subtracted), and the break-even chunk
size is where that overhead is 5 % of a chunk's compute time.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--chunks", type=int, nargs="+", default=[250, 1000, 5000])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)

    from quadsmc.study.builtin import amplitude
    from quadsmc.study.cluster import DaskExecutor
    from quadsmc.study.sweep import run_sweep, sweep

    base = {"sim.horizon": args.horizon}
    rows = []
    sweep(amplitude(n=8, base=base), chunk_size=8)  # compile / load the kernel here
    with tempfile.TemporaryDirectory() as tmp:
        for chunk in args.chunks:
            d = amplitude(n=args.n, base=base)
            t0 = time.perf_counter()
            run_sweep(d, Path(tmp) / f"local-{chunk}.parquet", chunk_size=chunk, n_threads=2)
            local = time.perf_counter() - t0
            t0 = time.perf_counter()
            run_sweep(d, Path(tmp) / f"dask-{chunk}", chunk_size=chunk, single_file=False,
                      executor=DaskExecutor(d, workers=2))
            dask = time.perf_counter() - t0
            rows.append({"chunk": chunk, "local_s": local, "dask_s": dask,
                         "local_samples_per_s": args.n / local, "dask_samples_per_s": args.n / dask})
        # per-task overhead: 200 tasks of one sample of 1 ms (kernel time negligible)
        tiny = amplitude(n=200, base={"sim.horizon": 0.001})
        ex = DaskExecutor(tiny, workers=2)
        t0 = time.perf_counter()
        run_sweep(tiny, Path(tmp) / "tiny", chunk_size=1, single_file=False, executor=ex)
        per_task = (time.perf_counter() - t0) / 200
        t0 = time.perf_counter()
        run_sweep(tiny, Path(tmp) / "tiny-local.parquet", chunk_size=1)
        per_chunk_local = (time.perf_counter() - t0) / 200
    per_sample = rows[-1]["local_s"] / args.n * 2     # one core's seconds per sample
    print(f"n = {args.n}, horizon {args.horizon} s, dt 1 ms; local = 2 numba threads, "
          f"dask = LocalCluster of 2 worker processes x 1 thread")
    print(f"{'chunk':>7} {'local [s]':>10} {'dask [s]':>9} {'local samples/s':>16} {'dask samples/s':>15}")
    for r in rows:
        print(f"{r['chunk']:7d} {r['local_s']:10.2f} {r['dask_s']:9.2f} "
              f"{r['local_samples_per_s']:16.0f} {r['dask_samples_per_s']:15.0f}")
    overhead = per_task - per_chunk_local
    breakeven = overhead / (0.05 * per_sample)
    print(f"per-chunk cost with 1-sample chunks: dask {per_task * 1e3:.1f} ms, local "
          f"{per_chunk_local * 1e3:.1f} ms -> Dask's own overhead {overhead * 1e3:.1f} ms per task")
    print(f"one sample of {args.horizon:g} s costs {per_sample * 1e3:.2f} ms on one core: "
          f"Dask overhead is 5 % of a task from about {breakeven:.0f} samples per chunk")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "per_task_s": per_task,
                                         "per_chunk_local_s": per_chunk_local,
                                         "breakeven_chunk": breakeven}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
