"""``quadsweep``: the command-line face of quadsmc. Thin: parse, call, print.

Bad input (a parameter that breaks its rule, an unknown name, a path that
cannot be written, a file that is not ours) prints one line on stderr and
exits with code 2; nothing is left half-written. Click's own usage errors and
any warning are one line too (docs/data-safety.md). The conventions every
command keeps (exit codes, -q, --json, --plot, metavars) are in docs/cli.md.
"""
from __future__ import annotations

import contextlib
import enum
import errno
import functools
import json
import math
import os
import shutil
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperArgument, TyperGroup

import quadsmc.results.columns as result_columns
import quadsmc.results.compare as result_compare
import quadsmc.results.files as result_files
import quadsmc.results.ranking as result_ranking

try:  # Typer >= 0.2x carries its own copy of Click; its exceptions are the ones raised
    from typer._click import echo as _echo
    from typer._click import exceptions as _cx
    from typer._click.globals import get_current_context as _context
except ImportError:  # pragma: no cover - older Typer on the real Click
    from click import echo as _echo
    from click import exceptions as _cx
    from click import get_current_context as _context

from quadsmc.errors import QuadsmcError, UserError

#: Exit codes, the same for every command (docs/cli.md).
EXIT_OK, EXIT_BUG, EXIT_USAGE, EXIT_SIGINT, EXIT_SIGTERM = 0, 1, 2, 130, 143


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _tolerant_streams() -> None:
    """stdout and stderr never fail on a character their encoding lacks (a
    path or a unit under LC_ALL=C, PYTHONIOENCODING=ascii): it is written as
    a backslash escape instead of raising UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        # not a TextIOWrapper (AttributeError, ValueError): leave it
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.reconfigure(errors="backslashreplace")


#: the warnings a command raised, said as one line each when it ends, unless it
#: ends in a refusal: then its one ``error:`` line is all it says
_HELD_WARNINGS: list[str] = []


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """Any warning as one line on stderr, once the command ends."""
    _HELD_WARNINGS.append(f"warning: {_one_line(message)}")


def _flush_warnings() -> None:
    for w in _HELD_WARNINGS:
        sys.stderr.write(w + "\n")
    _HELD_WARNINGS.clear()


def _refusal(line: str) -> None:
    """A refusal's one line on stderr; the command's held warnings are dropped."""
    _HELD_WARNINGS.clear()
    typer.echo(line, err=True)


#: ``time.monotonic()`` when the running command started: a time limit the
#: user is promised (SCHEDULER_TIMEOUT) counts from here. The console script
#: sets it to its process's start, so that the imports before ``main`` count too
_command_started: float | None = None
_console_started: float | None = None


def _process_started() -> float:
    """This process's start on the ``time.monotonic()`` clock (Linux's
    /proc/self/stat and CLOCK_BOOTTIME, both counted from boot); now elsewhere."""
    now = time.monotonic()
    try:
        with open("/proc/self/stat") as f:
            ticks = int(f.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - age if 0 <= age < 3600 else now


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt, so
    that the same clean-up runs; exit code 143."""


def _on_sigterm(signum, frame):
    raise Terminated()


class _FirstSigint:
    """SIGINT while a command runs: the first raises KeyboardInterrupt, as
    Python's own handler does; later ones are ignored, so that a second or
    third Ctrl-C cannot cut short the clean-up (keeping finished chunks) or
    the line saying how to --resume. SIGTERM still ends a stuck clean-up."""

    def __init__(self):
        self.count = 0

    def __call__(self, signum, frame):
        self.count += 1
        if self.count == 1:
            raise KeyboardInterrupt()


def interrupt_code(exc: BaseException) -> int:
    """143 for SIGTERM (ours, a sweep's or a tuning's), 130 for Ctrl-C."""
    from quadsmc.study.sweep import SweepInterrupted
    from quadsmc.tuning.search import TuneInterrupted
    if isinstance(exc, (Terminated, SweepInterrupted, TuneInterrupted)):
        return EXIT_SIGTERM
    return EXIT_SIGINT


class WordArgument(TyperArgument):
    """A positional argument shown by a word, as Click shows them: ``FILE``
    (``[FILE]`` when optional) in the usage line and the argument list, not
    Typer's ``{file}`` and ``<path>``."""

    def _word(self) -> str:
        return self.metavar or self.name.upper()

    def display_type_rich(self, ctx):
        return None

    def _rich_display_name(self) -> str:
        return self._word() + ("..." if self.nargs != 1 else "")

    def _usage_display_name(self) -> str:
        w = self._word() if self.required else f"[{self._word()}]"
        return w + ("..." if self.nargs != 1 else "")


