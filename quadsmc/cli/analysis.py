"""The commands that read results: ``summarize``, ``plot`` and ``report``."""

import json
import shutil
from pathlib import Path
from typing import Annotated

import typer

from quadsmc.cli.base import QuietOpt, ResultArg, command, user_errors
from quadsmc.cli.tables import _key_columns, _print_groups, _print_ranking, _print_summary, _records
from quadsmc.errors import UserError


def _plots(df, meta, path, bins, svg, x, y, metric, overwrite=True):
    """:func:`_draw_plots` into a temporary directory, then every figure put
    beside ``path`` once all of their targets are checked (a refusal writes
    nothing). Runs under the result's output lock."""
    from quadsmc.files.targets import publish, temp_dir
    path = Path(path)
    tmp = temp_dir(path)
    try:
        drawn = _draw_plots(df, meta, tmp / path.name, bins, svg, x, y, metric)
        return publish(drawn, path.parent, overwrite=overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        from quadsmc.files.owned import current_register
        reg = current_register.get()
        if reg is not None:
            reg(tmp, False)


def _draw_plots(df, meta, path, bins, svg, x, y, metric):
    """The figures of :func:`quadsmc.figures.analysis.sweep_figures` (what
    ``quadsmc.plot`` returns), written as ``<stem>-<name>.png`` (and ``.svg``)."""
    from quadsmc.figures.analysis import sweep_figures
    fmt = ("png", "svg") if svg else ("png",)
    path = Path(path)
    base = path.parent / path.name.removesuffix(".parquet")
    return sweep_figures(df, meta, x=x, y=y, metric=metric, bins=bins).save(f"{base}-", fmt)


@command("summarize")
@user_errors
def summarize(
    file: ResultArg,
    by: Annotated[list[str] | None, typer.Option(
        metavar="NAME",
        help="Group by this parameter or metric; repeat to group by every combination "
             "(--by A --by B). A mode groups by label, a grid by value, anything else by "
             "--bins equal-width bins.")] = None,
    bins: Annotated[int, typer.Option(metavar="N", help="Number of equal-width bins for --by "
                                           "(a gridded parameter, with few repeated values, is grouped by value).")] = 10,
    metric: Annotated[list[str] | None, typer.Option(
        "--metric", "-m", metavar="NAME",
        help="Only these metrics (repeatable; default all, or rms_e_late_* with --by).")] = None,
    where: Annotated[list[str] | None, typer.Option(
        "--where", "-w", metavar="NAME=VALUE",
        help="Only the samples whose column NAME equals VALUE (repeatable; modes by label, "
             "e.g. control.kind=pid).")] = None,
    csv: Annotated[str | None, typer.Option(
        "--csv", metavar="TABLE",
        help="Print one table as CSV: rates, quantiles or drivers (one table per call, so "
             "that any CSV reader reads it).")] = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print JSON {rates, quantiles, drivers}.")] = False,
):
    """Success rate and metric quantiles of a sweep, overall or per group, and
    the varied parameters ranked by how much they explain success.

    Every group is also split by the categorical parameters that vary in the
    file (control.kind, control.switching, ...): controllers are never pooled.
    Success rates carry a 95 % Wilson interval; 'success & infeasible' counts
    the successes that needed more thrust than metric.thrust_weight_limit × m g.
    The ranking: mutual information (bits, bias-corrected) between success and
    each parameter's groups (labels, grid values or equal-count bins) within each
    combination of the other categorical parameters (docs/results.md).
    Quantiles (5, 50, 95 %) and maximum are over finite values; success means
    not diverged and every channel settled into its band (metric.<ch>.band).
    """
    import quadsmc.results.ranking as result_ranking
    from quadsmc.results.analysis import Summary
    from quadsmc.results.analysis import summarize as summarize_result
    if csv is not None and as_json:
        raise UserError("--csv and --json: choose one")
    if csv is not None and csv not in Summary.TABLES:
        raise UserError(f"--csv {csv}: not a table of a summary; choose one of "
                        f"{', '.join(Summary.TABLES)}")
    summary = summarize_result(file, by, bins=bins, metrics=metric, where=where)
    rates, quants, ranking, meta = summary.rates, summary.quantiles, summary.drivers, summary.meta
    if csv is not None:
        typer.echo(summary.table(csv).to_csv(index=False), nl=False)
        return
    if as_json:
        typer.echo(json.dumps({"file": str(file), "by": by or [], **_completeness(meta),
                               "split": [k for k in _key_columns(rates) if k not in (by or [])],
                               "rates": _records(rates), "quantiles": _records(quants),
                               "drivers": [] if ranking is None else _records(ranking),
                               "drivers_method": result_ranking.RANK_METHOD}, indent=1))
        return
    what = ("a quadsmc.run result" if meta.get("kind") == "frame"
            else f"sweep '{meta.get('sweep', {}).get('name', '?')}'")
    typer.echo(f"{file}: {what}, {summary.n_samples} samples" + _incomplete_note(meta))
    for line in meta.get("unread", []):
        typer.echo(f"warning: {line}", err=True)
    if ranking is not None and len(ranking):
        _print_ranking(ranking)
    if not by:
        _print_summary(rates, quants)
        return
    keys = _key_columns(rates)
    typer.echo(f"groups: {' x '.join(keys)}; success [95 % Wilson interval]")
    _print_groups(rates, quants, keys)


def _completeness(meta: dict) -> dict:
    """What the rows of a sweep result prove (result_files.read_meta), for --json."""
    if "n_total" not in meta:
        return {}
    return {"complete": bool(meta.get("complete")), "n_done": meta.get("n_done"),
            "n_total": meta.get("n_total"), "missing": meta.get("missing", []),
            "unread": meta.get("unread", [])}


def _incomplete_note(meta: dict) -> str:
    """`` (INCOMPLETE: 1100 of 2000; missing samples 1100..1999)`` or nothing."""
    if meta.get("complete", True) or "n_total" not in meta:
        return ""
    missing = meta.get("missing", [])
    spans = ", ".join(f"{a}..{b - 1}" for a, b in missing[:3]) + (", ..." if len(missing) > 3 else "")
    return (f" (INCOMPLETE: {meta.get('n_done')} of {meta.get('n_total')}"
            + (f"; missing samples {spans}" if spans else "") + ")")


def _filter(df, where):
    """Rows whose column equals the value of each NAME=VALUE (results.where)."""
    from quadsmc.results.summary import where as where_rows
    return where_rows(df, where)


@command("plot")
@user_errors
def plot(
    file: ResultArg,
    x: Annotated[str | None, typer.Option(
        metavar="NAME", help="Parameter on the x axis (default: each varied one).")] = None,
    y: Annotated[str | None, typer.Option(
        metavar="NAME", help="Second parameter, with --x, for a success map over (x, y) (default: "
                             "the map over the two parameters that explain success best).")] = None,
    metric: Annotated[str | None, typer.Option(
        "--metric", "-m", metavar="NAME",
        help="Metric against x (default: rms_e_late of x's channel).")] = None,
    bins: Annotated[int, typer.Option(metavar="N", help="Bins per axis.", min=1)] = 10,
    svg: Annotated[bool, typer.Option("--svg", help="Write SVG as well as PNG.")] = False,
    where: Annotated[list[str] | None, typer.Option(
        "--where", "-w", metavar="NAME=VALUE",
        help="Only the samples whose column NAME equals VALUE (repeatable); the figure "
             "names get a suffix.")] = None,
    overwrite: Annotated[bool, typer.Option(
        help="Replace figures of an earlier plot of this file (only figures quadsmc wrote).")
    ] = False,
    quiet: QuietOpt = False,
):
    """Figures of a sweep, written beside the file (how to read them: docs/results.md).

    The varied parameters ranked by how much they explain success (mutual
    information, bits, between success and each parameter's groups: labels,
    grid values or equal-count bins, within each label of the other categorical
    parameters); a metric against a parameter (median, 5-95 % band, success rate
    with its 95 % Wilson interval); the success map over the two top-ranked
    parameters, or over --x and --y; histograms split by success. Every figure
    draws one line or panel per label of a categorical parameter that varies
    (control.kind, ...), never a pooled one; axes carry the file's units.
    """
    from quadsmc.figures.analysis import check_plot_columns
    from quadsmc.results.analysis import result_of
    df, meta, _ = result_of(file, "plot")
    check_plot_columns(df, meta, file, x, metric)
    df = _filter(df, where or [])
    target = Path(file)
    if where:
        tag = "-".join(w.replace("=", "_").replace("/", "_") for w in where)
        stem = target.name.removesuffix(".parquet")
        target = target.parent / f"{stem}-where-{tag}.parquet"
    from quadsmc.files.targets import OutputLock
    with OutputLock(file, option="plot"):    # its figures are written beside it
        written = _plots(df, meta, target, bins, svg, x, y, metric, overwrite=overwrite)
    for p in written if not quiet else ():
        typer.echo(str(p))


@command("report")
@user_errors
def report(
    file: ResultArg,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="PATH",
        help="HTML file to write (default: FILE's stem + '-report.html' beside it).")] = None,
    bins: Annotated[int, typer.Option(metavar="N", help="Bins per axis of the figures (grids by value).")] = 10,
    overwrite: Annotated[bool, typer.Option(
        help="Replace an existing page (only a report quadsmc wrote).")] = False,
    quiet: QuietOpt = False,
):
    """Write one self-contained HTML page of a sweep (figures embedded).

    The sweep definition and the command that reproduces it, the varied
    parameters ranked by how much they explain success, the success map over the
    two top-ranked ones, the tables per category (controller, ...) with 95 %
    Wilson intervals and infeasible successes, and the metric figures.
    """
    from quadsmc.figures.report import write_report
    page = write_report(file, out=out, bins=bins, overwrite=overwrite)
    if not quiet:
        typer.echo(str(page))
