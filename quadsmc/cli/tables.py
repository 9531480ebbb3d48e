"""The terminal tables and numbers the commands print: success rates with intervals, quantiles, groups, rankings, and their JSON forms."""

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
    for line in (_diverged_by_line(r), _saturation_line(r)):
        if line:
            typer.echo(line)
    _print_quantiles(quants, [])


#: how the summary names the divergence tests (core.layout.DIVERGENCE) and the
#: short form of the group tables
_DIVERGED_BY = (("diverged_nonfinite", "non-finite state", "non-finite"),
                ("diverged_phi", "|phi| >= sim.max_angle", "phi"),
                ("diverged_theta", "|theta| >= sim.max_angle", "theta"),
                ("diverged_alt", "|z - r_alt| > sim.max_alt_error", "alt"))


def _recorded(r, name) -> bool:
    v = r[name] if isinstance(r, dict) else getattr(r, name, math.nan)
    return not (isinstance(v, float) and math.isnan(v))


def _diverged_by_line(r) -> str:
    """``diverged by: |phi| >= sim.max_angle 12, non-finite state 1`` (the
    tests that ended some sample), or nothing when none diverged or the file
    does not record the test."""
    if not _recorded(r, "diverged_phi"):
        return ""
    parts = [f"{text} {int(getattr(r, col))}" for col, text, _ in _DIVERGED_BY
             if getattr(r, col) > 0]
    return f"diverged by: {', '.join(parts)}" if parts else ""


def _saturation_line(r) -> str:
    """How many samples hit a rotor-speed limit (sat_fraction > 0), or
    nothing when the file does not record it."""
    if not _recorded(r, "saturated"):
        return ""
    line = (f"rotor-speed limit hit: {int(r.saturated)} of {r.n} samples "
            f"({_fmt_pct(r.saturated_rate)}; a rotor clipped to rotor.omega_min or omega_max "
            "on at least one step)")
    if _recorded(r, "out_of_thrust"):
        line += (f"; out of thrust: {int(r.out_of_thrust)} ({_fmt_pct(r.out_of_thrust_rate)}; "
                 "a rotor commanded to rotor.omega_max)")
    return line


def _count_cell(r: dict, col: str) -> str:
    """``3 (12.5%)``, or a dash where the group has no such count (NaN)."""
    if not _recorded(r, col):
        return "—"
    return f"{int(r[col]):d} ({_fmt_pct(r[f'{col}_rate'])})"


def _diverged_by_cell(r: dict) -> str:
    """The divergence tests of a group in a table cell: ``phi 3, alt 1``."""
    parts = [f"{short} {int(r[col])}" for col, _, short in _DIVERGED_BY if r[col] > 0]
    return ", ".join(parts) or "—"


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
    _print_outcomes(rates, keys)


def _print_outcomes(rates, keys):
    """Per group, what ended its diverged samples (the tests of SPEC §7) and
    how many hit a rotor-speed limit, where the file records them."""
    from quadsmc.console import table

    def recorded(c):
        return c in rates.columns and not rates[c].isna().all()
    why, sat = recorded("diverged_phi"), recorded("saturated")
    top = sat and recorded("out_of_thrust")
    if not (why or sat):
        return
    typer.echo("what ended the diverged samples" * why + " and " * (why and sat)
               + "samples with a rotor clipped to a rotor-speed limit" * sat + ":")
    table([*keys, "n", *(["diverged by"] if why else []), *(["saturated"] if sat else []),
           *(["out of thrust"] if top else [])],
          [[*(str(r[k]) for k in keys), f"{r['n']:d}",
            *([_diverged_by_cell(r)] if why else []),
            *([_count_cell(r, "saturated")] if sat else []),
            *([_count_cell(r, "out_of_thrust")] if top else [])]
           for r in rates.to_dict(orient="records")], left=len(keys))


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
