"""A law's parameters as named parameters: ``gain.<ch>.<name>``
(``gain.*.<name>`` for all four channels), like every other parameter.
:func:`split` takes them out of a mapping of overrides, :func:`law_table`
turns them into the law's columns, which follow the ``N_PARAMS`` of the
parameter table when the drivers run (SPEC §13)."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core import layout as L
from ..errors import ParameterError, shown
from .declare import Law
from .load import resolve


def _expand(law: Law, key: str) -> list[str] | None:
    """The law columns ``key`` names (``*`` for the channel), or None."""
    names = law.columns()
    if key in names:
        return [key]
    if "*" in key:
        got = [key.replace("*", ch) for ch in L.CHANNELS]
        if all(n in names for n in got):
            return got
    return None


def split(law, overrides: Mapping | None) -> tuple[dict, dict]:
    """``overrides`` as (the parameter table's, the law's): a key naming a
    parameter of the law goes to the second (a built-in law's parameters
    are the table's own)."""
    law = resolve(law)
    main, own = {}, {}
    for key, value in (overrides or {}).items():
        if not law.builtin and _expand(law, str(key)) is not None:
            own[key] = value
        else:
            main[key] = value
    return main, own


def _value(name: str, text) -> float:
    if isinstance(text, (bool, list, tuple, dict, set)):
        raise ParameterError(name, f"expected a number, got {shown(text)}")
    try:
        return float(text)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, f"cannot read {shown(text)} as a number") from None


def law_table(law, n: int, overrides: Mapping | None = None) -> np.ndarray:
    """The law's (n, 4·k) columns: its defaults, ``overrides`` (its names or
    ``*`` patterns, a scalar or n values each) applied, every rule checked."""
    law = resolve(law)
    cols = law.columns()
    table = np.tile(np.asarray(law.defaults(), dtype=np.float64), (n, 1)) if cols \
        else np.zeros((n, 0))
    for key, value in (overrides or {}).items():
        names = _expand(law, str(key))
        if names is None:
            raise ParameterError(str(key), f"not a parameter of law {law.name} (its: "
                                           f"{', '.join('gain.*.' + p.name for p in law.params) or 'none'})")
        for name in names:
            if isinstance(value, (str, int, float, np.number)):
                table[:, cols.index(name)] = _value(name, value)
                continue
            arr = np.asarray(value, dtype=np.float64)
            if arr.ndim == 0 or arr.shape == (n,):
                table[:, cols.index(name)] = arr
            else:
                raise ParameterError(name, f"needs a scalar or {n} values; got shape {arr.shape}")
    for k, name in enumerate(cols):
        spec = law.spec(name)
        bad = [i for i, v in enumerate(table[:, k]) if spec.breaks(float(v))]
        if bad:
            from .declare import RULES
            where = f" in sample {bad[0]}" if n > 1 else ""
            raise ParameterError(name, f"must be {RULES[spec.rule]}; got {table[bad[0], k]!r}{where}")
    return table


def split_assignments(law, texts) -> tuple[list[str], dict]:
    """``--set`` strings as (those for the parameter table, the law's
    {name: value}); ``*`` patterns of the law's names expand to its columns."""
    law = resolve(law)
    main, own = [], {}
    for text in texts or ():
        name, eq, value = str(text).partition("=")
        names = _expand(law, name.strip()) if eq and not law.builtin else None
        if names is None:
            main.append(text)
        else:
            for n in names:
                own[n] = _value(n, value.strip())
    return main, own


def take_kind(law, texts) -> tuple[str | None, list[str]]:
    """(the law, the other ``--set`` strings): a ``control.kind=<law>``
    among ``texts`` names the law as ``--law`` does (both given: the same
    one)."""
    from ..scenario.specs import names_law
    from .load import one_law
    rest = []
    for text in texts or ():
        name, eq, value = str(text).partition("=")
        if eq and name.strip() == "control.kind" and names_law(value):
            law = one_law(law, value.strip())
        else:
            rest.append(text)
    return law, rest


def record(law, values: np.ndarray | None = None) -> dict:
    """What a result keeps of the law that made it: name, origin, source
    SHA-256, parameter names and state size, and (one row) its values."""
    law = resolve(law)
    out = law.record()
    if values is not None and len(values) == 1:
        out["values"] = dict(zip(law.columns(), (float(v) for v in values[0])))
    return out
