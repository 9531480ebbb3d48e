"""The tuned parameters: each a name pattern (``*`` for every channel) with
a range (linear or log, whole or odd numbers) or a list of choices, checked
against the parameter's own rule when the tune file is read."""
from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

from quadsmc.errors import ParameterError, UserError, check_keys, shown
from quadsmc.scenario.specs import (
    ANGLE,
    MODE,
    NATURAL,
    NONNEG,
    ODD,
    POS,
    POS_INF,
    POSINT,
    SPECS,
    expand_name,
    format_value,
    parse_value,
)

# ---------------------------------------------------------------------------
# the tuned parameters
# ---------------------------------------------------------------------------
_PARAM_KEYS = {"low", "high", "log", "int", "odd", "choices"}


@dataclass(frozen=True)
class TuneParam:
    """One tuned parameter (a name or a ``*`` pattern, every channel the same value).

    kind: ``float`` (low, high, log), ``int`` (whole numbers, log allowed), ``odd``
    (odd whole numbers low..high), ``choices`` (a list; mode labels allowed) or
    ``pq`` (a channel's p and q together: the odd pairs with 1 < p/q < 2).
    """

    name: str
    kind: str
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    choices: tuple = ()
    #: a user law's parameter (quadsmc.laws): the columns it sets
    law_columns: tuple[str, ...] = ()

    @property
    def names(self) -> list[str]:
        if self.law_columns:
            return list(self.law_columns)
        if self.kind == "pq":
            p, q = self.name.split("/")
            return expand_name(p) + expand_name(q)
        return expand_name(self.name)

    def distribution(self, optuna):
        d = optuna.distributions
        if self.kind == "float":
            return d.FloatDistribution(self.low, self.high, log=self.log)
        if self.kind == "int":
            return d.IntDistribution(int(self.low), int(self.high), log=self.log)
        if self.kind == "odd":
            return d.IntDistribution(int(self.low), int(self.high), step=2)
        return d.CategoricalDistribution(list(self.choices))

    def columns(self, value) -> dict[str, float]:
        """{expanded name: numeric value} that a sampled ``value`` sets."""
        if self.kind == "pq":
            pat_p, pat_q = self.name.split("/")
            p, q = (int(x) for x in str(value).split("/"))
            return {**{n: float(p) for n in expand_name(pat_p)},
                    **{n: float(q) for n in expand_name(pat_q)}}
        if self.law_columns:
            return dict.fromkeys(self.law_columns, float(value))
        names = expand_name(self.name)
        v = parse_value(names[0], value) if isinstance(value, str) else float(value)
        return {n: v for n in names}

    def report(self, value) -> dict[str, float | str]:
        """{pattern: value} as a parameter file spells it (labels for modes)."""
        if self.kind == "pq":
            pat_p, pat_q = self.name.split("/")
            p, q = (int(x) for x in str(value).split("/"))
            return {pat_p: p, pat_q: q}
        if isinstance(value, str):
            return {self.name: value}
        if self.law_columns:
            return {self.name: int(value) if self.kind == "int" else float(value)}
        spec = SPECS[expand_name(self.name)[0]]
        if spec.kind == MODE:
            return {self.name: format_value(spec, float(value))}
        return {self.name: int(value) if self.kind in ("int", "odd") else float(value)}

    def corners(self) -> list:
        if self.kind in ("float", "int", "odd"):
            return [self.low, self.high]
        return list(self.choices)

    def to_dict(self):
        d = {"name": self.name, "kind": self.kind}
        if self.kind in ("float", "int", "odd"):
            d.update(low=self.low, high=self.high, log=self.log)
        else:
            d["choices"] = list(self.choices)
        return d


