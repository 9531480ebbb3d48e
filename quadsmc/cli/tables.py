"""The terminal tables and numbers the commands print: success rates with intervals, quantiles, groups, rankings, and their JSON forms."""
from __future__ import annotations

import math

import typer

from quadsmc.cli.base import _fmt


def _key_metrics():
    """The metrics a sweep command prints: error, settling, effort, chattering,
    and the actuator demand (where the file records it)."""
    from quadsmc.core import layout as L
    keys = ("rms_e_late", "max_abs_e", "settle_time", "max_abs_u", "tv_u")
    return [f"{k}_{ch}" for k in keys for ch in L.CHANNELS] + [
        "sat_fraction", "max_rotor_speed", "max_thrust_weight"]


def _fmt_rate(rate, lo, hi) -> str:
    """A success rate and its 95 % interval: ``54.3% [51.2, 57.4]``."""
    if isinstance(rate, float) and math.isnan(rate):
        return "—"
    return f"{rate:.1%} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _key_columns(rates) -> list[str]:
    from quadsmc.results.summary import rate_columns
    return [c for c in rates.columns if c not in rate_columns()
            and not c.endswith((".lo", ".hi"))]


def _print_summary(rates, quants):
    """Overall (no groups) or per group of the categorical split."""
    keys = _key_columns(rates)
    if keys:
        typer.echo(f"split by {', '.join(keys)} (never pooled); success = not diverged and every "
                   "channel settled into its band; [95 % Wilson interval]")
        _print_groups(rates, quants, keys, p50=False)
        _print_quantiles(quants, keys)
        return
    r = rates.iloc[0]
    typer.echo(f"success {_fmt_rate(r.success_rate, r.success_ci_lo, r.success_ci_hi)} "
               f"({r.success} of {r.n}: not diverged and every channel settled into its band; "
               f"[95 % Wilson interval])   diverged {_fmt_pct(r.diverged_rate)}")
    typer.echo(_feasibility_line(r))
    _print_quantiles(quants, [])


def _feasibility_line(r) -> str:
    if isinstance(r.success_infeasible, float) and math.isnan(r.success_infeasible):
        return "feasibility: not recorded in this file (no 'feasible' column)"
    return (f"success & infeasible: {int(r.success_infeasible)} ({_fmt_pct(r.success_infeasible_rate)}"
            f" of all) succeeded only with more thrust than metric.thrust_weight_limit × m g; "
            f"feasible success {_fmt_rate(r.feasible_success_rate, r.feasible_success_ci_lo, r.feasible_success_ci_hi)}")


def _print_quantiles(quants, keys):
    from quadsmc.console import table
    if quants.empty:
        return
    table(["metric", "unit", *keys, "finite", "p5", "p50", "p95", "max"],
          [[r["metric"], r["unit"], *(str(r[k]) for k in keys), f"{r['count']:d}",
            *(_fmt(float(r[c])) for c in ("p5", "p50", "p95", "max"))]
           for r in quants.to_dict(orient="records")], left=2 + len(keys))


def _print_groups(rates, quants, keys, p50=True):
    """One line per group: its level of each key, n, success with interval,
    divergence, infeasible successes (and the p50 of each metric)."""
    from quadsmc.console import table
    ms = list(dict.fromkeys(quants["metric"])) if p50 and not quants.empty else []
    feas = not rates["success_infeasible"].isna().all()
    rows = []
    for r in rates.to_dict(orient="records"):
        row = [*(str(r[k]) for k in keys), f"{r['n']:d}",
               _fmt_rate(r["success_rate"], r["success_ci_lo"], r["success_ci_hi"]),
               _fmt_pct(r["diverged_rate"])]
        if feas:
            row.append(f"{int(r['success_infeasible']):d}")
        if ms:
            med = quants[quants["group"] == r["group"]].set_index("metric")["p50"]
            row += [_fmt(float(med[m])) for m in ms]
        rows.append(row)
    table([*keys, "n", "success [95 % CI]", "diverged", *(["succ&infeas"] if feas else []),
           *("p50 " + m for m in ms)], rows, left=len(keys))
    if not feas:
        typer.echo("feasibility: not recorded in this file (no 'feasible' column)")


def _print_ranking(ranking):
    import textwrap

    from quadsmc.results.ranking import RANK_METHOD
    typer.echo("what explains success: " + "\n  ".join(textwrap.wrap(f"({RANK_METHOD})", 96)))
    if ranking["spread"].max() == 0.0:
        typer.echo("  nothing to rank: every group has the same success rate")
        return
    w = max(len(p) for p in ranking["parameter"])
    for i, r in enumerate(ranking.itertuples(), 1):
        same = f"  (= {r.same_as})" if r.same_as else ""
        typer.echo(f"{i:3d}. {r.parameter:{w}}  {r.mutual_information:7.4f} bit  "
                   f"spread {r.spread:5.2f}  {r.groups} {r.kind}{same}")


def _clean(v):
    """A value for JSON: NumPy scalars as Python ones, NaN as null."""
    v = v.item() if hasattr(v, "item") else v
    return None if isinstance(v, float) and math.isnan(v) else v


def _records(df):
    """Rows as dicts with full float precision and NaN as null."""
    return [{k: _clean(v) for k, v in row.items()} for row in df.to_dict(orient="records")]


def _fmt_pct(x):
    return "—" if isinstance(x, float) and math.isnan(x) else f"{x:.1%}"
