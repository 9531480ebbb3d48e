"""``quadsweep``: the command-line face of quadsmc. Thin: parse, call, print.

Bad input (a parameter that breaks its rule, an unknown name, a path that
cannot be written, a file that is not ours) prints one line on stderr and
exits with code 2; nothing is left half-written. Click's own usage errors and
any warning are one line too (docs/data-safety.md). The conventions every
command keeps (exit codes, -q, --json, --plot, metavars) are in docs/cli.md.
"""

import contextlib
import errno
import functools
import math
import os
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperArgument, TyperGroup

from quadsmc.errors import QuadsmcError, UserError
from quadsmc.interrupts import Terminated, exit_code, sigterm_raises

#: Exit codes, the same for every command (docs/cli.md).
EXIT_OK, EXIT_BUG, EXIT_USAGE = 0, 1, 2


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _tolerant_streams() -> None:
    """stdout and stderr never fail on a character their encoding lacks (a
    path or a unit under LC_ALL=C, PYTHONIOENCODING=ascii): it is written as
    a backslash escape instead of raising UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        # not a TextIOWrapper (AttributeError, ValueError): leave it
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]


#: the warnings a command raised, said as one line each when it ends, unless it
#: ends in a refusal: then its one ``error:`` line is all it says
_HELD_WARNINGS: list[str] = []


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """Any warning as one line on stderr, once the command ends (the same
    line once: a scenario checked twice on its way to the kernel warns once)."""
    text = f"warning: {_one_line(message)}"
    if text not in _HELD_WARNINGS:
        _HELD_WARNINGS.append(text)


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


def command_started() -> float | None:
    """When this command started (the console script's start, when known)."""
    return _command_started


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


#: 143 for SIGTERM (ours, a sweep's or a tuning's), 130 for Ctrl-C
interrupt_code = exit_code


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


#: NumPy's floating-point warnings: "overflow encountered in multiply", ...
_NUMPY_FP_WARNING = r"(overflow|underflow|invalid value|divide by zero) encountered"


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

    def list_commands(self, ctx):
        # the order of EXAMPLES, whatever order the command modules were imported in
        order = {name: i for i, name in enumerate(EXAMPLES)}
        return sorted(super().list_commands(ctx), key=lambda n: order.get(n, len(order)))

    def invoke(self, ctx):
        # Ctrl-C or SIGTERM that a command did not handle itself: the exit code
        # says which (Typer would call both 130, silently)
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:
            typer.echo("interrupted", err=True)
            raise typer.Exit(interrupt_code(exc)) from None

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        global _command_started, _console_started
        _command_started = _console_started if _console_started is not None else time.monotonic()
        _console_started = None     # one command per console start
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        _tolerant_streams()
        try:
            old_int = signal.signal(signal.SIGINT, _FirstSigint())
        except ValueError:  # pragma: no cover - not the main thread
            old_int = None
        try:
            with sigterm_raises(Terminated):
                self._main(args, prog_name, complete_var, **extra)
        finally:      # in-process callers (tests, notebooks) get their handler back
            if old_int is not None:
                signal.signal(signal.SIGINT, old_int)

    def _main(self, args, prog_name, complete_var, **extra):
        # floating-point overflow in checks of absurd input is refused by a rule,
        # not announced by NumPy: it would be a second line
        with warnings.catch_warnings():
            # NumPy's floating-point warnings, by their message: filtering them
            # here needs no numpy import (a command that never uses numpy, such
            # as --help, does not pay for it)
            warnings.filterwarnings("ignore", category=RuntimeWarning, message=_NUMPY_FP_WARNING)
            warnings.showwarning = _warning_line
            _HELD_WARNINGS.clear()
            try:
                rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
            except typer.TyperException as exc:
                # Click's errors, by what they carry (Typer's public API names
                # only their base): a usage error has the context it arose in
                # and exit code 2; asking for no command at all is one of them
                ctx = getattr(exc, "ctx", None)
                if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
                    typer.echo(ctx.get_help())
                    sys.exit(EXIT_OK)
                _HELD_WARNINGS.clear()
                if hasattr(exc, "ctx") and exc.exit_code == EXIT_USAGE:
                    cmd = ctx.command_path if ctx is not None else "quadsweep"
                    # Typer converts values with pydantic, whose messages start "Value error, "
                    msg = _one_line(exc.format_message()).replace("Value error, ", "")
                    typer.echo(f"error: {msg} (see '{cmd} --help')", err=True)
                    sys.exit(EXIT_USAGE)
                typer.echo(f"error: {_one_line(exc.format_message())}", err=True)
                sys.exit(exc.exit_code)
            except typer.Abort as exc:
                # Click turns Ctrl-C (and our SIGTERM) into Abort; the cause says which
                cause = exc.__cause__ or exc.__context__
                if isinstance(cause, KeyboardInterrupt):
                    typer.echo("interrupted", err=True)
                    sys.exit(interrupt_code(cause))
                typer.echo("aborted", err=True)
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
    "report": "quadsweep report results/amplitude.parquet",
    "tune": "quadsweep tune sweeps/tune.toml --trials 50",
    "warmup": "NUMBA_CACHE_DIR=/shared/numba quadsweep warmup amplitude compare",
    "sweeps": "quadsweep sweeps",
    "init": "quadsweep init amplitude my.toml",
    "schema": "quadsweep schema > sweep.schema.json",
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

LawOpt = Annotated[str | None, typer.Option(
    "--law", metavar="LAW",
    help="Run this control law instead of control.kind's: a name (quadsweep params --law "
         "NAME lists its parameters), PATH.py:NAME or MODULE:NAME (docs/laws.md). Its "
         "parameters are set like any other: --set gain.*.NAME=VALUE.")]
ParamsOpt = Annotated[Path | None, typer.Option(
    "--params", metavar="FILE",
    help="A parameter file of NAME = VALUE lines (e.g. the best.toml of 'quadsweep tune'), "
         "applied before --set, which still overrides it.")]

ResultArg = Annotated[Path, typer.Argument(
    metavar="FILE", help="A quadsmc sweep result (Parquet file or parts directory).")]

SvgOpt = Annotated[bool, typer.Option(
    "--svg", help="Write SVG as well as PNG (vector figures; with --plot on the commands "
                  "that run something).")]


def check_svg(svg: bool, plot: bool) -> None:
    """--svg asks for the figures in a second format: it needs --plot."""
    if svg and not plot:
        from quadsmc.errors import UserError
        raise UserError("--svg: goes with --plot (the SVG figures are written beside the PNG "
                        "ones)")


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


def _labels(func) -> dict[str, str]:
    """How ``--help`` names each parameter of a command function: an
    option's first flag, an argument's metavar (or its name upper-cased),
    read from the Typer declarations in its annotations."""
    import inspect
    labels = {}
    for name, p in inspect.signature(func).parameters.items():
        label = name.upper()
        for info in getattr(p.annotation, "__metadata__", ()):
            # typer.Option("--out", "-o"): Typer reads a first "-..." as a flag, not a default
            first = getattr(info, "default", None)
            decls = [d for d in ((first,) if isinstance(first, str) else ())
                     + tuple(getattr(info, "param_decls", None) or ()) if d.startswith("-")]
            if type(info).__name__ == "OptionInfo":
                label = decls[0].split("/")[0] if decls else "--" + name.replace("_", "-")
            elif getattr(info, "metavar", None):
                label = info.metavar
        labels[name] = label
    return labels


def check_text_arguments(func, kwargs) -> None:
    """Refuse a path or name argument that is not text in this locale: under
    LC_ALL=C without UTF-8 mode a non-ASCII name arrives as surrogate escapes,
    which Parquet, SQLite and the figures cannot name a file by. One line
    naming the option and the bytes given, before anything runs."""
    for name, value in kwargs.items():
        if isinstance(value, (str, Path)) and _not_text(str(value)):
            label = _labels(func).get(name, name)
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
            check_text_arguments(func, kwargs)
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


def _warm(quiet: bool, paths=None):
    """Compile or load the kernels now, with the notice on stderr if a compile
    is coming (quadsmc/engine/warmup.py), so that what follows is timed without it.
    ``paths``: the option-path mask of what will run, or a function giving it
    (default: the paper scenario's)."""
    from quadsmc.console import notice
    from quadsmc.engine.warmup import warm
    return warm(notice(quiet), paths=paths)
