"""The commands that run studies: ``amplitude``, ``gains``, ``run`` (any sweep file) and ``compare`` (the controllers side by side), on this machine or a Dask cluster."""

import enum
import json
import math
import os
from pathlib import Path
from typing import Annotated

import typer

import quadsmc.cli.base as base
from quadsmc.cli.analysis import _plots
from quadsmc.cli.base import (
    JsonOpt,
    LawOpt,
    ParamsOpt,
    PlotOpt,
    PlotsAliasOpt,
    QuietOpt,
    RunSetOpt,
    SetOpt,
    SvgOpt,
    _fmt,
    _plot_wanted,
    _warm,
    check_svg,
    command,
    fresh_path,
    interrupt_code,
    user_errors,
    with_params,
)
from quadsmc.cli.tables import _fmt_pct, _fmt_rate, _key_metrics, _print_summary, _records
from quadsmc.errors import UserError
from quadsmc.figures.analysis import default_metrics as _default_metrics

# ---------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------
NOpt = Annotated[int, typer.Option("--n", "-n", metavar="N",
                                   help="Number of samples (random draws), at least 1.", min=1)]


SeedOpt = Annotated[int, typer.Option(metavar="SEED",
                                      help="Seed of the sampling plan (same seed, same samples).")]


OutOpt = Annotated[str | None, typer.Option(   # text: a trailing / must be seen
    "--out", "-o", metavar="PATH",
    help="Parquet file to write (default: a fresh results/<study>-<time>.parquet).")]


ChunkOpt = Annotated[int, typer.Option(
    metavar="N", help="Samples per chunk: the unit of streaming, of resuming and of a Dask task.")]


ThreadsOpt = Annotated[int | None, typer.Option(
    metavar="N", help="Threads the kernels run on (default: every core).")]


ResumeOpt = Annotated[bool, typer.Option(
    help="Continue an interrupted sweep (same arguments) from its finished chunks.")]


OverwriteOpt = Annotated[bool, typer.Option(help="Replace an existing --out.")]


class BackendName(str, enum.Enum):  # noqa: UP042 - str(member) is its name for Typer
    """Where a sweep's chunks run."""

    local = "local"
    dask = "dask"


BackendOpt = Annotated[BackendName, typer.Option(
    metavar="{" + "|".join(b.value for b in BackendName) + "}", case_sensitive=False,
    help="local (this process) or dask (chunks as Dask tasks; needs pip install 'quadsmc[dask]').")]


SchedulerOpt = Annotated[str | None, typer.Option(
    metavar="ADDRESS",
    help="With --backend dask: address of a running scheduler, e.g. tcp://10.0.0.5:8786.")]


WorkersOpt = Annotated[int | None, typer.Option(
    metavar="N", help="With --backend dask and no --scheduler: worker processes of a LocalCluster "
                      "(default: one per core).")]


SingleFileOpt = Annotated[bool, typer.Option(
    "--single-file", help="With --backend dask: merge the parts into one Parquet file "
                          "instead of a dataset directory.")]


class Backend:
    """The --backend options of a sweep command, bundled."""

    def __init__(self, backend, scheduler, workers, single_file):
        backend = getattr(backend, "value", backend)
        if backend not in ("local", "dask"):
            raise UserError(f"--backend: must be local or dask; got {backend!r}")
        if backend == "local" and (scheduler or workers or single_file):
            raise UserError("--scheduler, --workers and --single-file go with --backend dask")
        self.backend, self.scheduler, self.workers = backend, scheduler, workers
        self.single_file = single_file or backend == "local"

    def executor(self, defn, threads):
        if self.backend == "local":
            return None
        from quadsmc.study.cluster import DaskExecutor
        return DaskExecutor(defn, scheduler=self.scheduler, workers=self.workers,
                            n_threads=threads or 1, started=base.command_started())


