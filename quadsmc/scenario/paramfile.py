"""Parameter files: ``NAME = VALUE`` lines in TOML, read by ``--params FILE``.

A parameter file is what ``quadsweep tune`` writes as ``best.toml`` and what
``simulate``, ``amplitude``, ``run``, ``compare`` and ``tune`` accept with
``--params FILE``: each key a parameter name (quoted, since TOML would
otherwise read the dots as nested tables — unquoted or ``[gain.roll]``-style
tables are accepted too and flattened), each value a number or a mode label.
``*`` stands for every channel, as in ``--set``::

    "gain.*.L" = 3.25
    "control.switching" = "sign"

Values are applied before ``--set``, which still overrides them. Floats are
written with ``repr`` so that reading them back gives the very same double.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path

from quadsmc.errors import UserError, shown
from quadsmc.scenario.specs import SPECS, expand_name, format_value, parse_value

__all__ = ["read_params_file", "params_assignments", "write_params_file", "with_params_file"]


def _flatten(prefix: str, table: Mapping, out: dict, where: str) -> None:
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            _flatten(name, value, out, where)
        elif isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise UserError(f"{where}: {name}: expected a number or a mode label, got {shown(value)}")
        else:
            out[name] = value


def read_params_file(path: Path) -> dict[str, float | str]:
    """{name or pattern: value} of a parameter file, names checked (an unknown
    one names the closest valid ones) and values parsed by their rule's type."""
    from quadsmc.files.targets import read_toml
    path = Path(path)
    data = read_toml(path, "--params")
    flat: dict[str, float | str] = {}
    _flatten("", data, flat, f"--params {path}")
    from quadsmc.errors import ParameterError
    for name, value in flat.items():
        if _law_like(name, value):
            continue     # a user law's parameter: checked with the law (quadsmc.laws)
        try:
            names = expand_name(name)
            parse_value(names[0], value)
        except ParameterError as exc:
            raise UserError(f"--params {path}: {exc}") from None
    return flat


def _law_like(name: str, value) -> bool:
    """A number for ``gain.<ch|*>.<name>`` that is no built-in parameter:
    perhaps a user law's (``quadsweep tune`` writes them to best.toml); the
    command that gets it with its law checks it, and refuses it otherwise."""
    import re

    from quadsmc.core import layout as L
    m = re.fullmatch(r"gain\.([^.]+)\.([A-Za-z_][A-Za-z0-9_]*)", name)
    return bool(m and (m.group(1) == "*" or m.group(1) in L.CHANNELS)
                and f"gain.roll.{m.group(2)}" not in SPECS and not isinstance(value, str))


def params_assignments(path: Path | None) -> list[str]:
    """The file's entries as ``--set``-style ``NAME=VALUE`` strings (exact: floats
    by ``repr``), to be put before the command's own ``--set``."""
    if path is None:
        return []
    out = []
    for name, value in read_params_file(path).items():
        text = value if isinstance(value, str) else repr(float(value))
        out.append(f"{name}={text}")
    return out


def with_params_file(path: Path | None, assignments: Iterable[str] | None) -> list[str]:
    """``--params FILE`` then ``--set``: one list in which a later entry wins."""
    return params_assignments(path) + list(assignments or [])


def _toml_value(name: str, value) -> str:
    if _law_like(name, value):
        return repr(float(value))
    spec = SPECS[expand_name(name)[0]]
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    v = float(value)
    if spec.kind == "mode":
        return '"' + format_value(spec, v) + '"'
    if not math.isfinite(v):
        return "inf" if v > 0 else "-inf"
    if v.is_integer() and abs(v) < 2 ** 53 and spec.kind in ("odd", "posint", "natural"):
        return str(int(v))
    return repr(v)


def write_params_file(path: Path, values: Mapping[str, float | str],
                      comments: Iterable[str] = ()) -> Path:
    """Write ``values`` ({name or pattern: value}) as a parameter file,
    atomically, with quadsmc's write token in a comment (quadsmc.files.owned)."""
    from quadsmc.files.owned import write_text_with_token
    lines = [f"# {c}" if c else "#" for c in comments]
    lines += [f'"{name}" = {_toml_value(name, v)}' for name, v in values.items()]
    return write_text_with_token(Path(path), lambda token: "\n".join([*lines, f"# {token}"]) + "\n")