class OneLineGroup(TyperGroup):
    """The command group: Click's usage errors (a bad option value, an unknown
    option, a missing argument) become one line, ``error: ...``, exit code 2;
    warnings become one line each; Ctrl-C exits 130 and SIGTERM 143.
    Positional arguments are shown as words (:class:`WordArgument`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for cmd in self.commands.values():
            for p in cmd.params:
                if type(p) is TyperArgument:
                    p.__class__ = WordArgument

    def invoke(self, ctx):
        # Ctrl-C or SIGTERM that a command did not handle itself: the exit code
        # says which (Typer would call both 130, silently)
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:
            _echo("interrupted", err=True)
            raise typer.Exit(interrupt_code(exc)) from None

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        global _command_started, _console_started
        _command_started = _console_started if _console_started is not None else time.monotonic()
        _console_started = None     # one command per console start
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        _tolerant_streams()
        import numpy as np
        try:
            old_term = signal.signal(signal.SIGTERM, _on_sigterm)
            old_int = signal.signal(signal.SIGINT, _FirstSigint())
        except ValueError:  # pragma: no cover - not the main thread
            old_term = old_int = None
        try:
            self._main(args, prog_name, complete_var, np, **extra)
        finally:      # in-process callers (tests, notebooks) get their handler back
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
                signal.signal(signal.SIGINT, old_int)

    def _main(self, args, prog_name, complete_var, np, **extra):
        # floating-point overflow in checks of absurd input is refused by a rule,
        # not announced by NumPy: it would be a second line
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.showwarning = _warning_line
            _HELD_WARNINGS.clear()
            try:
                rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
            except _cx.NoArgsIsHelpError as exc:
                _echo(exc.ctx.get_help())
                sys.exit(EXIT_OK)
            except _cx.UsageError as exc:
                cmd = exc.ctx.command_path if exc.ctx is not None else "quadsweep"
                # Typer converts values with pydantic, whose messages start "Value error, "
                msg = _one_line(exc.format_message()).replace("Value error, ", "")
                _HELD_WARNINGS.clear()
                _echo(f"error: {msg} (see '{cmd} --help')", err=True)
                sys.exit(EXIT_USAGE)
            except _cx.ClickException as exc:
                _HELD_WARNINGS.clear()
                _echo(f"error: {_one_line(exc.format_message())}", err=True)
                sys.exit(exc.exit_code)
            except typer.Abort as exc:
                # Click turns Ctrl-C (and our SIGTERM) into Abort; the cause says which
                cause = exc.__cause__ or exc.__context__
                if isinstance(cause, KeyboardInterrupt):
                    _echo("interrupted", err=True)
                    sys.exit(interrupt_code(cause))
                _echo("aborted", err=True)
                sys.exit(EXIT_BUG)
            finally:
                _flush_warnings()
        sys.exit(rv if isinstance(rv, int) else EXIT_OK)


EXIT_CODES_HELP = ("Exit codes: 0 done; 1 internal error (a bug: the traceback is printed); "
                   "2 usage or input error (one line on stderr, nothing written); "
                   "130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM (finished sweep "
                   "chunks are kept for --resume).")

app = typer.Typer(
    name="quadsweep",
    help=("Monte-Carlo robustness studies of a quadrotor's disturbance-observer-based "
          "nonsingular terminal sliding-mode controller (Ahmed & Chen 2018). "
          "Every scenario value is a named parameter: 'quadsweep params' lists them, "
          "'--set NAME=VALUE' changes one. Units are SI (rad, m, s, N)."),
    epilog=(EXIT_CODES_HELP + "\n\n\b\nExample:\n  quadsweep warmup\n"
            "  quadsweep amplitude --n 1000 --plot\n\n"
            "Shell completion: quadsweep --install-completion (or --show-completion)."),
    no_args_is_help=True,
    add_completion=True,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
    cls=OneLineGroup,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool):
    if value:
        from quadsmc._version import __version__
        typer.echo(f"quadsweep (quadsmc) {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="Print the version and exit.")] = False):
    """Monte-Carlo robustness studies of a quadrotor's disturbance-observer-based
    nonsingular terminal sliding-mode controller (Ahmed & Chen 2018)."""


# ---------------------------------------------------------------------------
# examples shown at the end of each command's --help (docs/cli.md has them too)
# ---------------------------------------------------------------------------
EXAMPLES = {
    "params": "quadsweep params gain.roll",
    "simulate": "quadsweep simulate --set dist.roll.amplitude=2 --plot --out paper-run",
    "amplitude": "quadsweep amplitude --n 1000 --max 8 --plot",
    "gains": "quadsweep gains --n 500 --set control.switching=tanh --json",
    "run": "quadsweep run frequency_mismatch --n 100 --set sim.horizon=10",
    "compare": "quadsweep compare --n 100 --controllers do_ntsmc,pid --plot",
    "summarize": "quadsweep summarize results/amplitude.parquet --by dist.yaw.amplitude --bins 5",
    "plot": "quadsweep plot results/amplitude.parquet --x dist.roll.amplitude --svg",
    "tune": "quadsweep tune sweeps/tune.toml --trials 50",
    "warmup": "NUMBA_CACHE_DIR=/shared/numba quadsweep warmup amplitude compare",
    "sweeps": "quadsweep sweeps",
    "init": "quadsweep init amplitude my.toml",
    "schema": "quadsweep schema > sweep.schema.json",
    "report": "quadsweep report results/amplitude.parquet",
}


def command(name: str, **kw):
    """``app.command`` with the command's example as its help epilog."""
    return app.command(name, epilog=f"\b\nExample:\n  {EXAMPLES[name]}", **kw)


