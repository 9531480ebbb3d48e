"""``quadsweep params`` (every named parameter) and ``quadsweep simulate`` (one recorded run and its figures)."""

import json
import math
import os
import shutil
from pathlib import Path
from typing import Annotated

import typer

from quadsmc.cli.base import (
    JsonOpt,
    LawOpt,
    ParamsOpt,
    PlotOpt,
    PlotsAliasOpt,
    QuietOpt,
    SetOpt,
    SvgOpt,
    _fmt,
    _plot_wanted,
    _warm,
    check_svg,
    command,
    fresh_path,
    user_errors,
    with_params,
)
from quadsmc.cli.tables import _clean
from quadsmc.errors import UserError


# ---------------------------------------------------------------------------
@command("params")
@user_errors
def params(
    pattern: Annotated[str | None, typer.Argument(
        help="Show only names containing this text (e.g. 'gain.roll' or 'dist').")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for machines.")] = False,
    law: LawOpt = None,
):
    """List every parameter: dotted name, default, unit and rule.

    Any of them can be set with --set NAME=VALUE and varied in a sweep file.
    With --law, the law's own parameters (gain.<ch>.<name>) come after them.
    """
    from quadsmc.scenario.specs import SPECS
    rows = list(SPECS.values())
    if law is not None:
        from quadsmc.laws import resolve
        from quadsmc.scenario.specs import ParamSpec
        lw = resolve(law)
        if not lw.builtin:
            rows += [ParamSpec(name, lw.spec(name).default_of(name.split(".")[1]),
                               lw.spec(name).unit, lw.spec(name).rule,
                               f"law {lw.name}: {lw.spec(name).help}")
                     for name in lw.columns()]
    rows = [s for s in rows if pattern is None or pattern in s.name]
    if pattern is not None and not rows:
        raise UserError(f"no parameter name contains {pattern!r}")
    if as_json:
        # typed: default a number (a mode's label; "inf" for no limit, as result
        # metadata stores it; null when derived), limits the rule as data
        typer.echo(json.dumps([
            {"name": s.name, "default": s.default_value, "default_text": s.default_text,
             "derived": s.derived or None, "unit": s.unit, "rule": s.rule, "limits": s.limits,
             "choices": list(s.choices), "help": s.help} for s in rows], indent=1))
        return
    from quadsmc.console import table
    table(["name", "default", "unit", "rule — meaning"],
          [[s.name, s.default_text, s.unit, f"{s.rule} — {s.help}"] for s in rows], left=4)


# ---------------------------------------------------------------------------
@command("simulate")
@user_errors
def simulate(
    set_: SetOpt = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="PATH",
        help="Directory to write (default: a fresh results/simulate-<time>).")] = None,
    every: Annotated[int, typer.Option(
        help="Keep one trajectory point every K steps (K >= 1).", metavar="K")] = 1,
    plot: PlotOpt = False, plots: PlotsAliasOpt = None, svg: SvgOpt = False,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out directory.")] = False,
    params_file: ParamsOpt = None, quiet: QuietOpt = False, as_json: JsonOpt = False,
    law: LawOpt = None,
):
    """Run one scenario (the paper's unless --set changes it) and write its trajectory.

    Writes OUT/trajectory.parquet (a wide table: t and one column per signal:
    the twelve states, U1..U4, d_<ch>, dhat_<ch>, s_<ch>, r_<ch>, r_x, r_y),
    with --plot the paper's figures 4-15 and overview.png, and prints the
    status (a diverged run: which test fired, when, on which channel), the
    hover rotor speed and thrust-to-weight ratio, and a per-channel summary.
    """
    import numpy as np

    import quadsmc.files.owned as owned
    import quadsmc.files.targets as outputs
    import quadsmc.limits as budget
    import quadsmc.results.files as result_files
    from quadsmc.core import layout as L
    from quadsmc.engine.runner import option_paths
    from quadsmc.engine.runner import simulate as run_one
    from quadsmc.scenario.params import Scenario

    budget.whole_number("--every", every, 1, budget.MAX_STEPS)
    assignments, lw = with_params(params_file, set_), None
    own: dict[str, float] = {}
    from quadsmc.laws.values import take_kind
    law, assignments = take_kind(law, assignments)
    if law is not None:     # the law is found and compiled before any sample runs
        from quadsmc.laws import resolve, split_assignments
        from quadsmc.laws.build import compile_law
        lw = resolve(law)
        assignments, own = split_assignments(lw, assignments)
        if lw.builtin:
            assignments = [*assignments, f"control.kind={lw.name}"]
        else:
            compile_law(lw)
    scenario = Scenario.from_assignments(assignments)
    budget.check_run(scenario.row[None, :], [0], every,   # the trace, at its peak, fits
                     copies=budget.TRACE_COPIES)
    plot = _plot_wanted(plot, plots)
    check_svg(svg, plot)
    out = out if out is not None else fresh_path("simulate")
    outputs.check_target(out, overwrite=overwrite)
    _warm(quiet, lambda: option_paths(scenario.row[None, :]))  # input checked: compile now
    with outputs.OutputLock(out) as lock:
        outputs.check_target(out, overwrite=overwrite)   # again, under the lock
        traj = run_one({**scenario.overrides, **own}, every=every, law=lw) if lw \
            else run_one(scenario, every=every)
        budget.check_metrics(scenario.row[None, :], np.array([[traj.metrics[m]
                                                                for m in L.METRIC_NAMES]]))
        tmp = outputs.temp_dir(out, lock)
        try:
            meta = result_files.provenance(kind="trajectory", overrides=scenario.overrides,
                                      every=every, dt=scenario["sim.dt"],
                                      horizon=scenario["sim.horizon"], metrics=traj.metrics,
                                      **({"law": traj.frame.attrs["law"]} if lw else {}))
            try:
                result_files.write_parquet(traj.frame, tmp / "trajectory.parquet", meta)
            except OSError as exc:           # Arrow's error names no file: say which
                from quadsmc.errors import disk_reason
                raise UserError(f"--out {out}: cannot write the trajectory "
                                f"({disk_reason(exc)})") from None
            if plot:
                # the figures Trajectory.plot draws
                traj.draw_figures(tmp, ("png", "svg") if svg else ("png",))
            # the manifest: what quadsmc wrote here, so that --overwrite may replace it
            owned.write_manifest(tmp, {"kind": "trajectory", "meta": meta},
                                 files={n: owned.file_entry(tmp / n) for n in sorted(os.listdir(tmp))})
            outputs.check_target(out, overwrite=overwrite)   # nothing of a user's appeared
            outputs.install_dir(tmp, out, lock)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
            lock.register(tmp, False)

    from quadsmc.scenario import vehicles
    from quadsmc.scenario.specs import column
    _print_trajectory(traj, out, quiet, as_json, vehicles.headroom(scenario.row, column))


