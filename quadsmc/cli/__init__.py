"""``quadsweep``: the command line, a thin layer over the library.

:mod:`.base` holds the Typer app, the exit codes, the one-line error
handling and the options the commands share; each command group has its
module, imported here in the order ``quadsweep --help`` lists them:
:mod:`.scenario` (params, simulate), :mod:`.studies` (amplitude, gains, run,
compare), :mod:`.analysis` (summarize, plot, report), :mod:`.tuning` (tune)
and :mod:`.setup` (warmup, sweeps, init, schema). :mod:`.tables` prints the
terminal tables they share.
"""
from quadsmc.cli import analysis, scenario, setup, studies, tuning  # noqa: F401 - registers the commands
from quadsmc.cli.base import app, main

__all__ = ["app", "main"]
