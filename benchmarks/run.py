"""The speed harness: ``python -m benchmarks.run [--quick] [--gate RATIO] [--json PATH]``.

Runs every row of :mod:`benchmarks.baselines` in its own subprocess (clean
heap, clean thread pools, memory high-water mark of that row alone), checks
each baseline's final plant state against the kernel's on the same samples,
and prints one aligned table plus the machine it ran on.

Cost is compared per *sample-step* (one RK4 step of one sample, control update
included; SPEC.md §8). Baselines too slow for the full workload run on fewer
samples or steps; the table says so and compares the per-sample-step cost.

The quadsmc rows are its two drivers: the lane-blocked sweep driver
``quadsmc.core.blocked.run_batch_blocked`` (what every sweep runs) and its
one-lane form ``run_traced`` (what a traced row or ``simulate`` costs; it runs
on fewer samples, ``--trace-samples``). Their metric rows must agree bit for
bit; the baselines are checked against the trace driver's final states.

``--gate RATIO`` exits 1 unless the sweep driver on 2 threads is at least
RATIO times faster than the NumPy baseline of the same run and every check
passed. ``--cold`` adds the cold compile time of each driver (a fresh process
with an empty numba cache, ~1 min each; off with ``--quick``).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

#: Largest |Δ| of any final plant state against the kernel, per configuration.
#: Neither is 1e-12, because the loop amplifies rounding (tests/test_oracle.py):
#: smooth (tanh, model derivative): once a channel's v = x2 + d̂ is within
#: ~(dt·β·q/p)^(3/2) ≈ 4e-5 of 0 the ZOH'd cube-root term chatters, and
#: rounding then moves the states by up to ~3e-5 (measured) — tolerance 1e-3;
#: paper (sign, Levant): rounding decides the chattering itself; a one-ulp
#: change of z(0) moves the rates by ~4e-3 rad/s at t = 2 s — tolerance 2e-2.
#: A baseline with a wrong equation misses these by orders of magnitude.
TOLERANCE = {"smooth": 1e-3, "paper": 2e-2}
N_CHECK = 64


# --------------------------------------------------------------------------
# the worker side: one row, one process
# --------------------------------------------------------------------------
def _worker(spec: dict) -> dict:
    from benchmarks import baselines as B
    kind = spec["kind"]
    if kind == "check":
        return {"finals": [B.kernel_final_states(B.bench_table(n, h, spec["config"])).tolist()
                           for n, h in spec["sets"]]}
    table = B.bench_table(spec["n"], spec["horizon"], spec["config"])
    if kind == "traced":
        return B.run_traced_row(table, spec["threads"], spec["repeats"], N_CHECK)
    if kind == "blocked":
        return B.run_blocked(table, spec["threads"], spec["repeats"], N_CHECK)
    if kind == "numpy":
        return B.run_numpy(table, N_CHECK, note=spec.get("note", ""))
    if kind == "scipy":
        return B.run_scipy(table, spec["rtol"], spec["atol"])
    if kind == "jax":
        reason = B.jax_available()
        if reason:
            return {"skipped": f"import jax failed ({reason})"}
        return B.run_jax(table, N_CHECK, note=spec.get("note", ""))
    raise ValueError(f"unknown worker kind {kind!r}")


def _subprocess(cmd: list[str], env_extra: dict | None = None, timeout: float = 7200):
    """Run ``cmd`` in the repository with it on PYTHONPATH (plus ``env_extra``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    env.update(env_extra or {})
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def _error(proc) -> dict:
    """The last lines a failed subprocess printed, as a result row's error."""
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
    return {"error": " | ".join(tail) or f"exit code {proc.returncode}"}


def _spawn(spec: dict, env_extra: dict | None = None, timeout: float = 7200) -> dict:
    """Run one worker in a fresh interpreter and return its JSON result."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.json"
        proc = _subprocess([sys.executable, "-m", "benchmarks.run", "--worker", json.dumps(spec),
                            "--worker-out", str(out)], env_extra, timeout)
        if proc.returncode != 0 or not out.exists():
            return _error(proc)
        return json.loads(out.read_text())


def _cold(which: str, cache: str) -> dict:
    """Cold compile time in a fresh ``python -c`` process whose numba cache is
    the empty directory ``cache``: the process a user's first ``quadsweep``
    call is. (A compile timed inside a ``-m benchmarks.run --worker`` process
    took 53–60 s instead of 35–39 s with the old scalar kernel, for a reason
    not found: not the threading layer, not warnings, not ``-m`` itself; so
    this row is not measured there.)"""
    code = ("import sys; from benchmarks import baselines as B; "
            "print(B.cold_compile_seconds(sys.argv[1]))")
    proc = _subprocess([sys.executable, "-c", code, which], {"NUMBA_CACHE_DIR": cache}, 3600)
    try:
        return {"cold_compile_s": float(proc.stdout.strip().splitlines()[-1])}
    except (ValueError, IndexError):
        return _error(proc)


# --------------------------------------------------------------------------
# the plan
# --------------------------------------------------------------------------
def _plan(args) -> list[dict]:
    import numba
    threads2 = min(2, numba.config.NUMBA_NUM_THREADS)
    n, horizon, cfg = args.n, args.horizon, args.config
    # best of 3 everywhere: the shared machine's speed wanders by ±20 % from
    # call to call
    repeats = 3
    n_tr = min(n, args.trace_samples)
    b_h = min(horizon, args.baseline_horizon)
    short = b_h < horizon
    note = (f"{b_h:g} s of the {horizon:g} s horizon (per-sample-step cost compared)"
            if short else "")
    rows = [
        {"kind": "traced", "threads": 1, "n": n_tr, "horizon": horizon, "config": cfg,
         "repeats": repeats},
        {"kind": "traced", "threads": threads2, "n": n_tr, "horizon": horizon, "config": cfg,
         "repeats": repeats},
        {"kind": "blocked", "threads": 1, "n": n, "horizon": horizon, "config": cfg,
         "repeats": repeats},
        {"kind": "blocked", "threads": threads2, "n": n, "horizon": horizon, "config": cfg,
         "repeats": repeats, "is_gate_kernel": True},
        {"kind": "numpy", "n": n, "horizon": b_h, "config": cfg, "note": note},
        {"kind": "scipy", "n": args.scipy_samples, "horizon": min(horizon, args.scipy_horizon),
         "config": cfg, "rtol": 1e-3, "atol": 1e-6},
        {"kind": "jax", "n": n, "horizon": b_h, "config": cfg, "note": note},
    ]
    return rows


def _same_bits(a, b) -> bool:
    """Equal arrays, NaN equal to NaN (metrics of channels without a value)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _check(rows: list[dict], results: list[dict], config: str) -> None:
    """Fill ``check`` (text) and ``ok`` of every result, in place."""
    tol = TOLERANCE[config]
    sets, where = [], []
    for i, (spec, res) in enumerate(zip(rows, results)):
        if "final" in res and spec["kind"] not in ("traced", "blocked"):
            sets.append((len(res["final"]), spec["horizon"]))
            where.append(i)
    finals = _spawn({"kind": "check", "config": config, "sets": sets}) if sets else {"finals": []}
    if "error" in finals:
        for i in where:
            results[i].update(check=f"FAIL (check run: {finals['error']})", ok=False)
        return
    for i, kernel_final in zip(where, finals["finals"]):
        diff = float(np.max(np.abs(np.asarray(results[i]["final"]) - np.asarray(kernel_final))))
        ok = bool(diff <= tol)
        results[i].update(max_diff=diff, ok=ok,
                          check=f"{'PASS' if ok else 'FAIL'} max|Δx| {diff:.1e} (tol {tol:g})")
    # both drivers, every thread count: the same metric rows, bit for bit
    heads = [r["metrics_head"] for s, r in zip(rows, results)
             if s["kind"] in ("traced", "blocked") and "metrics_head" in r]
    k = min((len(h) for h in heads), default=0)
    for spec, res in zip(rows, results):
        if spec["kind"] in ("traced", "blocked") and "metrics_head" in res:
            same = k > 0 and all(_same_bits(res["metrics_head"][:k], h[:k]) for h in heads)
            res.update(ok=same, max_diff=0.0 if same else None,
                       check=f"PASS = both drivers, every thread count, bit for bit ({k} rows)"
                       if same else "FAIL metric rows differ between drivers or thread counts")
    for res in results:
        if "error" in res:
            res.update(ok=False, check=f"FAIL ({res['error'][:80]})")
        elif "skipped" in res:
            res.update(ok=True, check="skipped")


# --------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------
def _fmt(value, spec="{:.2f}", missing="-"):
    return missing if value is None else spec.format(value)


def _table(rows, results, kernel_ns, cold, ratio_label) -> str:
    head = ["row", "samples x steps", "ns/sample-step", f"x {ratio_label}", "peak MB",
            "compile s", "check"]
    lines = []
    for spec, res in zip(rows, results):
        name = res.get("name") or spec["kind"]
        if "ns_per_sample_step" not in res:
            lines.append([name, "-", "-", "-", "-", "-", res.get("check", "")])
            continue
        ns = res["ns_per_sample_step"]
        cold_s = cold.get(spec["kind"])
        compile_s = cold_s if cold_s is not None else res.get("compile_s")
        lines.append([
            name, f"{res['n_samples']} x {res['n_steps']}", f"{ns:,.1f}",
            _fmt(ns / kernel_ns if kernel_ns else None, "{:.2f}"),
            _fmt(res.get("peak_mb"), "{:.1f}"),
            _fmt(compile_s, "{:.2f}") + (" (cold)" if cold_s is not None else ""),
            res.get("check", ""),
        ])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines)]
    right = {1, 2, 3, 4, 5}

    def fmt(cells):
        return "  ".join(str(c).rjust(w) if i in right else str(c).ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths)))
    sep = "  ".join("-" * w for w in widths)
    return "\n".join([fmt(head), sep] + [fmt(c) for c in lines])


