"""Terminal output through Rich: the sweep progress bar, tables, the compile notice.

Rich draws on a terminal only: in a pipe, a file or a CI log the same calls
print plain text (no escape codes, no animation, no wrapping of wide tables),
and ``NO_COLOR`` (any non-empty value) turns colour off on a terminal too
(Rich reads it). Consoles are made per call, on the current ``sys.stdout`` /
``sys.stderr``, so redirection (and Click's test runner) is always honoured.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from rich import box
from rich.console import Console
from rich.table import Table

__all__ = ["console", "is_tty", "table", "notice", "SweepProgress"]

#: Width of a console that is not a terminal: wide enough that no table row
#: is ever wrapped or cut in a log (Rich would otherwise assume 80 columns).
_PLAIN_WIDTH = 10_000


def is_tty(err: bool = False) -> bool:
    f = sys.stderr if err else sys.stdout
    try:
        return f.isatty()
    except (AttributeError, ValueError):
        return False


def console(err: bool = False) -> Console:
    """A Rich console on stdout (or stderr): styled on a terminal, plain otherwise."""
    f = sys.stderr if err else sys.stdout
    tty = is_tty(err)
    return Console(file=f, width=None if tty else _PLAIN_WIDTH, highlight=False,
                   emoji=False, markup=False, soft_wrap=not tty)


def table(columns: Sequence[str], rows: Sequence[Sequence[str]], *,
          units: Sequence[str] | None = None, left: int = 1, err: bool = False) -> None:
    """Print rows of already-formatted cells under ``columns`` (with a second
    header line of ``units`` if given); the first ``left`` columns are
    left-aligned, the rest (numbers) right-aligned."""
    c = console(err)
    styled = c.is_terminal
    t = Table(box=box.SIMPLE_HEAD if styled else None, show_edge=False, pad_edge=False,
              header_style="bold cyan" if styled else "", padding=(0, 1, 0, 0) if not styled else (0, 1))
    for k, name in enumerate(columns):
        head = name if not units or not units[k] else f"{name}\n{units[k]}"
        t.add_column(head, justify="left" if k < left else "right", no_wrap=not styled)
    for r in rows:
        t.add_row(*[str(x) for x in r])
    c.print(t)


def notice(quiet: bool):
    """The compile notice for :func:`quadsmc.engine.warmup.warm`: a spinner on a
    terminal, one plain line on stderr otherwise, nothing when ``quiet``."""
    if quiet:
        return None

    def show(text: str):
        c = console(err=True)
        if c.is_terminal:
            return c.status(text, spinner="dots")
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
        return None
    return show


class SweepProgress:
    """The sweep progress bar on stderr: samples done, samples/s, time left.

    The rate counts the samples of this run only (a resumed sweep's earlier
    samples do not inflate it). ``enabled=False`` draws nothing.
    """

    def __init__(self, total: int, enabled: bool, already: int = 0):
        self.total, self.enabled, self.done = total, enabled, already
        self.start, self.first = time.perf_counter(), already
        self._bar = None
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
            self._bar = Progress(BarColumn(), MofNCompleteColumn(), TextColumn("samples"),
                                 TextColumn("{task.fields[rate]} samples/s"),
                                 TextColumn("ETA"), TimeRemainingColumn(),
                                 console=console(err=True), transient=False)
            self._task = self._bar.add_task("sweep", total=total, completed=already, rate="—")
            self._bar.start()

    def update(self, k: int):
        self.done += k
        if self._bar is None:
            return
        el = time.perf_counter() - self.start
        rate = (self.done - self.first) / el if el > 0 else 0.0
        self._bar.update(self._task, completed=self.done, rate=f"{rate:,.0f}")

    def close(self):
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