def _rule_ok(name: str, v: float) -> bool:
    kind = SPECS[name].kind
    if kind == POS:
        return math.isfinite(v) and v > 0
    if kind == NONNEG:
        return math.isfinite(v) and v >= 0
    if kind == POS_INF:
        return v > 0
    if kind == ANGLE:
        return 0 < v <= math.pi / 2
    if kind == ODD:
        return math.isfinite(v) and v > 0 and v % 2 == 1
    if kind == POSINT:
        return math.isfinite(v) and v >= 1 and v % 1 == 0
    if kind == NATURAL:
        return math.isfinite(v) and v >= 0 and v % 1 == 0
    if kind == MODE:
        return v % 1 == 0 and 0 <= v < len(SPECS[name].choices)
    return math.isfinite(v)


def _parse_choices(pattern: str, where: str, first: str, spec) -> TuneParam:
    """A tuned parameter given as ``choices = [...]``."""
    pspec = SPECS[first]
    if set(spec) - {"choices"}:
        raise UserError(f"{where}: give either choices or low/high, not both")
    ch = spec["choices"]
    if not isinstance(ch, list) or not ch:
        raise UserError(f"{where}.choices: expected a non-empty list")
    if len(set(map(str, ch))) != len(ch):
        raise UserError(f"{where}.choices: a value is listed twice")
    out = []
    for c in ch:
        if isinstance(c, bool) or not isinstance(c, (int, float, str)):
            raise UserError(f"{where}.choices: expected numbers or mode labels; got {shown(c)}")
        v = parse_value(first, c)
        if not _rule_ok(first, v):
            raise ParameterError(first, f"choice {shown(c)} breaks the parameter's rule ({pspec.rule})")
        out.append(c if isinstance(c, str) else (int(c) if isinstance(c, int) else float(c)))
    return TuneParam(pattern, "choices", choices=tuple(out))


def _check_bound_value(where: str, first: str, what: str, v: float, odd: bool, whole: bool):
    """One end of a tuned range: whole or odd as asked, and within the rule."""
    if (odd or whole) and not v.is_integer():
        raise UserError(f"{where}.{what}: expected a whole number; got {v:g}")
    if odd and v % 2 != 1:
        raise UserError(f"{where}.{what}: expected an odd number; got {v:g}")
    if not _rule_ok(first, v):
        raise ParameterError(first, f"{what} {v:g} breaks the parameter's rule ({SPECS[first].rule})")


def _parse_param(pattern: str, spec) -> TuneParam:
    where = f"params.{pattern!r}"
    names = expand_name(pattern)          # unknown name: closest valid ones
    first = names[0]
    pspec = SPECS[first]
    if not isinstance(spec, Mapping):
        raise UserError(f"{where}: expected a table such as {{ low = 0.5, high = 8, log = true }}")
    check_keys(where, spec, _PARAM_KEYS)
    for flag in ("log", "int", "odd"):
        if flag in spec and not isinstance(spec[flag], bool):
            raise UserError(f"{where}.{flag}: expected true or false")
    if "choices" in spec:
        return _parse_choices(pattern, where, first, spec)
    if pspec.kind == MODE:
        raise UserError(f"{where}: a mode is tuned over choices, e.g. choices = "
                        f"{json.dumps(list(pspec.choices))}")
    for k in ("low", "high"):
        if k not in spec:
            raise UserError(f"{where}: needs low and high (or choices)")
        if isinstance(spec[k], bool) or not isinstance(spec[k], (int, float)):
            raise UserError(f"{where}.{k}: expected a number; got {spec[k]!r}")
    low, high = float(spec["low"]), float(spec["high"])
    log = bool(spec.get("log", False))
    if not low < high:
        raise ParameterError(first, f"the range needs low < high; got low {low:g}, high {high:g}")
    if log and not low > 0:
        raise ParameterError(first, f"a log range needs low > 0; got low {low:g}")
    odd, whole = bool(spec.get("odd", False)), bool(spec.get("int", False))
    if pspec.kind == ODD and not odd:
        raise UserError(f"{where}: {first} is {pspec.rule}; tune it with odd = true "
                        f"(low and high odd) or choices")
    if pspec.kind in (POSINT, NATURAL) and not (whole or odd):
        raise UserError(f"{where}: {first} is {pspec.rule}; tune it with int = true or choices")
    if odd and whole:
        raise UserError(f"{where}: give int = true or odd = true, not both")
    for what, v in (("low", low), ("high", high)):
        _check_bound_value(where, first, what, v, odd, whole)
    if odd and log:
        raise UserError(f"{where}: odd = true takes no log scale")
    kind = "odd" if odd else ("int" if whole else "float")
    return TuneParam(pattern, kind, low, high, log)