def _sweep_out(text: str | None, single: bool, name: str) -> Path | None:
    """--out of a sweep as a Path. A single-file result is a file: a name
    ending in / (a directory) is refused, not written as a file of that name."""
    if text is None:
        return None
    if single and text.endswith(("/", os.sep)):
        raise UserError(f"--out {text}: must name a Parquet file (a directory ends in /), e.g. "
                        f"--out {text}{name}.parquet; a dataset directory is --backend dask")
    return Path(text)


def _sweep_figures(defn, out: Path, fmt=("png",)) -> list[Path]:
    """Every figure ``_plots`` may draw for sweep ``defn`` written to ``out``
    (the success map's pair is chosen from the results: every pair counts)."""
    from quadsmc.results.ranking import declared_ties, group_name, metrics_name
    base = out.parent / out.name.removesuffix(".parquet")
    varied = list(dict.fromkeys(defn.varied_names))
    stems = [f"{base}-drivers", f"{base}-histograms"]
    stems += [f"{base}-{m}-vs-{p}" for p in varied for m in _default_metrics(p, None)]
    for group in declared_ties({"sweep": defn.to_dict()}):     # one figure per tied group
        ms = list(dict.fromkeys(m for p in group for m in _default_metrics(p, None)))
        stems.append(f"{base}-{metrics_name(ms)}-vs-{group_name(group)}")
    stems += [f"{base}-success-{a}-{b}" for a in varied for b in varied if a != b]
    return [Path(f"{st}.{f}") for st in stems for f in fmt]


def _run_study(defn, out, chunk_size, threads, quiet, plot, resume, overwrite,
               backend: Backend, report=None, as_json=False, figures=None, svg=False):
    """Run a sweep and print its summary: a table (or ``--json``), or what
    ``report(path, head)`` prints. ``head`` holds the run's fields.
    ``figures(out)``: the figure files a report will write (checked first)."""
    import quadsmc.results.files as result_files
    from quadsmc.console import is_tty
    from quadsmc.study.sweep import find_resumable, run_sweep
    single = backend.single_file
    out = _sweep_out(out, single, defn.name)
    executor = backend.executor(defn, threads)   # checks that Dask is installed
    if out is None:
        out = find_resumable(defn, single_file=single) if resume else None
        if resume and out is None:
            raise UserError(f"--resume: no interrupted '{defn.name}' sweep with these arguments "
                            "under results/; pass --out FILE")
        out = out or fresh_path(defn.name, ".parquet" if single else "")
    from quadsmc.figures.plots import check_figure_target
    check_svg(svg, plot)
    fmt = ("png", "svg") if svg else ("png",)
    for f in (_sweep_figures(defn, out, fmt) if plot else []) + (figures(out) if figures else []):
        check_figure_target(f)       # a figure quadsmc may not replace: before anything runs
    progress = is_tty(err=True) and not quiet
    # compile here, not in the timed run; a remote cluster's workers compile (or
    # load) on their own, a LocalCluster's load what this process compiled
    local_kernels = backend.backend == "local" or backend.scheduler is None
    try:
        res = run_sweep(defn, out, chunk_size=chunk_size, n_threads=threads, resume=resume,
                        overwrite=overwrite, progress=progress, executor=executor,
                        single_file=single,
                        on_start=(lambda paths: _warm(quiet, paths)) if local_kernels else None)
    except KeyboardInterrupt as exc:
        _resume_hint(exc, defn, Path(out), single)
        raise typer.Exit(interrupt_code(exc)) from None
    import quadsmc.results.summary as results
    rate = res.n_total / res.seconds if res.seconds > 0 and not resume else None
    head = {"study": defn.name, "file": str(res.path), "n_samples": res.n_total,
            "seconds": round(res.seconds, 3),
            "samples_per_s": None if rate is None else round(rate, 1)}
    if not (quiet or as_json):
        typer.echo(f"{defn.name}: {defn.n_total} samples in {res.seconds:.1f} s"
                   + (f" ({rate:,.0f} samples/s)" if rate is not None else "")
                   + f" -> {res.path}")
    from quadsmc.files.targets import OutputLock
    if report is not None:
        with OutputLock(res.path):          # what is written beside the result
            report(res.path, head)
        return
    rates, quants = results.summarize_file(res.path, _key_metrics())
    written = []
    if plot:
        df, meta = result_files.read_results(res.path)
        with OutputLock(res.path):
            written = _plots(df, meta, res.path, bins=10, svg=svg, x=None, y=None, metric=None)
    if as_json:
        typer.echo(json.dumps({**head, "rates": _records(rates), "quantiles": _records(quants),
                               "figures": [str(p) for p in written]}, indent=1))
    elif not quiet:
        _print_summary(rates, quants)
        if written:
            typer.echo(f"figures: {', '.join(str(p) for p in written)}")


