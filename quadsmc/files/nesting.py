"""Structures read from users' files are walked recursively (TOML values,
JSON metadata): their nesting is bounded by :data:`budget.MAX_NESTING`,
checked without recursion, so that a file of ``[[[[...]]]]`` is one line
instead of a RecursionError (docs/data-safety.md)."""
from __future__ import annotations

import json

from quadsmc.limits import MAX_NESTING


def deepest(value) -> tuple[int, str]:
    """(levels of lists and dicts in ``value``, the dotted key path down to
    the first deepest one), counted without recursion; a scalar is 0."""
    best, where = 0, ""
    todo = [(value, 0, "")]
    while todo:
        v, d, path = todo.pop()
        if isinstance(v, dict):
            items = [(f"{path}.{k}" if path else str(k), x) for k, x in v.items()]
        elif isinstance(v, (list, tuple)):
            items = [(path, x) for x in v]
        else:
            continue
        d += 1
        if d > best:
            best, where = d, path
        todo.extend((x, d, p) for p, x in reversed(items))
    return best, where


def problem(value) -> str | None:
    """None, or what is wrong with ``value``'s nesting, in words."""
    d, where = deepest(value)
    if d <= MAX_NESTING:
        return None
    where = where if len(where) <= 60 else where[:57] + "..."
    return f"{where + ': ' if where else ''}{message(d)}"


def message(levels: int | None = None) -> str:
    got = f"{levels} levels" if levels else "too deep to read"
    return (f"arrays or tables must nest at most {MAX_NESTING} levels deep (the nesting "
            f"budget); got {got}")


def json_loads(text):
    """``json.loads`` that raises ValueError (what its callers catch for a
    damaged document) for nesting past the budget, never RecursionError."""
    try:
        value = json.loads(text)
    except RecursionError:
        raise ValueError(message()) from None
    why = problem(value)
    if why:
        raise ValueError(why)
    return value
