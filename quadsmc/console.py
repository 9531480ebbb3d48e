"""Terminal output through Rich: the compile notice.

Rich draws on a terminal only: in a pipe, a file or a CI log the same calls
print plain text (no escape codes, no animation, no wrapping of wide tables),
and ``NO_COLOR`` (any non-empty value) turns colour off on a terminal too
(Rich reads it). Consoles are made per call, on the current ``sys.stdout`` /
``sys.stderr``, so redirection (and Click's test runner) is always honoured.
"""
from __future__ import annotations

import sys

from rich.console import Console

__all__ = ["console", "is_tty", "notice"]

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


def notice(quiet: bool):
    """The compile notice for :func:`quadsmc.warm.warm`: a spinner on a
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