def _resume_hint(exc: BaseException, defn, out: Path, single: bool) -> None:
    """How to continue an interrupted sweep: from the SweepResult the
    interrupt carries, else (an interrupt that came while the sweep was
    keeping its chunks) from the parts on disk."""
    from quadsmc.study.sweep import SweepResult, done_ranges, parts_dir
    r = exc.args[0] if exc.args and isinstance(exc.args[0], SweepResult) else None
    if r is not None and r.n_done == 0 and r.parts is None:
        typer.echo("interrupted before any chunk finished: nothing was written", err=True)
        return
    if r is not None:
        typer.echo(f"interrupted: {r.n_done} of {r.n_total} samples kept in {r.path} "
                   f"(finished chunks in {r.parts}); rerun with --resume --out {r.path}",
                   err=True)
        return
    parts = parts_dir(out) if single else out
    try:
        k = sum(b - a for a, b in done_ranges(parts)) if parts.is_dir() else 0
    except (OSError, ValueError):
        k = 0
    if k:
        typer.echo(f"interrupted: {k} of {defn.n_total} samples kept in {parts}; rerun with "
                   f"--resume --out {out}", err=True)
    else:
        typer.echo(f"interrupted before any sample was kept; nothing to --resume in {out}",
                   err=True)


@command("amplitude")
@user_errors
def amplitude(
    n: NOpt = 5000,
    max_: Annotated[float, typer.Option(
        "--max", metavar="X", help="Upper bound of every amplitude (rad/s for roll/pitch/yaw, m/s for alt). "
                      "Default 10: one channel alone holds up to about 13 (angles) or 9.5 (altitude), "
                      "but drawn together the axes couple and the rotors clip from about 6 on, "
                      "and at 10 about half of the samples hold.")] = 10.0,
    seed: SeedOpt = 0, set_: SetOpt = None, out: OutOpt = None, chunk_size: ChunkOpt = 1000,
    threads: ThreadsOpt = None, quiet: QuietOpt = False, plot: PlotOpt = False,
    plots: PlotsAliasOpt = None, as_json: JsonOpt = False, svg: SvgOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local,
    scheduler: SchedulerOpt = None, workers: WorkersOpt = None, single_file: SingleFileOpt = False,
    params_file: ParamsOpt = None, law: LawOpt = None,
):
    """The headline study: the four disturbance amplitudes, uniform on [0, --max].

    Each channel's amplitude is drawn independently; everything else is the
    paper scenario (or --set). Writes one Parquet row per sample (every
    parameter and metric) and prints the success rate and metric quantiles.
    """
    from quadsmc.scenario.specs import parse_assignments
    from quadsmc.study.builtin import amplitude as study
    if not (math.isfinite(max_) and max_ > 0):
        raise UserError(f"--max: must be a finite number > 0; got {max_}")
    assignments = with_params(params_file, set_)
    own: dict[str, float] = {}
    from quadsmc.laws.values import take_kind
    law, assignments = take_kind(law, assignments)
    if law:
        from quadsmc.laws import split_assignments
        assignments, own = split_assignments(law, assignments)
    base = {**parse_assignments(assignments), **own}
    _run_study(study(n=n, seed=seed, amax=max_, base=base, law=law or ""), out, chunk_size,
               threads, quiet,
               _plot_wanted(plot, plots), resume, overwrite,
               Backend(backend, scheduler, workers, single_file), as_json=as_json, svg=svg)