# ---------------------------------------------------------------------------
# options shared by several commands: one definition, one spelling, one metavar
# ---------------------------------------------------------------------------
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", "-s", metavar="NAME=VALUE",
    help="Override one parameter of the paper scenario (repeatable); NAME may use * for "
         "the channel, e.g. gain.*.L=3. Modes take labels: control.switching=tanh.")]
RunSetOpt = Annotated[list[str] | None, typer.Option(
    "--set", "-s", metavar="NAME=VALUE",
    help="Override one parameter of the file's [base] (repeatable; the base is the paper "
         "scenario plus the file's [base] entries, --params, then --set). A varied "
         "parameter cannot be set. NAME may use * for the channel, e.g. gain.*.L=3.")]

ParamsOpt = Annotated[Path | None, typer.Option(
    "--params", metavar="FILE",
    help="A parameter file of NAME = VALUE lines (e.g. the best.toml of 'quadsweep tune'), "
         "applied before --set, which still overrides it.")]

ResultArg = Annotated[Path, typer.Argument(
    metavar="FILE", help="A quadsmc sweep result (Parquet file or parts directory).")]

QuietOpt = Annotated[bool, typer.Option(
    "--quiet", "-q", help="Print errors only: no notice, progress, table or file list "
                          "(what --json asks for is still printed).")]
JsonOpt = Annotated[bool, typer.Option(
    "--json", help="Print the summary as JSON on stdout (the table's fields, full "
                   "precision) instead of the table.")]

#: One spelling and one default for every command that draws: off. Drawing reads
#: the whole result into memory (every row of a sweep), imports matplotlib and
#: writes files nobody asked for in a script or on a cluster; 'quadsweep plot
#: FILE' draws any result later. The old spelling --plots/--no-plots is a hidden alias.
PlotOpt = Annotated[bool, typer.Option(
    "--plot/--no-plot", help="Also write the figures beside the result (off by default, "
                             "on every command that draws).")]
PlotsAliasOpt = Annotated[bool | None, typer.Option(
    "--plots/--no-plots", hidden=True, help="Old spelling of --plot/--no-plot.")]


def _plot_wanted(plot: bool, alias: bool | None) -> bool:
    return plot if alias is None else alias


def with_params(params_file: Path | None, set_: list[str] | None) -> list[str]:
    """--params FILE then --set, as one list of NAME=VALUE (a later entry wins)."""
    from quadsmc.scenario.paramfile import with_params_file
    return with_params_file(params_file, set_)


def _not_text(value: str) -> bool:
    """A value holding bytes the locale could not decode (surrogate escapes)."""
    try:
        value.encode("utf-8")
        return False
    except UnicodeEncodeError:
        return True


def check_text_arguments(kwargs) -> None:
    """Refuse a path or name argument that is not text in this locale: under
    LC_ALL=C without UTF-8 mode a non-ASCII name arrives as surrogate escapes,
    which Parquet, SQLite and the figures cannot name a file by. One line
    naming the option and the bytes given, before anything runs."""
    try:
        params = {p.name: p for p in _context().command.params}
    except RuntimeError:        # called outside a command
        params = {}
    for name, value in kwargs.items():
        if isinstance(value, (str, Path)) and _not_text(str(value)):
            p = params.get(name)
            if p is None:
                label = name
            elif getattr(p, "param_type_name", "") == "option":
                label = p.opts[0]
            else:
                label = p.metavar or p.name.upper()
            given = os.fsencode(str(value)).decode("ascii", "backslashreplace")
            raise UserError(f"{label} {given}: not valid text in this locale's encoding "
                            f"({sys.getfilesystemencoding()}); quadsmc names files in UTF-8: "
                            "run under a UTF-8 locale (e.g. LC_ALL=C.UTF-8) or with PYTHONUTF8=1")


