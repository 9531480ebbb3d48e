"""``quadsweep tune``: robust gain tuning (the library side is :mod:`quadsmc.tuning`)."""

from pathlib import Path
from typing import Annotated

import typer

from quadsmc.cli.base import (
    ParamsOpt,
    QuietOpt,
    _warm,
    command,
    interrupt_code,
    user_errors,
    with_params,
)
from quadsmc.cli.studies import ThreadsOpt


# ---------------------------------------------------------------------------
# tuning (quadsmc/tuning/run.py)
# ---------------------------------------------------------------------------
@command("tune")
@user_errors
def tune(
    file: Annotated[str, typer.Argument(
        metavar="NAME|PATH", help="A shipped tuning definition (tune) or a file (TOML; a path "
                                  "holds a / or ends in .toml); 'quadsweep init tune' copies it.")],
    trials: Annotated[int | None, typer.Option(
        metavar="N", help="Complete trials the study should hold (default: the file's 'trials'); "
             "a rerun continues up to this number.", min=0)] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="PATH", help="Directory of the outputs and of the default SQLite study "
                            "(default: results/<name>; the same command continues it).")] = None,
    storage: Annotated[str | None, typer.Option(
        metavar="URL", help="Optuna storage URL (default: sqlite:///OUT/study.db), e.g. "
             "postgresql://user:pw@host/db to share one study between hosts.")] = None,
    seed: Annotated[int | None, typer.Option(metavar="SEED",
                                                help="Replace the file's sampler seed.")] = None,
    sampler: Annotated[str | None, typer.Option(
        metavar="NAME", help="Replace the file's sampler: auto (TPE for one objective, NSGA-II for several), "
             "tpe, nsga2, cmaes or random.")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="NAME=VALUE",
        help="Override one parameter of the file's [scenarios.base] (repeatable); NAME may "
             "use * for the channel, e.g. gain.*.L=3.")] = None,
    params_file: ParamsOpt = None, threads: ThreadsOpt = None,
    quiet: QuietOpt = False,
    validate: Annotated[bool, typer.Option(
        "--validate/--no-validate", help="Score the best gains and the defaults on held-out "
                                         "scenarios (another seed) afterwards.")] = True,
    svg: Annotated[bool, typer.Option("--svg", help="Write SVG figures as well as PNG.")] = False,
):
    """Tune gains over a Monte-Carlo scenario set with Optuna (pip install 'quadsmc[tune]').

    Each trial runs the candidate on every scenario of the set (the same
    scenarios each time). The study lives in an Optuna storage, so Ctrl-C keeps
    the finished trials and the same command continues; several processes may
    share one --storage. Writes OUT/trials.parquet, history.png (and pareto.png
    with several objectives), best.toml (for --params), validation.csv.
    """
    from quadsmc.tuning.definition import TuneDef
    from quadsmc.tuning.run import run_tune
    from quadsmc.tuning.storage import import_optuna
    import_optuna()
    defn = TuneDef.load(file, overrides=with_params(params_file, set_), seed=seed,
                        sampler=sampler)
    out = out if out is not None else Path("results") / defn.name
    progress = None if quiet else (lambda line: typer.echo(line, err=True))
    _warm(quiet)
    try:
        run_tune(defn, out, storage=storage, trials=trials, n_threads=threads,
                 validate=validate, svg=svg, progress=progress,
                 echo=(lambda line: None) if quiet else typer.echo)
    except KeyboardInterrupt as exc:
        typer.echo("interrupted: the finished trials are kept in the study; run the same "
                   "command again to continue", err=True)
        raise typer.Exit(interrupt_code(exc)) from None