@command("gains")
@user_errors
def gains(
    n: NOpt = 2000, seed: SeedOpt = 0, set_: SetOpt = None, out: OutOpt = None,
    chunk_size: ChunkOpt = 1000, threads: ThreadsOpt = None, quiet: QuietOpt = False,
    plot: PlotOpt = False, plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
    svg: SvgOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local, scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None, single_file: SingleFileOpt = False,
):
    """A tuning study: the controller gains, sampled in documented ranges.

    beta in [0.5, 8], L in [0.3, 10], observer pole in [1, 20] 1/s (log-uniform),
    lambda0 in [2, 15], lambda1 in [2, 30] (uniform) and boundary layer in
    [0.005, 0.5] (log-uniform; it acts only with --set control.switching=sat or
    tanh), each drawn once per sample and used on all four channels.
    """
    from quadsmc.scenario.specs import parse_assignments
    from quadsmc.study.builtin import gains as study
    base = parse_assignments(set_ or [])
    _run_study(study(n=n, seed=seed, base=base), out, chunk_size, threads, quiet,
               _plot_wanted(plot, plots), resume, overwrite,
               Backend(backend, scheduler, workers, single_file), as_json=as_json, svg=svg)


@command("run")
@user_errors
def run(
    file: Annotated[str, typer.Argument(
        metavar="NAME|PATH", help="A shipped sweep ('quadsweep sweeps' lists them) or a sweep "
                                  "file (TOML; a path holds a / or ends in .toml).")],
    n: Annotated[int | None, typer.Option("--n", "-n", metavar="N",
                                             help="Replace the file's n.", min=1)] = None,
    seed: Annotated[int | None, typer.Option(metavar="SEED",
                                                help="Replace the file's seed.")] = None,
    set_: RunSetOpt = None, out: OutOpt = None, chunk_size: ChunkOpt = 1000,
    threads: ThreadsOpt = None, quiet: QuietOpt = False, plot: PlotOpt = False,
    plots: PlotsAliasOpt = None, as_json: JsonOpt = False, svg: SvgOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local,
    scheduler: SchedulerOpt = None, workers: WorkersOpt = None, single_file: SingleFileOpt = False,
    params_file: ParamsOpt = None, law: LawOpt = None,
):
    """Run a shipped sweep by name, or any sweep defined in a TOML file.

    The file has name, n and seed, a [base] table of NAME = VALUE overrides and a
    [vary] table giving each varied parameter a distribution: grid, uniform,
    normal, loguniform, or a sampling plan lhs, sobol or halton (scipy.stats.qmc).
    'quadsweep init NAME' copies a shipped file; 'quadsweep schema' prints the
    files' JSON Schema. Example: quadsweep run amplitude --n 100
    """
    from quadsmc.study.definition import SweepDef
    defn = SweepDef.load(file, n=n, seed=seed, overrides=with_params(params_file, set_), law=law)
    _run_study(defn, out, chunk_size, threads, quiet, _plot_wanted(plot, plots), resume,
               overwrite, Backend(backend, scheduler, workers, single_file), as_json=as_json,
               svg=svg)


