"""Your own control law: a channel law of plain floats, declared once, run by
every study on the lane-blocked drivers at full speed (SPEC §13; the
tutorial is docs/laws.md).

>>> from quadsmc.laws import resolve
>>> [p.name for p in resolve("super_twisting").params]
['st_beta', 'st_k1', 'st_k2']
"""
import quadsmc.engine  # noqa: F401, I001 - numba set up (wide vectors, threads) before the core loads it

from . import examples  # noqa: F401, E402 - registers the shipped laws
from .declare import REGISTRY, SIGNATURE, Law, LawError, Param, declare, law
from .load import ENTRY_POINT_GROUP, resolve
from .run import run_table, simulate
from .values import law_table, record, split, split_assignments

__all__ = ["REGISTRY", "SIGNATURE", "Law", "LawError", "Param", "declare", "law",
           "ENTRY_POINT_GROUP", "resolve", "law_table", "record", "run_table", "simulate",
           "split", "split_assignments"]