#: The per-channel columns of simulate's summary: (metric stem, header); the
#: unit of each comes from the metric's own (result_columns.unit_of).
SIMULATE_COLUMNS = (("final_abs_e", "final |e|"), ("settle_time", "settling"),
                    ("max_abs_u", "max |u|"), ("rms_dtilde_late", "RMS d-dhat (2nd half)"))


def _print_trajectory(traj, out, quiet, as_json, headroom):
    import quadsmc.results.columns as result_columns
    from quadsmc.console import table
    from quadsmc.core import layout as L
    m = traj.metrics
    diverged = bool(traj.status.value)
    # of the plant (SPEC §15): the rotors lift the true vehicle
    omega_h, tw = float(headroom["hover_speed"]), float(headroom["thrust_to_weight"])
    why = traj.divergence
    if as_json:
        chans = [{"channel": ch, **{k: _clean(m[f"{k}_{ch}"]) for k, _ in SIMULATE_COLUMNS},
                  "units": {k: result_columns.unit_of(f"{k}_{ch}") for k, _ in SIMULATE_COLUMNS}}
                 for ch in L.CHANNELS]
        typer.echo(json.dumps({"status": traj.status.name.lower(), "message": traj.status.message,
                               "t_diverged": _clean(m["t_diverged"]) if diverged else None,
                               "divergence": None if why is None else
                               {k: _clean(v) for k, v in why.items() if k != "text"},
                               "hover_rotor_speed": omega_h,
                               # null: no rotor limit (rotor.omega_max = inf)
                               "thrust_weight_max": tw if math.isfinite(tw) else None,
                               "out": str(out), "channels": chans,
                               "headroom": {k: v if not isinstance(v, float) or math.isfinite(v)
                                            else None for k, v in headroom.items()}}, indent=1))
        return
    if quiet:
        return
    typer.echo(f"status: diverged at t = {m['t_diverged']:.4g} s: {why['text']}" if why
               else f"status: {traj.status.message}")
    table(["channel", *(h for _, h in SIMULATE_COLUMNS)],
          [[ch, *(_fmt(m[f"{k}_{ch}"], result_columns.unit_of(f"{k}_{ch}")) for k, _ in SIMULATE_COLUMNS)]
           for ch in L.CHANNELS])
    typer.echo(f"settling = time after which |e| stays below metric.<ch>.band; wrote {out}/")
    from quadsmc.scenario import vehicles
    typer.echo(vehicles.headroom_line(headroom))