def parse_law_param(pattern: str, spec, law) -> TuneParam:
    """A tuned parameter of user law ``law`` (``gain.<ch>.<name>``, ``*`` for
    every channel): a range (log, int) or numeric choices within its rule."""
    from quadsmc.laws.declare import RULES
    from quadsmc.laws.values import _expand
    names = tuple(_expand(law, pattern) or ())
    where = f"params.{pattern!r}"
    rule = law.spec(names[0])
    if not isinstance(spec, Mapping):
        raise UserError(f"{where}: expected a table such as {{ low = 0.5, high = 8, log = true }}")
    check_keys(where, spec, _PARAM_KEYS - {"odd"})

    def ok(what, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UserError(f"{where}.{what}: expected a number; got {shown(v)}")
        if rule.breaks(float(v)):
            raise ParameterError(names[0], f"{what} {v:g} breaks the rule of law {law.name}'s "
                                           f"parameter ({RULES[rule.rule]})")
        return float(v)
    if "choices" in spec:
        ch = spec["choices"]
        if set(spec) - {"choices"} or not isinstance(ch, list) or not ch:
            raise UserError(f"{where}.choices: expected a non-empty list of numbers alone")
        return TuneParam(pattern, "choices", choices=tuple(ok("choice", c) for c in ch),
                         law_columns=names)
    if not {"low", "high"} <= set(spec):
        raise UserError(f"{where}: needs low and high (or choices)")
    low, high = ok("low", spec["low"]), ok("high", spec["high"])
    log, whole = bool(spec.get("log", False)), bool(spec.get("int", False))
    if not low < high:
        raise ParameterError(names[0], f"the range needs low < high; got low {low:g}, high {high:g}")
    if log and not low > 0:
        raise ParameterError(names[0], f"a log range needs low > 0; got low {low:g}")
    if whole and not (low.is_integer() and high.is_integer()):
        raise UserError(f"{where}: int = true needs whole low and high")
    return TuneParam(pattern, "int" if whole else "float", low, high, log, law_columns=names)


def _values_of(p: TuneParam) -> list[int]:
    if p.kind == "odd":
        return list(range(int(p.low), int(p.high) + 1, 2))
    return [int(float(c)) for c in p.choices] if p.kind == "choices" else []


def _join_exponents(params: list[TuneParam]) -> list[TuneParam]:
    """Tune a channel's p and q together when both are tuned (the odd pairs with
    1 < p/q < 2); check a lone p or q against its partner later."""
    by = {p.name: p for p in params}
    out, done = [], set()
    for p in params:
        if p.name in done:
            continue
        m = re.fullmatch(r"gain\.([^.]+)\.([pq])", p.name)
        partner = m and f"gain.{m.group(1)}.{'q' if m.group(2) == 'p' else 'p'}"
        if m and partner in by:
            pp, qq = (p, by[partner]) if m.group(2) == "p" else (by[partner], p)
            pairs = [f"{a}/{b}" for b in _values_of(qq) for a in _values_of(pp) if 1 < a / b < 2]
            if not pairs:
                raise ParameterError(pp.name, f"no pair of the tuned p and q keeps 1 < p/q < 2 "
                                              f"(p in {_values_of(pp)}, q in {_values_of(qq)})")
            out.append(TuneParam(f"{pp.name}/{qq.name}", "pq", choices=tuple(pairs)))
            done |= {pp.name, qq.name}
        else:
            out.append(p)
            done.add(p.name)
    return out
