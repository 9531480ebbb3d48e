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


def in_notebook() -> bool:
    """True inside a Jupyter kernel (an IPython ZMQ shell), where a Rich live
    display would need ipywidgets."""
    ip = sys.modules.get("IPython")
    if ip is None or "ipykernel" not in sys.modules:
        return False
    try:
        shell = ip.get_ipython()
    except Exception:  # an IPython without a running shell
        return False
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


class _NotebookBar:
    """A progress line for a notebook: an HTML ``<progress>`` element and a
    count, updated in place through IPython's display (no widget, so no
    ipywidgets)."""

    def __init__(self, total: int, already: int):
        from IPython.display import HTML, display
        self._html, self.total = HTML, max(total, 1)
        self._handle = display(HTML(self._text(already, "—")), display_id=True)

    def _text(self, done: int, rate: str) -> str:
        return (f"<progress value='{done}' max='{self.total}' style='width:40ex'></progress> "
                f"<code>{done:,} / {self.total:,} samples, {rate} samples/s</code>")

    def update(self, done: int, rate: str) -> None:
        if self._handle is not None:
            self._handle.update(self._html(self._text(done, rate)))


def console(err: bool = False) -> Console:
    """A Rich console on stdout (or stderr): styled on a terminal, plain otherwise."""
    f = sys.stderr if err else sys.stdout
    tty = is_tty(err)
    return Console(file=f, width=None if tty else _PLAIN_WIDTH, highlight=False,
                   emoji=False, markup=False, soft_wrap=not tty, force_terminal=tty or None,
                   force_jupyter=False)


def table(columns: Sequence[str], rows: Sequence[Sequence[str]], *,
          units: Sequence[str] | None = None, left: int = 1, err: bool = False) -> None:
    """Print rows of already-formatted cells under ``columns`` (with a second
    header line of ``units`` if given); the first ``left`` columns are
    left-aligned, the rest (numbers) right-aligned.

    A value is never cut or wrapped: a table wider than the terminal is
    printed stacked instead, one block per row (its first ``left`` cells as
    the block's title, then one ``column: value`` line per other cell)."""
    c = console(err)
    styled = c.is_terminal
    if styled and _natural_width(c, columns, rows, units) > c.width:
        _stacked(c, columns, rows, units, left)
        return
    t = Table(box=box.SIMPLE_HEAD if styled else None, show_edge=False, pad_edge=False,
              header_style="bold cyan" if styled else "", padding=(0, 1, 0, 0) if not styled else (0, 1))
    for k, name in enumerate(columns):
        head = name if not units or not units[k] else f"{name}\n{units[k]}"
        t.add_column(head, justify="left" if k < left else "right", no_wrap=not styled)
    for r in rows:
        t.add_row(*[str(x) for x in r])
    c.print(t)


def _natural_width(c: Console, columns, rows, units) -> int:
    """The width the styled table takes with no cell wrapped: the widest
    line of each column (header and unit lines included), one space of
    padding each side, and a one-character gap between columns."""
    widths = []
    for k, name in enumerate(columns):
        cells = [name, (units[k] if units else "") or ""] + [str(r[k]) for r in rows]
        widths.append(max(c.measure(x).maximum if x else 0 for x in cells))
    return sum(widths) + 2 * len(widths) + max(len(widths) - 1, 0)


def _stacked(c: Console, columns, rows, units, left: int) -> None:
    """The table as one block per row: the row's label cells, then
    ``column [unit]: value``, every value whole (a narrow terminal's layout)."""
    heads = [name if not units or not units[k] else f"{name} [{units[k]}]"
             for k, name in enumerate(columns)]
    from rich.text import Text
    keep = max(1, left)
    head = "bold cyan"          # the styled table's header style (NO_COLOR turns it off)
    out = Text()
    for r in rows:
        cells = [str(x) for x in r]
        for k in range(min(keep, len(cells))):
            if k:
                out.append("  ").append(heads[k], style=head).append(" ")
            out.append(cells[k], style="bold" if not k else "")
        out.append("\n")
        w = max((len(h) for h in heads[keep:]), default=0)
        for k in range(keep, len(cells)):
            out.append("  ").append(f"{heads[k]:<{w}}", style=head).append(f"  {cells[k]}\n")
    out.rstrip()
    c.print(out, soft_wrap=True, crop=False, overflow="ignore")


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
    samples do not inflate it). ``enabled=False`` draws nothing. In a
    notebook it is an HTML progress line updated in place, not a Rich live
    display (which would ask for ipywidgets).
    """

    def __init__(self, total: int, enabled: bool, already: int = 0):
        self.total, self.enabled, self.done = total, enabled, already
        self.start, self.first = time.perf_counter(), already
        self._bar = None
        self._nb = None
        if enabled and in_notebook():
            self._nb = _NotebookBar(total, already)
        elif enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
            self._bar = Progress(BarColumn(), MofNCompleteColumn(), TextColumn("samples"),
                                 TextColumn("{task.fields[rate]} samples/s"),
                                 TextColumn("ETA"), TimeRemainingColumn(),
                                 console=console(err=True), transient=False)
            self._task = self._bar.add_task("sweep", total=total, completed=already, rate="—")
            self._bar.start()

    def update(self, k: int):
        self.done += k
        if self._bar is None and self._nb is None:
            return
        el = time.perf_counter() - self.start
        rate = (self.done - self.first) / el if el > 0 else 0.0
        if self._nb is not None:
            self._nb.update(self.done, f"{rate:,.0f}")
            return
        assert self._bar is not None
        self._bar.update(self._task, completed=self.done, rate=f"{rate:,.0f}")

    def close(self):
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
