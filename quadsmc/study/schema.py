"""The JSON Schema of sweep files, for editors (``quadsweep schema``).

It is generated from the tables the validator itself reads — the top-level
keys and the keys of each distribution (:mod:`quadsmc.study.sweep`), the parameter
names, units, rules and mode labels (:data:`quadsmc.scenario.params.SPECS`) — so it
cannot drift from them. It describes the shape of a file (keys, types, which
names exist, which labels a mode takes); the rules that need arithmetic
(``low <= high``, a bound within the parameter's rule, 1 < p/q < 2, budgets)
stay with the validator, whose one-line messages name the key and the rule.
The schema is a help for editing, not a second validator.
"""
from __future__ import annotations

from quadsmc.core import layout as L
from quadsmc.scenario.specs import MODE, NATURAL, NONNEG, ODD, PARAM_NAMES, POS, POS_INF, POSINT, SPECS

__all__ = ["sweep_schema", "patterns"]

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def patterns() -> list[str]:
    """The ``*`` patterns of the parameter names (``gain.*.L``, ``ref.*``)."""
    out = []
    for name in PARAM_NAMES:
        parts = name.split(".")
        for ch in L.CHANNELS:
            if ch in parts:
                pat = ".".join("*" if p == ch else p for p in parts)
                if pat not in out:
                    out.append(pat)
    return out


def _value_schema(name: str) -> dict:
    """What a [base] value of ``name`` may be: a number (within the simple rules)
    or, for a mode, one of its labels or codes."""
    spec = SPECS[name]
    text = f"{spec.help} [{spec.unit}]; {spec.rule}"
    if spec.kind == MODE:
        return {"description": text, "anyOf": [
            {"enum": list(spec.choices)},
            {"enum": list(range(len(spec.choices)))}]}
    s: dict = {"description": text, "type": "number"}
    if spec.kind in (POS, POS_INF):
        s["exclusiveMinimum"] = 0
    elif spec.kind in (NONNEG,):
        s["minimum"] = 0
    elif spec.kind in (POSINT,):
        s.update(type="integer", minimum=1)
    elif spec.kind in (NATURAL,):
        s.update(type="integer", minimum=0)
    elif spec.kind == ODD:
        s.update(type="integer", minimum=1)
    return s


def _distribution_schemas() -> list[dict]:
    from quadsmc.study.sampling import _DIST_KEYS, DISTRIBUTIONS
    number = {"type": "number"}
    required = {"normal": ["mean", "std"]}
    out = []
    for kind, cls in DISTRIBUTIONS.items():
        doc = (cls.__doc__ or "").split("\n\n")[0].replace("\n", " ").strip()
        if kind == "grid":
            values = {"type": "array", "minItems": 1, "items": {"type": ["number", "string"]}}
            out.append({"description": doc + " (a list of values)", "type": "object",
                        "properties": {"dist": {"const": "grid"}, "values": values},
                        "required": ["dist", "values"], "additionalProperties": False})
            out.append({"description": doc + " (num values from low to high)", "type": "object",
                        "properties": {"dist": {"const": "grid"}, "low": number, "high": number,
                                       "num": {"type": "integer", "minimum": 1}},
                        "required": ["dist", "low", "high", "num"], "additionalProperties": False})
            continue
        props = {"dist": {"const": kind}, **{k: number for k in sorted(_DIST_KEYS[kind])}}
        out.append({"description": doc, "type": "object", "properties": props,
                    "required": ["dist", *required.get(kind, ["low", "high"])],
                    "additionalProperties": False})
    return out


def sweep_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a sweep file, as a dict."""
    from quadsmc.study.definition import _TOP_KEYS
    names = list(PARAM_NAMES) + patterns()
    base_props = {}
    for nm in names:
        base_props[nm] = _value_schema(nm.replace("*", L.CHANNELS[0]))
    vary_props = {nm: {"description": SPECS[nm.replace("*", L.CHANNELS[0])].help,
                       "$ref": "#/$defs/distribution"} for nm in names}
    top = {
        "name": {"type": "string", "pattern": "^[A-Za-z0-9_.-]+$",
                 "description": "the study's name (also the stem of its default output file)"},
        "description": {"type": "string", "description": "one line saying what the sweep does"},
        "n": {"type": "integer", "minimum": 1,
              "description": "random draws (repeated at every grid point)"},
        "seed": {"type": "integer", "minimum": 0, "maximum": 2 ** 63 - 1,
                 "description": "seed of the sampling plan: same seed, same samples"},
        "base": {"type": "object", "description": "NAME = VALUE overrides applied to every sample",
                 "properties": base_props, "additionalProperties": False},
        "law": {"type": "string",
                "description": "a control law to run instead of control.kind's (docs/laws.md): "
                               "a name, FILE.py:NAME (found beside this file) or MODULE:NAME; "
                               "its parameters gain.<ch>.<name> go in [base]"},
        "vary": {"type": "object", "minProperties": 1,
                 "description": "one distribution per varied parameter",
                 "properties": vary_props, "additionalProperties": False},
    }
    assert set(top) == set(_TOP_KEYS), "the schema and the validator disagree on the keys"
    return {
        "$schema": DRAFT,
        "title": "quadsmc sweep file",
        "description": "A Monte-Carlo sweep: base overrides, varied parameters with a "
                       "distribution each, sample count and seed ('quadsweep params' lists "
                       "the names).",
        "type": "object",
        "properties": top,
        "required": ["name", "n", "vary"],
        "additionalProperties": False,
        "$defs": {"distribution": {"oneOf": _distribution_schemas()}},
    }
