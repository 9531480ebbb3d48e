"""``python -m quadsmc.cli``: the same program as ``quadsweep``."""
from quadsmc.cli import main

main()