def user_errors(func):
    """Turn a QuadsmcError, or an OSError from the disk (full, a file-size
    limit, ...), into one line on stderr and exit code 2."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            check_text_arguments(kwargs)
            return func(*args, **kwargs)
        except QuadsmcError as exc:
            _refusal(f"error: {_one_line(exc)}")
            raise typer.Exit(2) from None
        except OSError as exc:
            if exc.errno == errno.EPIPE:
                raise            # a closed pipe (| head): Click exits quietly
            from quadsmc.errors import disk_reason
            where = f"{exc.filename}: " if exc.filename else ""
            _refusal(f"error: {where}{_one_line(disk_reason(exc))}")
            raise typer.Exit(2) from None
        except MemoryError as exc:
            # numpy, pandas or Arrow could not allocate (ulimit -v, a small machine)
            what = _one_line(exc)[:160] or "an allocation failed"
            _refusal(f"error: out of memory: this run needs more memory than the process may "
                       f"use ({what}); make it smaller (fewer samples or points, a larger "
                       "--every) or raise the limit")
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


def _fmt(x: float, unit: str = "") -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    return f"{x:.3g}" + (f" {unit}" if unit else "")


# ---------------------------------------------------------------------------
@command("params")
@user_errors
def params(
    pattern: Annotated[str | None, typer.Argument(
        help="Show only names containing this text (e.g. 'gain.roll' or 'dist').")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for machines.")] = False,
):
    """List every parameter: dotted name, default, unit and rule.

    Any of them can be set with --set NAME=VALUE and varied in a sweep file.
    """
    from quadsmc.scenario.params import SPECS
    rows = [s for s in SPECS.values() if pattern is None or pattern in s.name]
    if pattern is not None and not rows:
        raise UserError(f"no parameter name contains {pattern!r}")
    if as_json:
        typer.echo(json.dumps([
            {"name": s.name, "default": s.default_text, "unit": s.unit, "rule": s.rule,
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
    plot: PlotOpt = False, plots: PlotsAliasOpt = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out directory.")] = False,
    params_file: ParamsOpt = None, quiet: QuietOpt = False, as_json: JsonOpt = False,
):
    """Run one scenario (the paper's unless --set changes it) and write its trajectory.

    Writes OUT/trajectory.parquet (long format: t, the twelve states, U1..U4,
    d_<ch>, dhat_<ch>, s_<ch>), with --plot the paper's figures 4-15 and
    overview.png, and prints a per-channel summary.
    """
    import numpy as np

    import quadsmc.files.owned as owned
    import quadsmc.files.targets as outputs
    import quadsmc.limits as budget
    from quadsmc.core import layout as L
    from quadsmc.engine.runner import option_paths
    from quadsmc.engine.runner import simulate as run_one
    from quadsmc.scenario.params import Scenario

    budget.whole_number("--every", every, 1, budget.MAX_STEPS)
    scenario = Scenario.from_assignments(with_params(params_file, set_))
    budget.check_run(scenario.row[None, :], [0], every,   # the trace, at its peak, fits
                     copies=budget.TRACE_COPIES)
    plot = _plot_wanted(plot, plots)
    out = out if out is not None else fresh_path("simulate")
    outputs.check_target(out, overwrite=overwrite)
    _warm(quiet, lambda: option_paths(scenario.row[None, :]))  # input checked: compile now
    with outputs.OutputLock(out) as lock:
        outputs.check_target(out, overwrite=overwrite)   # again, under the lock
        traj = run_one(scenario, every=every)
        budget.check_metrics(scenario.row[None, :], np.array([[traj.metrics[m]
                                                                for m in L.METRIC_NAMES]]))
        tmp = outputs.temp_dir(out, lock)
        try:
            meta = result_files.provenance(kind="trajectory", overrides=scenario.overrides,
                                      every=every, dt=scenario["sim.dt"],
                                      horizon=scenario["sim.horizon"], metrics=traj.metrics)
            try:
                result_files.write_parquet(traj.frame, tmp / "trajectory.parquet", meta)
            except OSError as exc:           # Arrow's error names no file: say which
                from quadsmc.errors import disk_reason
                raise UserError(f"--out {out}: cannot write the trajectory "
                                f"({disk_reason(exc)})") from None
            if plot:
                traj.draw_figures(tmp)     # the figures Trajectory.plot draws
            # the manifest: what quadsmc wrote here, so that --overwrite may replace it
            owned.write_manifest(tmp, {"kind": "trajectory", "meta": meta},
                                 files={n: owned.file_entry(tmp / n) for n in sorted(os.listdir(tmp))})
            outputs.check_target(out, overwrite=overwrite)   # nothing of a user's appeared
            outputs.install_dir(tmp, out, lock)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
            lock.register(tmp, False)

    _print_trajectory(traj, out, quiet, as_json)


#: The per-channel columns of simulate's summary: (metric stem, header); the
#: unit of each comes from the metric's own (result_columns.unit_of).
SIMULATE_COLUMNS = (("final_abs_e", "final |e|"), ("settle_time", "settling"),
                    ("max_abs_u", "max |u|"), ("rms_dtilde_late", "RMS d-dhat (2nd half)"))


def _print_trajectory(traj, out, quiet, as_json):
    from quadsmc.console import table
    from quadsmc.core import layout as L
    m = traj.metrics
    diverged = bool(traj.status.value)
    if as_json:
        chans = [{"channel": ch, **{k: _clean(m[f"{k}_{ch}"]) for k, _ in SIMULATE_COLUMNS},
                  "units": {k: result_columns.unit_of(f"{k}_{ch}") for k, _ in SIMULATE_COLUMNS}}
                 for ch in L.CHANNELS]
        typer.echo(json.dumps({"status": traj.status.name.lower(), "message": traj.status.message,
                               "t_diverged": _clean(m["t_diverged"]) if diverged else None,
                               "out": str(out), "channels": chans}, indent=1))
        return
    if quiet:
        return
    typer.echo(f"status: {traj.status.message}"
               + (f" at t = {m['t_diverged']:.3f} s" if diverged else ""))
    table(["channel", *(h for _, h in SIMULATE_COLUMNS)],
          [[ch, *(_fmt(m[f"{k}_{ch}"], result_columns.unit_of(f"{k}_{ch}")) for k, _ in SIMULATE_COLUMNS)]
           for ch in L.CHANNELS])
    typer.echo(f"settling = time after which |e| stays below metric.<ch>.band; wrote {out}/")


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
                            n_threads=threads or 1, started=_command_started)


def _sweep_out(text: str | None, single: bool, name: str) -> Path | None:
    """--out of a sweep as a Path. A single-file result is a file: a name
    ending in / (a directory) is refused, not written as a file of that name."""
    if text is None:
        return None
    if single and text.endswith(("/", os.sep)):
        raise UserError(f"--out {text}: must name a Parquet file (a directory ends in /), e.g. "
                        f"--out {text}{name}.parquet; a dataset directory is --backend dask")
    return Path(text)


def _warm(quiet: bool, paths=None):
    """Compile or load the kernels now, with the notice on stderr if a compile
    is coming (quadsmc/engine/warmup.py), so that what follows is timed without it.
    ``paths``: the option-path mask of what will run, or a function giving it
    (default: the paper scenario's)."""
    from quadsmc.console import notice
    from quadsmc.engine.warmup import warm
    return warm(notice(quiet), paths=paths)


def _sweep_figures(defn, out: Path) -> list[Path]:
    """Every figure ``_plots`` may draw for sweep ``defn`` written to ``out``
    (the success map's pair is chosen from the results: every pair counts)."""
    base = out.parent / out.name.removesuffix(".parquet")
    varied = list(dict.fromkeys(defn.varied_names))
    stems = [f"{base}-drivers", f"{base}-histograms"]
    stems += [f"{base}-{m}-vs-{p}" for p in varied for m in _default_metrics(p, None)]
    stems += [f"{base}-success-{a}-{b}" for a in varied for b in varied if a != b]
    return [Path(f"{st}.png") for st in stems]


def _run_study(defn, out, chunk_size, threads, quiet, plot, resume, overwrite,
               backend: Backend, report=None, as_json=False, figures=None):
    """Run a sweep and print its summary: a table (or ``--json``), or what
    ``report(path, head)`` prints. ``head`` holds the run's fields.
    ``figures(out)``: the figure files a report will write (checked first)."""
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
    for f in (_sweep_figures(defn, out) if plot else []) + (figures(out) if figures else []):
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
            written = _plots(df, meta, res.path, bins=10, svg=False, x=None, y=None, metric=None)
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


def _default_metrics(p: str, metric) -> list[str]:
    """The metric(s) drawn against parameter ``p``: --metric, else the late
    RMS error of p's channel (of every channel for a parameter of none)."""
    from quadsmc.core import layout as L
    if metric:
        return [metric]
    ch = next((c for c in L.CHANNELS if f".{c}." in p or p.endswith("." + c)), None)
    return [f"rms_e_late_{ch}"] if ch else [f"rms_e_late_{c}" for c in L.CHANNELS]


def _plot_columns(df, meta, file, x, metric) -> None:
    """The columns the figures of ``file`` need, all there (before any is drawn)."""
    from quadsmc.results.summary import require_columns, varied_columns
    require_columns(df.columns, file, ["success"], "every figure needs it")
    xs = [x] if x else varied_columns(df, meta)
    if not metric:
        require_columns(df.columns, file, [m for p in xs for m in _default_metrics(p, None)],
                        "the metrics drawn against each parameter by default; name one with "
                        "--metric")


def _plots(df, meta, path, bins, svg, x, y, metric):
    """:func:`_draw_plots` into a temporary directory, then every figure put
    beside ``path`` once all of their targets are checked (a refusal writes
    nothing). Runs under the result's output lock."""
    from quadsmc.files.targets import publish, temp_dir
    path = Path(path)
    tmp = temp_dir(path)
    try:
        drawn = _draw_plots(df, meta, tmp / path.name, bins, svg, x, y, metric)
        return publish(drawn, path.parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        from quadsmc.files.owned import current_register
        reg = current_register.get()
        if reg is not None:
            reg(tmp, False)


def _draw_plots(df, meta, path, bins, svg, x, y, metric):
    """The robustness figures of a sweep (logic in plots.py and results.py):
    the ranking of the drivers of failure, each varied parameter against its
    metric, the success map over --x/--y or the two top-ranked parameters,
    histograms; all split by the categorical parameters that vary."""
    from quadsmc.core import layout as L
    from quadsmc.figures.plots import histograms, metric_vs_param, ranking_figure, success_map
    from quadsmc.limits import MAX_BINS, whole_number
    from quadsmc.results.ranking import boundary_pair, rank_drivers
    from quadsmc.results.summary import is_numeric, varied_columns
    for option, value in (("--x", x), ("--y", y), ("--metric", metric)):
        if value is not None and not value.strip():   # an empty name is not "the default"
            raise UserError(f"{option}: must name a column of this result; got {value!r}")
    if x is not None and x == y:
        raise UserError(f"--y {y}: must differ from --x (the map's two axes); got --x {x} "
                        "twice")
    varied = varied_columns(df, meta)
    xs = [x] if x else varied
    if not xs:
        raise UserError("plot: the file names no varied parameter; pass --x PARAM")
    whole_number("--bins", bins, 1, MAX_BINS)
    for p in xs + ([y] if y else []):
        if p not in df.columns:
            raise UserError(f"--x/--y {p}: not a column of this result")
    if y and not x:
        raise UserError("--y: goes with --x (the map's other axis)")
    if metric and metric not in df.columns:
        raise UserError(f"--metric {metric}: not a column of this result")
    if metric and not is_numeric(df[metric]):
        raise UserError(f"--metric {metric}: holds labels, not numbers")
    fmt = ("png", "svg") if svg else ("png",)
    path = Path(path)
    stem = path.name.removesuffix(".parquet")
    base = path.parent / stem
    written = []
    ranking = rank_drivers(df, varied, bins=max(bins, 2)) if varied else None
    if ranking is not None and len(ranking):
        written += ranking_figure(ranking, Path(f"{base}-drivers"), fmt)
    for p in xs:
        for m in _default_metrics(p, metric):
            written += metric_vs_param(df, p, m, bins, Path(f"{base}-{m}-vs-{p}"), fmt)
    if x and y:
        pair, note = (x, y), "chosen by hand (--x/--y)"
    elif not x and ranking is not None:
        pair, note = boundary_pair(ranking), "the two parameters that explain success best"
    else:
        pair = None
    if pair:
        written += success_map(df, pair[0], pair[1], bins,
                               Path(f"{base}-success-{pair[0]}-{pair[1]}"), fmt, note=note)
    hist = [m for k in ("rms_e_late", "max_abs_e", "settle_time", "tv_u")
            for m in (f"{k}_{c}" for c in L.CHANNELS) if m in df.columns]
    hist += [m for m in ("max_thrust_weight",) if m in df.columns]
    written += histograms(df, hist, Path(f"{base}-histograms"), fmt)
    return written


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
    plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local,
    scheduler: SchedulerOpt = None, workers: WorkersOpt = None, single_file: SingleFileOpt = False,
    params_file: ParamsOpt = None,
):
    """The headline study: the four disturbance amplitudes, uniform on [0, --max].

    Each channel's amplitude is drawn independently; everything else is the
    paper scenario (or --set). Writes one Parquet row per sample (every
    parameter and metric) and prints the success rate and metric quantiles.
    """
    from quadsmc.scenario.params import parse_assignments
    from quadsmc.study.builtin import amplitude as study
    if not (math.isfinite(max_) and max_ > 0):
        raise UserError(f"--max: must be a finite number > 0; got {max_}")
    base = parse_assignments(with_params(params_file, set_))
    _run_study(study(n=n, seed=seed, amax=max_, base=base), out, chunk_size, threads, quiet,
               _plot_wanted(plot, plots), resume, overwrite,
               Backend(backend, scheduler, workers, single_file), as_json=as_json)


@command("gains")
@user_errors
def gains(
    n: NOpt = 2000, seed: SeedOpt = 0, set_: SetOpt = None, out: OutOpt = None,
    chunk_size: ChunkOpt = 1000, threads: ThreadsOpt = None, quiet: QuietOpt = False,
    plot: PlotOpt = False, plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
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
    from quadsmc.scenario.params import parse_assignments
    from quadsmc.study.builtin import gains as study
    base = parse_assignments(set_ or [])
    _run_study(study(n=n, seed=seed, base=base), out, chunk_size, threads, quiet,
               _plot_wanted(plot, plots), resume, overwrite,
               Backend(backend, scheduler, workers, single_file), as_json=as_json)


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
    plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
    resume: ResumeOpt = False, overwrite: OverwriteOpt = False,
    backend: BackendOpt = BackendName.local,
    scheduler: SchedulerOpt = None, workers: WorkersOpt = None, single_file: SingleFileOpt = False,
    params_file: ParamsOpt = None,
):
    """Run a shipped sweep by name, or any sweep defined in a TOML file.

    The file has name, n and seed, a [base] table of NAME = VALUE overrides and a
    [vary] table giving each varied parameter a distribution: grid, uniform,
    normal, loguniform, or a sampling plan lhs, sobol or halton (scipy.stats.qmc).
    'quadsweep init NAME' copies a shipped file; 'quadsweep schema' prints the
    files' JSON Schema. Example: quadsweep run amplitude --n 100
    """
    from quadsmc.study.definition import SweepDef
    defn = SweepDef.load(file, n=n, seed=seed, overrides=with_params(params_file, set_))
    _run_study(defn, out, chunk_size, threads, quiet, _plot_wanted(plot, plots), resume,
               overwrite, Backend(backend, scheduler, workers, single_file), as_json=as_json)


@command("compare")
@user_errors
def compare(
    n: Annotated[int, typer.Option("--n", "-n", metavar="N", help="Scenarios per controller.",
                                   min=1)] = 500,
    max_: Annotated[float, typer.Option(
        "--max", metavar="X", help="Upper bound of the disturbance amplitude, the same on all four channels "
                      "(rad/s, m/s). Default 6: the DO-based law holds over most of it.")] = 6.0,
    controllers: Annotated[str, typer.Option(
        metavar="KIND,KIND", help="Comma-separated controller kinds to compare (see 'quadsweep params control.kind').")]
        = ",".join(("do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid")),
    seed: SeedOpt = 0, set_: SetOpt = None, out: OutOpt = None, chunk_size: ChunkOpt = 1000,
    threads: ThreadsOpt = None, quiet: QuietOpt = False,
    plot: PlotOpt = False, plots: PlotsAliasOpt = None, as_json: JsonOpt = False,
    svg: Annotated[bool, typer.Option("--svg", help="Write SVG as well as PNG.")] = False,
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
    from quadsmc.core import layout as L
    from quadsmc.scenario.params import parse_assignments
    from quadsmc.study.builtin import compare as study
    if not (math.isfinite(max_) and max_ > 0):
        raise UserError(f"--max: must be a finite number > 0; got {max_}")
    kinds = tuple(k.strip() for k in controllers.split(",") if k.strip())
    for k in kinds:
        if k not in L.CONTROLLERS:
            raise UserError(f"--controllers: unknown controller {k!r}; "
                            f"choose from {', '.join(L.CONTROLLERS)}")
    if not kinds or len(set(kinds)) != len(kinds):
        raise UserError("--controllers: name each controller once")
    base = parse_assignments(with_params(params_file, set_))
    plot = _plot_wanted(plot, plots)

    seen = {}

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
        seen[str(Path(out))] = _compare_csv(out)     # before anything runs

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
    csv: Annotated[bool, typer.Option("--csv", help="Print CSV (rates, then quantiles).")] = False,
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
    import quadsmc.results.summary as results
    from quadsmc.core import layout as L
    from quadsmc.limits import MAX_BINS, whole_number
    whole_number("--bins", bins, 1, MAX_BINS)
    if csv and as_json:
        raise UserError("--csv and --json: choose one")
    df, meta = result_files.read_results(file)
    if "success" not in df.columns:
        raise UserError(f"{file}: not a quadsmc sweep result (no 'success' column)")
    results.require_columns(df.columns, file, results.SUMMARY_COLUMNS,
                            "a summary's rates need success and diverged")
    df = results.where(df, where or [])
    metrics = metric if (metric or not by) else [f"rms_e_late_{ch}" for ch in L.CHANNELS]
    if not metric and by:
        results.require_columns(df.columns, file, metrics,
                                "the metrics --by summarises by default; name others with --metric")
    rates, quants = results.summarize(df, by=by, bins=bins, metrics=metrics)
    varied = results.varied_columns(df, meta)
    ranking = result_ranking.rank_drivers(df, varied, bins=max(bins, 2)) if varied else None
    if csv:
        typer.echo(rates.to_csv(index=False), nl=False)
        typer.echo(quants.to_csv(index=False), nl=False)
        return
    if as_json:
        typer.echo(json.dumps({"file": str(file), "by": by or [], **_completeness(meta),
                               "split": results.split_columns(df, exclude=by or []),
                               "rates": _records(rates), "quantiles": _records(quants),
                               "drivers": [] if ranking is None else _records(ranking),
                               "drivers_method": result_ranking.RANK_METHOD}, indent=1))
        return
    sweep_name = meta.get("sweep", {}).get("name", "?")
    typer.echo(f"{file}: sweep '{sweep_name}', {len(df)} samples" + _incomplete_note(meta))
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


def _clean(v):
    """A value for JSON: NumPy scalars as Python ones, NaN as null."""
    v = v.item() if hasattr(v, "item") else v
    return None if isinstance(v, float) and math.isnan(v) else v


def _records(df):
    """Rows as dicts with full float precision and NaN as null."""
    return [{k: _clean(v) for k, v in row.items()} for row in df.to_dict(orient="records")]


def _filter(df, where):
    """Rows whose column equals the value of each NAME=VALUE (results.where)."""
    from quadsmc.results.summary import where as where_rows
    return where_rows(df, where)


def _fmt_pct(x):
    return "—" if isinstance(x, float) and math.isnan(x) else f"{x:.1%}"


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
    df, meta = result_files.read_results(file)
    if "success" not in df.columns:
        raise UserError(f"{file}: not a quadsmc sweep result (no 'success' column)")
    _plot_columns(df, meta, file, x, metric)
    df = _filter(df, where or [])
    target = Path(file)
    if where:
        tag = "-".join(w.replace("=", "_").replace("/", "_") for w in where)
        stem = target.name.removesuffix(".parquet")
        target = target.parent / f"{stem}-where-{tag}.parquet"
    from quadsmc.files.targets import OutputLock
    with OutputLock(file, option="plot"):    # its figures are written beside it
        written = _plots(df, meta, target, bins, svg, x, y, metric)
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
):
    """Write one self-contained HTML page of a sweep (figures embedded).

    The sweep definition and the command that reproduces it, the varied
    parameters ranked by how much they explain success, the success map over the
    two top-ranked ones, the tables per category (controller, ...) with 95 %
    Wilson intervals and infeasible successes, and the metric figures.
    """
    from quadsmc.figures.report import write_report
    typer.echo(str(write_report(file, out=out, bins=bins)))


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
    from quadsmc.tuning.search import TuneInterrupted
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
        raise typer.Exit(EXIT_SIGTERM if isinstance(exc, TuneInterrupted)
                         else interrupt_code(exc)) from None


# ---------------------------------------------------------------------------
# the kernels' one-time compile (quadsmc/engine/warmup.py)
# ---------------------------------------------------------------------------
@command("warmup")
@user_errors
def warmup(
    sweeps: Annotated[list[str] | None, typer.Argument(
        metavar="[NAME|PATH]...", help="Sweeps to compile for: shipped names ('quadsweep sweeps') "
                                       "or sweep files. Default: the paper scenario (what "
                                       "'quadsweep simulate' and the amplitude study run).",
        show_default=False)] = None,
    quiet: QuietOpt = False, as_json: JsonOpt = False,
):
    """Compile the simulation kernels, or load them from numba's cache, and say which.

    The kernels are compiled per set of option loops (noise, motor lag, the
    baselines, ...): each sweep named compiles the ones its samples use, so a
    cluster image warms exactly what it will run. The first run after an
    install (or a change of quadsmc/core) compiles, about 25 s on this project's
    two-core machine for the paper scenario and more with options; later
    runs load the cache in about a second. Run it in a Docker image, a CI job or a Dask worker's start-up,
    with NUMBA_CACHE_DIR pointing at the cache to fill (docs/cluster.md).
    """
    from quadsmc.console import notice
    from quadsmc.engine.warmup import warm
    from quadsmc.study.definition import SweepDef
    targets = [(name, SweepDef.load(name)) for name in (sweeps or [])]   # bad names: before any compile
    done = []
    for name, defn in targets or [("paper scenario", None)]:
        w = warm(notice(quiet), paths=None if defn is None else defn.paths)
        done.append((name, w))
        if not quiet and not as_json:
            how = "compiled" if w.compiled else "loaded from the cache"
            loops = ", ".join(w.paths) or "none"
            typer.echo(f"{name}: kernels {how} in {w.seconds:.1f} s (option loops: {loops}; "
                       f"cache: {w.cache_dir})")
    if as_json:
        out = (done[0][1].as_dict() if not sweeps
               else {"sweeps": {name: w.as_dict() for name, w in done}})
        typer.echo(json.dumps(out, indent=1))


# ---------------------------------------------------------------------------
# shipped sweep files (quadsmc/study/catalog.py) and their schema
# ---------------------------------------------------------------------------
@command("sweeps")
@user_errors
def sweeps_():
    """List the sweep files shipped with quadsmc, one line each.

    Run one with 'quadsweep run NAME'; copy one to edit with 'quadsweep init NAME'.
    """
    from quadsmc.study.catalog import describe
    rows = describe()
    w = max(len(n) for n, _, _ in rows)
    for name, kind, text in rows:
        tag = "" if kind == "sweep" else " [tuning: quadsweep tune]"
        typer.echo(f"{name:{w}}  {text}{tag}")


@command("init")
@user_errors
def init(
    name: Annotated[str, typer.Argument(metavar="NAME", help="A shipped sweep ('quadsweep sweeps').")],
    path: Annotated[Path | None, typer.Argument(
        metavar="PATH", help="File or folder to write (default: ./NAME.toml); never replaced.")] = None,
):
    """Copy a shipped sweep file, comments and all, to edit and run
    ('quadsweep run my.toml' then runs the copy)."""
    from quadsmc.study.catalog import copy_template
    written = copy_template(name, path)
    typer.echo(f"wrote {written}; edit it, then: quadsweep run {written}")


@command("schema")
@user_errors
def schema():
    """Print the JSON Schema of sweep files (for editors: save it, point your TOML
    editor at it, e.g. a '#:schema sweep.schema.json' first line for Taplo)."""
    from quadsmc.study.schema import sweep_schema
    typer.echo(json.dumps(sweep_schema(), indent=1))


def main():  # console-script entry point
    global _console_started
    _console_started = _process_started()
    try:
        app()
    except KeyboardInterrupt as exc:  # pragma: no cover - outside Click's own handling
        typer.echo("interrupted", err=True)
        sys.exit(interrupt_code(exc))
    finally:    # the command is done: a Ctrl-C while Python shuts down must not kill the
        with contextlib.suppress(ValueError):   # process before its exit code is given
            signal.signal(signal.SIGINT, signal.SIG_IGN)