def _machine_text(info: dict, layer: str | None) -> str:
    return (f"machine: {info['cpu']}; {info['logical_cpus']} logical CPUs "
            f"({info['usable_cpus']} usable); Python {info['python']}, numpy {info['numpy']}, "
            f"numba {info['numba']} (threads: {layer or '?'}), scipy {info['scipy']}, "
            f"jax {info['jax'] or 'not installed'}")


# --------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------
def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=None, help="samples (default 5000; 2000 with --quick)")
    p.add_argument("--horizon", type=float, default=None,
                   help="simulated time per sample, s (default 20; 2 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="CI mode: n = 2000, horizon 2 s, no cold-compile rows")
    p.add_argument("--config", choices=sorted(TOLERANCE), default="paper",
                   help="paper: sign switching + Levant (default); smooth: tanh + model derivative")
    p.add_argument("--baseline-horizon", type=float, default=2.0,
                   help="longest horizon the NumPy and JAX rows run, s (default 2)")
    p.add_argument("--scipy-samples", type=int, default=None, help="samples of the SciPy row (default 3; 2 quick)")
    p.add_argument("--scipy-horizon", type=float, default=None, help="horizon of the SciPy row, s (default 0.2; 0.1 quick)")
    p.add_argument("--trace-samples", type=int, default=None,
                   help="samples of the trace-driver rows (default 200; 500 with --quick)")
    p.add_argument("--cold", action=argparse.BooleanOptionalAction, default=None,
                   help="time each driver's cold compile in a fresh process (default: on, "
                        "off with --quick)")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    p.add_argument("--gate", type=float, default=None, metavar="RATIO",
                   help="exit 1 unless the sweep driver (2 threads) is RATIO times faster than NumPy and all checks pass")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--worker-out", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    quick = args.quick
    args.n = args.n or (2000 if quick else 5000)
    args.horizon = args.horizon or (2.0 if quick else 20.0)
    args.scipy_samples = args.scipy_samples or (2 if quick else 3)
    args.scipy_horizon = args.scipy_horizon or (0.1 if quick else 0.2)
    args.trace_samples = args.trace_samples or (500 if quick else 200)
    args.cold = (not quick) if args.cold is None else args.cold
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.worker:
        result = _worker(json.loads(args.worker))
        Path(args.worker_out).write_text(json.dumps(result))
        return 0

    from benchmarks import baselines as B
    info = B.machine()
    rows = _plan(args)
    print(f"quadsmc benchmark: config {args.config}, {args.n} samples, horizon {args.horizon:g} s, "
          f"dt 1 ms{' (quick)' if args.quick else ''}", flush=True)
    cold = {}
    for kind, fn in (("traced", "run_traced"), ("blocked", "run_batch_blocked")):
        if not args.cold:
            break
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
            res = _cold(kind, cache)
        cold[kind] = res.get("cold_compile_s")
        print(f"  cold compile of {fn} (empty NUMBA_CACHE_DIR): {_fmt(cold[kind])} s"
              + (f" [{res['error']}]" if "error" in res else ""), flush=True)
    results = []
    for spec in rows:
        if spec["kind"] == "jax" and importlib.util.find_spec("jax") is None:
            res = {"skipped": "jax is not installed (pip install jax)"}
        else:
            res = _spawn(spec)
        results.append(res)
        status = res.get("error") or res.get("skipped") or \
            f"{res['ns_per_sample_step']:,.1f} ns/sample-step ({res['seconds']:.2f} s)"
        print(f"  {res.get('name', spec['kind'])}: {status}", flush=True)
    _check(rows, results, args.config)

    kernel = next((r for s, r in zip(rows, results) if s.get("is_gate_kernel")), {})
    numpy_row = next((r for s, r in zip(rows, results) if s["kind"] == "numpy"), {})
    kernel_ns = kernel.get("ns_per_sample_step")
    ratio = (numpy_row["ns_per_sample_step"] / kernel_ns
             if kernel_ns and "ns_per_sample_step" in numpy_row else None)

    print()
    print(_machine_text(info, kernel.get("threading_layer")))
    print("peak MB: rise of the process's resident-set high-water mark during the timed call")
    print()
    gate_label = f"sweep({rows[3]['threads']}t)"
    print(_table(rows, results, kernel_ns, cold, gate_label))
    notes = [(r.get("name", s["kind"]), r.get("note") or r.get("skipped"))
             for s, r in zip(rows, results)]
    for name, note in notes:
        if note:
            print(f"  * {name}: {note}")
    print()
    all_ok = all(r.get("ok", False) for r in results)
    if ratio is not None:
        print(f"{gate_label} is {ratio:.2f}x faster than the NumPy baseline (per sample-step)")
    else:
        print("kernel/NumPy ratio unavailable (a row failed)")

    gate_ok = None
    if args.gate is not None:
        gate_ok = ratio is not None and ratio >= args.gate and all_ok
        why = [] if all_ok else ["a check failed"]
        if ratio is None or ratio < args.gate:
            why.append(f"ratio {_fmt(ratio)} < {args.gate:g}")
        print(f"gate (>= {args.gate:g}x and every check passing): "
              f"{'PASS' if gate_ok else 'FAIL: ' + '; '.join(why)}")

    if args.json:
        slim = [{k: v for k, v in r.items() if k not in ("final", "metrics_head")}
                for r in results]
        args.json.write_text(json.dumps({
            "machine": info, "args": {k: (str(v) if isinstance(v, Path) else v)
                                      for k, v in vars(args).items() if not k.startswith("worker")},
            "cold_compile_s": cold, "rows": [dict(spec=s, **r) for s, r in zip(rows, slim)],
            "ratio_numpy_over_kernel2": ratio, "all_checks_ok": all_ok, "gate_ok": gate_ok,
        }, indent=2))
    return 1 if gate_ok is False else 0


if __name__ == "__main__":
    sys.exit(main())