@command("compare")
@user_errors
def compare(
    n: Annotated[int, typer.Option("--n", "-n", metavar="N", help="Scenarios per controller.",
                                   min=1)] = 500,
    max_: Annotated[float, typer.Option(
        "--max", metavar="X", help="Upper bound of the disturbance amplitude, the same on all four channels "
                      "(rad/s, m/s). Default 6: the DO-based law holds over most of it.")] = 6.0,
    controllers: Annotated[str, typer.Option(
        metavar="LAW,LAW", help="Comma-separated laws to compare: built-in kinds ('quadsweep "
                                "params control.kind') and laws of your own (a name, "
                                "PATH.py:NAME or MODULE:NAME: docs/laws.md).")]
        = ",".join(("do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid")),
    seed: SeedOpt = 0, set_: SetOpt = None, out: OutOpt = None, chunk_size: ChunkOpt = 1000,
    threads: ThreadsOpt = None, quiet: QuietOpt = False,
    plot: PlotOpt = False, plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
    svg: SvgOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local,
    scheduler: SchedulerOpt = None, workers: WorkersOpt = None, single_file: SingleFileOpt = False,
    params_file: ParamsOpt = None,
):
    """The same sampled scenarios under each controller, side by side.

    Samples one disturbance amplitude per scenario (all channels), uniform on
    [0, --max], and runs every scenario under each controller with the same
    seed. Writes one Parquet (with a 'controller' column) and, beside it, the
    comparison table as CSV (success rate, median and 95th-percentile late RMS
    errors, chattering index and control effort per controller, also printed)
    and, with --plot, the figures: success rate against amplitude, error
    distributions.
    """
    check_svg(svg, _plot_wanted(plot, plots))
    import quadsmc.results.compare as result_compare
    import quadsmc.results.files as result_files
    from quadsmc.core import layout as L
    from quadsmc.scenario.specs import parse_assignments
    from quadsmc.study.builtin import compare as study
    if not (math.isfinite(max_) and max_ > 0):
        raise UserError(f"--max: must be a finite number > 0; got {max_}")
    kinds = tuple(k.strip() for k in controllers.split(",") if k.strip())
    if not kinds or len(set(kinds)) != len(kinds):
        raise UserError("--controllers: name each controller once")
    assignments, own = with_params(params_file, set_), {}
    from quadsmc.laws import REGISTRY, LawError, resolve, split_assignments
    from quadsmc.laws.load import known_laws_hint
    for k in kinds:
        if k in L.CONTROLLERS:
            continue
        try:        # a user law: found and checked before anything runs
            lw = resolve(k)
        except LawError as e:
            if ":" in k or k in REGISTRY:     # there, but broken: its own reason
                raise UserError(f"--controllers: {e}") from None
            raise UserError(f"--controllers: unknown controller {k!r}; {known_laws_hint()}") \
                from None
        assignments, mine = split_assignments(lw, assignments)
        own.update(mine)
    if len({resolve(k).name for k in kinds}) != len(kinds):
        raise UserError("--controllers: name each controller once")
    base = {**parse_assignments(assignments), **own}
    plot = _plot_wanted(plot, plots)

    seen: dict[str, tuple] = {}

    def report(path, head):
        df, _ = result_files.read_results(path)
        table = result_compare.compare_table(df)
        p = Path(path)
        stem = p.name.removesuffix(".parquet")
        csv_path, fingerprint = seen.get(str(p)) or _compare_csv(p)
        _write_compare_csv(csv_path, fingerprint, table)
        written = []
        if plot:
            from quadsmc.figures.plots import compare_figures
            written = compare_figures(df, "dist.roll.amplitude", p.parent / stem,
                                      fmt=("png", "svg") if svg else ("png",))
        if as_json:
            typer.echo(json.dumps({**head, "controllers": _records(table), "table": str(csv_path),
                                   "figures": [str(w) for w in written]}, indent=1))
            return
        if quiet:
            return
        _print_compare(table)
        typer.echo(f"table: {csv_path}")
        if written:
            typer.echo(f"figures: {', '.join(str(w) for w in written)}")

    if out is not None:
        seen[str(Path(out))] = _compare_csv(Path(out))     # before anything runs

    def figures(result: Path) -> list[Path]:
        base = result.parent / result.name.removesuffix(".parquet")
        return [Path(f"{base}-{k}-by-controller.{f}") for k in ("success", "errors")
                for f in (("png", "svg") if svg else ("png",))] if plot else []
    _run_study(study(n=n, seed=seed, amax=max_, controllers=kinds, base=base), out, chunk_size,
               threads, quiet, False, resume, overwrite,
               Backend(backend, scheduler, workers, single_file), report=report, as_json=as_json,
               figures=figures)


