"""``quadsweep``: the command line, a thin layer over the library (one module per command group)."""
from quadsmc.cli.commands import app, main

__all__ = ["app", "main"]
