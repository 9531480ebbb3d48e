"""``quadsweep``: the command-line face of quadsmc. Thin: parse, call, print.

Bad input (a parameter that breaks its rule, an unknown name, a path that
cannot be written, a file that is not ours) prints one line on stderr and
exits with code 2; nothing is left half-written.
"""
from __future__ import annotations

import functools
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Annotated, Optional

import typer

from .errors import QuadsmcError, UserError

app = typer.Typer(
    name="quadsweep",
    help=("Monte-Carlo robustness studies of a quadrotor's disturbance-observer-based "
          "nonsingular terminal sliding-mode controller (Ahmed & Chen 2018). "
          "Every scenario value is a named parameter: 'quadsweep params' lists them, "
          "'--set NAME=VALUE' changes one. Units are SI (rad, m, s, N)."),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

SetOpt = Annotated[Optional[list[str]], typer.Option(
    "--set", "-s", metavar="NAME=VALUE",
    help="Override one parameter of the paper scenario (repeatable); NAME may use * for "
         "the channel, e.g. gain.*.L=3. Modes take labels: control.switching=tanh.")]


def user_errors(func):
    """Turn a QuadsmcError into one line on stderr and exit code 2."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except QuadsmcError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
    return wrapper


def fresh_path(stem: str, suffix: str = "", root: Path = Path("results")) -> Path:
    """``results/<stem>-YYYYmmdd-HHMMSS<suffix>``, made unique with -2, -3, ..."""
    import datetime as dt
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{stem}-{stamp}"
    path = base.with_name(base.name + suffix)
    k = 2
    while path.exists() or Path(str(path) + ".parts").exists():
        path = base.with_name(f"{base.name}-{k}{suffix}")
        k += 1
    return path


def check_writable_target(path: Path, overwrite: bool) -> None:
    """Refuse an existing target without --overwrite and an unwritable parent."""
    if path.exists() and not overwrite:
        raise UserError(f"--out {path}: exists; pass --overwrite to replace it")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {path}: cannot create {parent} ({exc.strerror})") from None
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".quadsmc-probe-"):
            pass
    except OSError as exc:
        raise UserError(f"--out {path}: cannot write in {parent} ({exc.strerror})") from None


def _fmt(x: float, unit: str = "") -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    return f"{x:.3g}" + (f" {unit}" if unit else "")


# ---------------------------------------------------------------------------
@app.command()
@user_errors
def params(
    pattern: Annotated[Optional[str], typer.Argument(
        help="Show only names containing this text (e.g. 'gain.roll' or 'dist').")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for machines.")] = False,
):
    """List every parameter: dotted name, default, unit and rule.

    Any of them can be set with --set NAME=VALUE and varied in a sweep file.
    """
    from .params import SPECS
    rows = [s for s in SPECS.values() if pattern is None or pattern in s.name]
    if pattern is not None and not rows:
        raise UserError(f"no parameter name contains {pattern!r}")
    if as_json:
        typer.echo(json.dumps([
            {"name": s.name, "default": s.default_text, "unit": s.unit, "rule": s.rule,
             "choices": list(s.choices), "help": s.help} for s in rows], indent=1))
        return
    w = max(len(s.name) for s in rows)
    wd = max(len(s.default_text) for s in rows)
    wu = max(len(s.unit) for s in rows)
    typer.echo(f"{'name':{w}}  {'default':{wd}}  {'unit':{wu}}  rule — meaning")
    for s in rows:
        typer.echo(f"{s.name:{w}}  {s.default_text:{wd}}  {s.unit:{wu}}  {s.rule} — {s.help}")


# ---------------------------------------------------------------------------
@app.command()
@user_errors
def simulate(
    set_: SetOpt = None,
    out: Annotated[Optional[Path], typer.Option(
        "--out", "-o", help="Directory to write (default: a fresh results/simulate-<time>).")] = None,
    every: Annotated[int, typer.Option(
        help="Keep one trajectory point every K steps (K >= 1).", metavar="K")] = 1,
    plots: Annotated[bool, typer.Option(
        "--plots/--no-plots", help="Write the paper's figures 4–15 and overview.png.")] = True,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out directory.")] = False,
):
    """Run one scenario (the paper's unless --set changes it) and write its trajectory.

    Writes OUT/trajectory.parquet (long format: t, the twelve states, U1..U4,
    d_<ch>, dhat_<ch>, s_<ch>), the figures, and prints a per-channel summary.
    """
    from . import results
    from .core import layout as L
    from .params import Scenario
    from .simulate import simulate as run_one

    if every < 1:
        raise UserError(f"--every: must be a positive whole number; got {every}")
    scenario = Scenario.from_assignments(set_ or [])
    out = out if out is not None else fresh_path("simulate")
    check_writable_target(out, overwrite)
    traj = run_one(scenario, every=every)

    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    try:
        meta = results.provenance(kind="trajectory", overrides=scenario.overrides,
                                  every=every, dt=scenario["sim.dt"],
                                  horizon=scenario["sim.horizon"], metrics=traj.metrics)
        results.write_parquet(traj.frame, tmp / "trajectory.parquet", meta)
        if plots:
            from .plots import trajectory_figures
            refs = {ch: scenario[f"ref.{ch}"] for ch in L.CHANNELS}
            trajectory_figures(traj.frame, refs, tmp)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)

    m = traj.metrics
    typer.echo(f"status: {traj.status.message}"
               + (f" at t = {m['t_diverged']:.3f} s" if traj.status.value else ""))
    head = f"{'channel':8} {'final |e|':>12} {'settling':>10} {'max |u|':>14} {'RMS d-dhat (2nd half)':>22}"
    typer.echo(head)
    for ch in L.CHANNELS:
        xu = results.unit_of(f"max_abs_e_{ch}")
        typer.echo(f"{ch:8} {_fmt(m[f'final_abs_e_{ch}'], xu):>12} "
                   f"{_fmt(m[f'settle_time_{ch}'], 's'):>10} "
                   f"{_fmt(m[f'max_abs_u_{ch}'], results.unit_of(f'max_abs_u_{ch}')):>14} "
                   f"{_fmt(m[f'rms_dtilde_late_{ch}'], results.unit_of(f'rms_dtilde_late_{ch}')):>22}")
    typer.echo(f"settling = time after which |e| stays below metric.<ch>.band; wrote {out}/")


def main():  # console-script entry point
    try:
        app()
    except KeyboardInterrupt:  # pragma: no cover - interactive
        typer.echo("interrupted", err=True)
        sys.exit(130)