def _compare_csv(result: Path) -> tuple[Path, tuple | None]:
    """The comparison table's path beside ``result`` and, if a file is there,
    its fingerprint (inode, mtime, size). A CSV carries no write token, so an
    existing one is quadsmc's only if it is, byte for byte, the table quadsmc
    makes of the result beside it (nothing is lost by replacing it);
    anything else is refused."""
    from quadsmc.results.compare import compare_table
    from quadsmc.results.files import read_results
    p = Path(result)
    csv_path = p.parent / f"{p.name.removesuffix('.parquet')}-compare.csv"
    if not os.path.lexists(csv_path):
        return csv_path, None
    st = os.lstat(csv_path)
    ours = False
    if os.path.isfile(csv_path) and not os.path.islink(csv_path) and os.path.lexists(p):
        try:
            ours = csv_path.read_bytes() == \
                compare_table(read_results(p)[0]).to_csv(index=False).encode()
        except (OSError, UserError, KeyError, ValueError):
            ours = False
    if not ours:
        raise UserError(f"{csv_path}: exists and is not the comparison table quadsmc made of "
                        f"{p}; refusing to replace it (move it away)")
    return csv_path, (st.st_ino, st.st_mtime_ns, st.st_size)


def _write_compare_csv(csv_path: Path, seen: tuple | None, table) -> None:
    """Write the table where :func:`_compare_csv` allowed it, if the file there
    is still the one it saw."""
    from quadsmc.files.owned import write_bytes

    def unchanged(p):                  # the file _compare_csv allowed, as it saw it
        st = os.lstat(p)
        return None if seen is not None and (st.st_ino, st.st_mtime_ns, st.st_size) == seen \
            else "it is not the table quadsmc checked before the study ran"
    write_bytes(csv_path, table.to_csv(index=False).encode(), may_replace=unchanged)


#: The columns of compare's printed table: (column of result_compare.compare_table,
#: header, unit); the JSON (--json) and the CSV carry every column at full precision.
COMPARE_PRINTED = (("n", "n", ""), ("success_rate", "success [95 % CI]", ""),
                   ("diverged_rate", "diverged", ""),
                   ("rms_e_angles_p50", "RMS e angles p50", "[rad]"), ("rms_e_angles_p95", "p95", "[rad]"),
                   ("rms_e_alt_p50", "RMS e alt p50", "[m]"), ("rms_e_alt_p95", "p95", "[m]"),
                   ("tv_u_torques_p50", "chatter U2-4 p50", "[N·m/s]"),
                   ("rms_u_torques_p50", "effort U2-4 p50", "[N·m]"),
                   ("rms_u_alt_p50", "effort U1 p50", "[N]"))


def _print_compare(table):
    from quadsmc.console import table as print_table
    typer.echo("per controller (quantiles over the samples that did not diverge):")

    def cell(col, r):
        if col == "success_rate":
            return _fmt_rate(r["success_rate"], r["success_ci_lo"], r["success_ci_hi"])
        v = r[col]
        return f"{v:d}" if col == "n" else _fmt_pct(v) if col.endswith("_rate") else _fmt(v)
    print_table(["controller", *(h for _, h, _ in COMPARE_PRINTED)],
                [[r["controller"], *(cell(c, r) for c, _, _ in COMPARE_PRINTED)]
                 for r in table.to_dict(orient="records")],
                units=["", *(u for _, _, u in COMPARE_PRINTED)])
    if not table["success_infeasible_rate"].isna().all():
        typer.echo("success & infeasible (succeeded only with more thrust than "
                   "metric.thrust_weight_limit × m g): " + ", ".join(
                       f"{r.controller} {_fmt_pct(r.success_infeasible_rate)}"
                       for r in table.itertuples()))
