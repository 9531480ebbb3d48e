"""Robust gain tuning: the gains that hold over a whole Monte-Carlo set of scenarios.

A :class:`TuneDef` (a TOML file, see ``sweeps/tune.toml``) names the
parameters to tune with their ranges, the scenario set every candidate is
scored on (the ``[base]``/``[vary]`` language of sweep files, with its own
``n`` and ``seed``), the objectives (a metric column and an aggregate: mean,
median, pN, min, max, or the rate of ``success``/``diverged``) and the
constraints. Optuna searches: TPE for one objective, NSGA-II for several
(``sampler`` picks TPE, NSGA-II, CMA-ES or random search), seeded.

Each trial is one :func:`quadsmc.run_table` call on the whole scenario set with
common random numbers: the scenario table is drawn once, and a trial only
writes its candidate's values into the tuned columns (then re-derives k1, k2
and the observer frequency), so two trials differ by their gains alone. A
scenario's metric that is undefined because it diverged (NaN) counts as the
worst value of its direction; an aggregate that is not finite (say, every
scenario diverged) is reported to Optuna as the penalty ``±PENALTY``: a valid,
bad score.

The study lives in an Optuna RDB storage (default: SQLite ``study.db`` in the
output directory), so a rerun of the same command continues it and several
processes, on one host (SQLite) or many (PostgreSQL/MySQL), share it. Every
process claims a trial (count, ``ask``, sample) under a lock on the SQLite file,
so the study ends with exactly the requested number of complete trials.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import signal
import socket
import stat
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import quadsmc.files.owned as owned
import quadsmc.files.targets as outputs
import quadsmc.results.files as result_files
import quadsmc.results.summary as results
from quadsmc.core import layout as L
from quadsmc.errors import ParameterError, UserError, check_keys, shown
from quadsmc.scenario.params import (
    ANGLE,
    MODE,
    NATURAL,
    NONNEG,
    ODD,
    POS,
    POS_INF,
    POSINT,
    SPECS,
    column,
    expand_name,
    format_value,
    parse_value,
    resolve,
    validate_table,
)
from quadsmc.study.definition import SweepDef, _with_cli

__all__ = ["TuneDef", "TuneParam", "Objective", "Constraint", "Scorer", "aggregate",
           "wilson_interval", "run_tune", "TuneInterrupted", "PENALTY", "SAMPLERS",
           "import_optuna"]

#: what a non-finite aggregate is reported as to Optuna (with the sign of "worst")
PENALTY = 1e30
SAMPLERS = ("auto", "tpe", "nsga2", "cmaes", "random")
AGGREGATES = ("mean", "median", "min", "max", "rate", "pN")
CHANNELS = L.CHANNELS
DEFAULT_POPULATION = 20


def import_optuna():
    """Optuna, quiet; a clear UserError (exit code 2) when it is not installed."""
    try:
        import optuna
    except ImportError:
        raise UserError("quadsweep tune needs Optuna: pip install 'quadsmc[tune]' "
                        "(or pip install optuna)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


# ---------------------------------------------------------------------------
# the metric columns and their aggregates
# ---------------------------------------------------------------------------
#: columns an objective or constraint may use: every kernel metric and success
METRIC_COLUMNS = tuple(L.METRIC_NAMES) + ("success",)
_BOOLEAN = ("success", "diverged")


def _closest(name: str, options) -> str:
    import difflib
    close = difflib.get_close_matches(name, list(options), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(close)}?" if close else ""


def metric_arrays(metrics: np.ndarray) -> dict[str, np.ndarray]:
    """{column: (N,) array} of a run's metric rows, with ``success`` (not
    diverged and every channel settled, as in sweep results)."""
    cols = {name: metrics[:, i] for i, name in enumerate(L.METRIC_NAMES)}
    settled = np.all([np.isfinite(cols[f"settle_time_{ch}"]) for ch in CHANNELS], axis=0)
    cols["success"] = (~(cols["diverged"] != 0) & settled).astype(np.float64)
    return cols


def _quantile(v: np.ndarray, q: float) -> float:
    """Linear-interpolation quantile (numpy's default) that keeps ±inf exact."""
    s = np.sort(v)
    pos = q * (s.size - 1)
    i = int(math.floor(pos))
    f = pos - i
    if f == 0 or i + 1 >= s.size or s[i] == s[i + 1]:
        return float(s[i])
    with np.errstate(invalid="ignore"):
        return float(s[i] + (s[i + 1] - s[i]) * f)


def aggregate(values: np.ndarray, how: str, worst: float = math.inf) -> float:
    """One number from a scenario set's values of a metric. NaN (a metric left
    undefined by a diverged scenario) counts as ``worst``; ``how`` is mean,
    median, min, max, rate (share of true values) or pN (N-th percentile)."""
    v = np.asarray(values, dtype=np.float64)
    v = np.where(np.isnan(v), worst, v)
    if how == "rate":
        return float(np.mean(v != 0))
    if how == "mean":
        with np.errstate(invalid="ignore"):
            out = float(np.mean(v))
    elif how == "median":
        out = _quantile(v, 0.5)
    elif how == "min":
        out = float(np.min(v))
    elif how == "max":
        out = float(np.max(v))
    else:
        out = _quantile(v, float(how[1:]) / 100.0)
    return worst if math.isnan(out) else out


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (95 % by default;
    :func:`quadsmc.results.summary.wilson`), NaN for ``n <= 0``."""
    lo, hi = results.wilson(k, n, z)
    return float(lo), float(hi)


def _parse_aggregate(where: str, how) -> str:
    if not isinstance(how, str):
        raise UserError(f"{where}.aggregate: expected text such as \"p95\", got {shown(how)}")
    how = how.strip().lower()
    if how in ("mean", "median", "min", "max", "rate"):
        return how
    m = re.fullmatch(r"p(\d+(?:\.\d+)?)", how)
    if m and 0 <= float(m.group(1)) <= 100:
        return "p" + m.group(1)
    raise UserError(f"{where}.aggregate: must be mean, median, min, max, rate or pN "
                    f"(N in 0..100, e.g. p95); got {shown(how)}")


def _parse_metric(where: str, metric) -> tuple[str, ...]:
    """A column, a pattern with * for the channel, or a list of columns."""
    if isinstance(metric, str):
        names = [metric.replace("*", ch) for ch in CHANNELS] if "*" in metric else [metric]
    elif isinstance(metric, list) and metric and all(isinstance(m, str) for m in metric):
        names = list(metric)
    else:
        raise UserError(f"{where}.metric: expected a column name (e.g. \"rms_e_late_roll\", "
                        f"\"tv_u_*\") or a list of them; got {shown(metric)}")
    for nm in names:
        if nm not in METRIC_COLUMNS:
            raise UserError(f"{where}.metric: {nm!r} is not a metric column{_closest(nm, METRIC_COLUMNS)}")
    return tuple(dict.fromkeys(names))


def _aggregate_label(metric: tuple[str, ...], aggregate: str) -> str:
    """``metric.aggregate`` (a pattern's label for several columns)."""
    m = metric[0] if len(metric) == 1 else _pattern_label(metric)
    return f"{m}.{aggregate}"


@dataclass(frozen=True)
class Objective:
    """An aggregate of a metric over the scenario set, to maximise or minimise.
    Several columns (a ``*`` pattern or a list) take each scenario's worst."""

    metric: tuple[str, ...]
    aggregate: str
    direction: str  # "minimize" | "maximize"

    @property
    def label(self) -> str:
        return _aggregate_label(self.metric, self.aggregate)

    @property
    def worst(self) -> float:
        return math.inf if self.direction == "minimize" else -math.inf

    def value(self, cols: Mapping[str, np.ndarray]) -> float:
        return _evaluate(cols, self.metric, self.aggregate, self.worst)

    def to_dict(self):
        return {"metric": list(self.metric), "aggregate": self.aggregate, "direction": self.direction}


@dataclass(frozen=True)
class Constraint:
    """``aggregate(metric) <= max`` (or ``>= min``): a candidate that breaks it is
    infeasible (Optuna's constraint handling; never the best)."""

    metric: tuple[str, ...]
    aggregate: str
    bound: float
    sense: str  # "max" | "min"

    @property
    def label(self) -> str:
        return _aggregate_label(self.metric, self.aggregate)

    def value(self, cols) -> float:
        worst = math.inf if self.sense == "max" else -math.inf
        return _evaluate(cols, self.metric, self.aggregate, worst)

    def violation(self, value: float) -> float:
        """<= 0 when met (Optuna's convention); finite."""
        d = value - self.bound if self.sense == "max" else self.bound - value
        return float(min(max(d, -PENALTY), PENALTY))

    def to_dict(self):
        return {"metric": list(self.metric), "aggregate": self.aggregate, self.sense: self.bound}


def _pattern_label(names: Sequence[str]) -> str:
    """tv_u_* for the four channels, tv_u_roll+pitch+yaw for some, else a+b."""
    m = [re.fullmatch(r"(.+)_(roll|pitch|yaw|alt)", n) for n in names]
    if all(m) and len({x.group(1) for x in m}) == 1:
        chs = [x.group(2) for x in m]
        return f"{m[0].group(1)}_" + ("*" if len(set(chs)) == len(CHANNELS) else "+".join(chs))
    return "+".join(names)


def _evaluate(cols, metric, how, worst) -> float:
    if len(metric) == 1:
        v = cols[metric[0]]
    else:
        stack = np.vstack([np.where(np.isnan(cols[m]), worst, cols[m]) for m in metric])
        v = stack.max(axis=0) if worst > 0 else stack.min(axis=0)
    return aggregate(v, how, worst)


def _parse_goal(where: str, spec, kind: str):
    if not isinstance(spec, Mapping):
        raise UserError(f"{where}: expected a table with metric and aggregate")
    keys = {"metric", "aggregate", "direction"} if kind == "objective" else {"metric", "aggregate", "max", "min"}
    check_keys(where, spec, keys)
    for k in ("metric", "aggregate"):
        if k not in spec:
            raise UserError(f"{where}: missing key '{k}'")
    metric = _parse_metric(where, spec["metric"])
    how = _parse_aggregate(where, spec["aggregate"])
    if how == "rate" and not all(m in _BOOLEAN for m in metric):
        raise UserError(f"{where}: aggregate 'rate' is the share of true values; it applies to "
                        f"success or diverged, not {', '.join(metric)}")
    if kind == "objective":
        direction = spec.get("direction")
        if direction not in ("minimize", "maximize"):
            raise UserError(f"{where}.direction: must be \"minimize\" or \"maximize\"; got {shown(direction)}")
        return Objective(metric, how, direction)
    if ("max" in spec) == ("min" in spec):
        raise UserError(f"{where}: give exactly one bound, max or min")
    sense = "max" if "max" in spec else "min"
    bound = spec[sense]
    if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound):
        raise UserError(f"{where}.{sense}: expected a finite number; got {shown(bound)}")
    return Constraint(metric, how, float(bound), sense)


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

    @property
    def names(self) -> list[str]:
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


# ---------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "trials", "seed", "sampler", "population", "params",
             "scenarios", "objectives", "constraints", "validation"}
_VALIDATION_KEYS = {"n", "seed", "max_candidates"}


def _whole(where, v, minimum):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise UserError(f"{where}: must be a whole number >= {minimum}; got {shown(v)}")
    return v


@dataclass(frozen=True)
class TuneDef:
    """A tuning study: what to tune, on which scenarios, for which objectives."""

    name: str
    params: tuple[TuneParam, ...]
    scenarios: SweepDef
    objectives: tuple[Objective, ...]
    constraints: tuple[Constraint, ...] = ()
    trials: int = 50
    seed: int = 0
    sampler: str = "auto"
    population: int = DEFAULT_POPULATION
    validation_n: int | None = None
    validation_seed: int | None = None
    max_candidates: int = 8
    description: str = ""

    def __post_init__(self):
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", self.name):
            raise UserError(f"name: use letters, digits, '_', '-' or '.'; got {self.name!r}")
        if not self.objectives:
            raise UserError("objectives: give at least one [[objectives]] entry "
                            "(metric, aggregate, direction)")
        if not self.params:
            raise UserError("params: name at least one parameter to tune")
        if self.sampler not in SAMPLERS:
            raise UserError(f"sampler: must be one of {', '.join(SAMPLERS)}; got {self.sampler!r}")
        if self.sampler == "cmaes" and len(self.objectives) > 1:
            raise UserError("sampler: cmaes optimises one objective; use nsga2 or tpe for several")
        if self.validation_seed is not None and self.validation_seed == self.scenarios.seed:
            raise UserError("validation.seed: must differ from scenarios.seed (held-out scenarios)")
        tuned = [n for p in self.params for n in p.names]
        seen = set()
        for n in tuned:
            if n in seen:
                raise ParameterError(n, "is tuned twice")
            seen.add(n)
        varied = set(self.scenarios.varied_names)
        both = [n for n in tuned if n in varied]
        if both:
            raise ParameterError(both[0], "is both tuned ([params]) and varied ([scenarios.vary])")

    # -- sizes --------------------------------------------------------------
    @property
    def directions(self) -> list[str]:
        return [o.direction for o in self.objectives]

    @property
    def sampler_kind(self) -> str:
        if self.sampler == "auto":
            return "tpe" if len(self.objectives) == 1 else "nsga2"
        return self.sampler

    def validation_def(self, n: int | None = None, seed: int | None = None) -> SweepDef:
        """The held-out scenario set: the same distributions, another seed."""
        s = self.validation_seed if seed is None else seed
        s = self.scenarios.seed + 1 if s is None else s
        if s == self.scenarios.seed:
            raise UserError("validation seed: must differ from scenarios.seed (held-out scenarios)")
        n = n or self.validation_n or self.scenarios.n
        d = self.scenarios.to_dict()
        d.update(name=f"{self.name}-validation", n=n, seed=s)
        return SweepDef.from_dict(d, source="validation")

    # -- (de)serialisation ---------------------------------------------------
    def to_dict(self) -> dict:
        return {"name": self.name, "params": [p.to_dict() for p in self.params],
                "scenarios": {**self.scenarios.to_dict(), "description": ""},
                "objectives": [o.to_dict() for o in self.objectives],
                "constraints": [c.to_dict() for c in self.constraints],
                "seed": int(self.seed), "sampler": self.sampler_kind,
                "population": int(self.population)}

    @property
    def digest(self) -> str:
        """What fixes the trials: everything but the trial count and validation."""
        return hashlib.sha256(result_files.dumps(self.to_dict()).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "tune", overrides: Sequence[str] = (),
                  seed: int | None = None, sampler: str | None = None) -> TuneDef:
        if not isinstance(data, Mapping):
            raise UserError(f"{source}: expected a table of keys")
        check_keys(source, data, _TOP_KEYS)
        for key in ("name", "params", "scenarios"):
            if key not in data:
                raise UserError(f"{source}: missing key '{key}'")
        if "objectives" not in data or not data["objectives"]:
            raise UserError(f"{source}: objectives: give at least one [[objectives]] entry "
                            "(metric, aggregate, direction)")
        params = data["params"]
        if not isinstance(params, Mapping) or not params:
            raise UserError(f"{source}: [params] must name at least one parameter to tune")
        parsed = _join_exponents([_parse_param(k, v) for k, v in params.items()])
        from quadsmc.scenario.params import parse_assignments
        tuned = {n for p in parsed for n in p.names}
        for nm, v in parse_assignments(overrides).items():
            if nm in tuned:     # as a sweep refuses a parameter both fixed and varied
                raise ParameterError(nm, "is tuned ([params]) and also set by --set or --params; "
                                         f"tune it or set it, not both (got {format_value(SPECS[nm], v)})")
        sc = data["scenarios"]
        if not isinstance(sc, Mapping):
            raise UserError(f"{source}: [scenarios] must be a table (name, n, seed, [base], [vary])")
        sc = dict(sc)
        sc.setdefault("name", f"{data['name']}-scenarios")
        scen = SweepDef.from_dict(_with_cli(sc, None, None, overrides), source=f"{source}: scenarios")
        objs = data["objectives"]
        if not isinstance(objs, list):
            raise UserError(f"{source}: objectives: expected [[objectives]] tables")
        objectives = tuple(_parse_goal(f"objectives[{i}]", o, "objective") for i, o in enumerate(objs))
        labels = [o.label for o in objectives]
        if len(set(labels)) != len(labels):
            raise UserError(f"{source}: objectives: {labels} names one objective twice")
        cons = data.get("constraints", [])
        if not isinstance(cons, list):
            raise UserError(f"{source}: constraints: expected [[constraints]] tables")
        constraints = tuple(_parse_goal(f"constraints[{i}]", c, "constraint") for i, c in enumerate(cons))
        val = data.get("validation", {})
        if not isinstance(val, Mapping) or set(val) - _VALIDATION_KEYS:
            raise UserError(f"{source}: [validation] takes {', '.join(sorted(_VALIDATION_KEYS))}")
        samp = data.get("sampler", "auto") if sampler is None else sampler
        return cls(
            name=str(data["name"]), params=tuple(parsed), scenarios=scen,
            objectives=objectives, constraints=constraints,
            trials=_whole(f"{source}: trials", data.get("trials", 50), 1),
            seed=_whole(f"{source}: seed", data.get("seed", 0) if seed is None else seed, 0),
            sampler=samp if isinstance(samp, str) else repr(samp),
            population=_whole(f"{source}: population", data.get("population", DEFAULT_POPULATION), 2),
            validation_n=_whole("validation.n", val["n"], 1) if "n" in val else None,
            validation_seed=_whole("validation.seed", val["seed"], 0) if "seed" in val else None,
            max_candidates=_whole("validation.max_candidates", val.get("max_candidates", 8), 1),
            description=str(data.get("description", "")))

    @classmethod
    def from_toml(cls, path: Path, overrides: Sequence[str] = (), seed: int | None = None,
                  sampler: str | None = None) -> TuneDef:
        import quadsmc.files.targets as outputs
        data = outputs.read_toml(path)
        return cls.from_dict(data, source=str(path), overrides=overrides, seed=seed, sampler=sampler)

    @classmethod
    def load(cls, source: str | Path, overrides: Sequence[str] = (), seed: int | None = None,
             sampler: str | None = None) -> TuneDef:
        """A shipped tuning definition by name (``"tune"``) or a file: a ``Path``,
        or text holding a ``/`` or ending in ``.toml`` (:func:`quadsmc.study.catalog.resolve`)."""
        import quadsmc.study.catalog as catalog
        where = source if isinstance(source, Path) else catalog.resolve(source, kind="tune")
        if isinstance(where, Path):
            return cls.from_toml(where, overrides=overrides, seed=seed, sampler=sampler)
        return cls.from_dict(catalog.read(where), source=f"{where} (shipped)", overrides=overrides,
                             seed=seed, sampler=sampler)


# ---------------------------------------------------------------------------
# scoring a candidate
# ---------------------------------------------------------------------------
def _raw_table(defn: SweepDef) -> np.ndarray:
    """The scenario set's rows before the derived columns are filled, so that a
    tuned observer pole still sets k1 and k2."""
    values, row = defn.checked_values()
    t = np.tile(row, (defn.n_total, 1))
    for nm, col in values.items():
        t[:, column(nm)] = col
    return t


@dataclass
class Score:
    values: list[float]           # objective values as told to Optuna (finite)
    raw: dict[str, float]         # every aggregate (objectives, constraints, summaries)
    violations: list[float]       # per constraint, <= 0 when met
    invalid: str = ""             # a rule broken by these gains (no run)
    kernel_seconds: float = 0.0
    n: int = 0
    successes: int = 0

    @property
    def feasible(self) -> bool:
        return not self.invalid and all(v <= 0 for v in self.violations)


def _summaries(cols) -> dict[str, float]:
    """Per-trial aggregates kept in the trials table, quantiles over finite values."""
    out = {"success.rate": float(np.mean(cols["success"])),
           "diverged.rate": float(np.mean(cols["diverged"] != 0))}
    for m in ("rms_e_late", "tv_u", "rms_u"):
        for ch in CHANNELS:
            v = cols[f"{m}_{ch}"]
            v = v[np.isfinite(v)]
            out[f"{m}_{ch}.p50"] = float(np.median(v)) if v.size else math.nan
    v = cols["sat_fraction"]
    v = v[np.isfinite(v)]
    out["sat_fraction.p95"] = float(np.quantile(v, 0.95)) if v.size else math.nan
    return out


class Scorer:
    """Scores candidate gains on one fixed scenario set (common random numbers)."""

    def __init__(self, tdef: TuneDef, scenarios: SweepDef | None = None,
                 n_threads: int | None = None):
        self.tdef = tdef
        self.defn = scenarios or tdef.scenarios
        self.raw = _raw_table(self.defn)
        self.n_threads = n_threads
        #: the option loops every trial runs on (simulate.option_paths):
        #: the scenario set's, widened by check_ranges to what the tuned
        #: ranges can reach, so the trials share one compiled specialisation
        self.paths = None

    def table(self, columns: Mapping[str, float]) -> np.ndarray:
        t = self.raw.copy()
        for nm, v in columns.items():
            t[:, column(nm)] = v
        resolve(t)
        validate_table(t)
        return t

    def check_ranges(self) -> None:
        """Each tuned range's ends (each choice) must give valid scenario rows, the
        other parameters at their base values; a lone p or q must keep 1 < p/q < 2
        over its whole range. Also gathers :attr:`paths` from those tables."""
        from quadsmc.core.blocked import union
        from quadsmc.engine.runner import option_paths
        mask = option_paths(self.table({}))

        def checked(cols):
            nonlocal mask
            mask = union(mask, option_paths(self.table(cols)))
        for p in self.tdef.params:
            if p.kind in ("odd", "choices") and re.fullmatch(r"gain\.[^.]+\.[pq]", p.name):
                for v in _values_of(p) if p.kind == "odd" else p.choices:
                    try:
                        checked(p.columns(v))
                    except ParameterError as exc:
                        raise ParameterError(p.name, f"value {v} of the range breaks a rule: "
                                                     f"{str(exc)}") from None
                continue
            for v in p.corners():
                try:
                    checked(p.columns(v))
                except ParameterError as exc:
                    raise ParameterError(p.name, f"{'choice' if p.kind in ('choices', 'pq') else 'range end'} "
                                                 f"{v} breaks a rule: {str(exc)}") from None
        self.paths = mask

    def score(self, columns: Mapping[str, float]) -> Score:
        from quadsmc.core.blocked import union
        from quadsmc.engine.runner import option_paths, run_table
        tdef = self.tdef
        try:
            t = self.table(columns)
        except ParameterError as exc:
            pen = [-PENALTY if o.direction == "maximize" else PENALTY for o in tdef.objectives]
            return Score(pen, {}, [PENALTY] * len(tdef.constraints), invalid=str(exc))
        paths = self.paths
        if paths is not None:   # a trial outside the gathered set widens it, never fails
            paths = union(paths, option_paths(t))
        t0 = time.perf_counter()
        metrics = run_table(t, n_threads=self.n_threads, validate=False, paths=paths).metrics
        k = time.perf_counter() - t0
        cols = metric_arrays(metrics)
        raw = _summaries(cols)
        values = []
        for o in tdef.objectives:
            v = o.value(cols)
            raw[o.label] = v
            values.append(v if math.isfinite(v) else (PENALTY if v > 0 else -PENALTY))
        viol = []
        for c in tdef.constraints:
            v = c.value(cols)
            raw[c.label] = v
            viol.append(c.violation(v))
        return Score(values, raw, viol, kernel_seconds=k, n=len(t),
                     successes=int(cols["success"].sum()))


# ---------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------
class TuneInterrupted(KeyboardInterrupt):
    """SIGTERM during a tuning (SIGINT gives KeyboardInterrupt)."""


def _on_sigterm(signum, frame):
    raise TuneInterrupted()


def _mask(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - only for printing
        return url


def sqlite_path(url: str) -> Path | None:
    m = re.match(r"sqlite:///(.+)$", url)
    return Path(m.group(1)) if m and m.group(1) != ":memory:" else None


def open_storage(url: str):
    """An Optuna RDB storage, or a UserError (exit 2) naming the URL."""
    optuna = import_optuna()
    path = sqlite_path(url)
    if url.startswith("sqlite") and path is not None and not path.parent.is_dir():
        raise UserError(f"--storage {_mask(url)}: cannot open (no directory {path.parent})")
    kw = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    before = _sqlite_files(url)
    for attempt in range(3):
        try:
            # under the SQLite lock: two processes creating the tables at once collide
            with _claim_lock(url):
                st = optuna.storages.RDBStorage(url, engine_kwargs=kw)
                if url.startswith("sqlite"):
                    _sqlite_wal(st)
                return st
        except Exception as exc:  # sqlalchemy and drivers raise many kinds
            if "IntegrityError" in type(exc).__name__ + str(exc) and attempt < 2:
                time.sleep(1.0)   # another host created the schema meanwhile: retry
                continue
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            _remove_new_files(url, before)      # refused: its lock and database go too
            raise UserError(f"--storage {_mask(url)}: cannot open ({msg[:160]})") from None


def _sqlite_files(url: str) -> set[Path]:
    """The files of a SQLite storage (database, journals, claim lock) that exist now."""
    path = sqlite_path(url)
    if path is None:
        return set()
    return {p for p in (path, *(Path(f"{path}{s}") for s in ("-wal", "-shm", "-journal", ".lock")))
            if os.path.lexists(p)}


def _remove_new_files(url: str, before: set[Path]) -> None:
    """Remove the SQLite files this run created (a refused run leaves none)."""
    for p in _sqlite_files(url) - before:
        with contextlib.suppress(OSError):
            p.unlink()


def storage_error(exc: BaseException, url: str) -> UserError:
    """A storage failure (SQLite full or read-only, a database gone away) as one
    line naming the database and the reason; the finished trials stay."""
    from quadsmc.errors import disk_reason
    path = sqlite_path(url)
    where = str(path) if path is not None else f"--storage {_mask(url)}"
    cause = exc
    while cause.__cause__ is not None or getattr(cause, "orig", None) is not None:
        cause = getattr(cause, "orig", None) or cause.__cause__
    reason = disk_reason(cause) if isinstance(cause, OSError) else \
        " ".join(str(cause).split())[:160] or type(cause).__name__
    return UserError(f"{where}: the study storage failed ({reason}); the finished trials are "
                     "kept: fix that (free some space, make it writable) and run the same "
                     "command again")


@contextlib.contextmanager
def _storage_errors(url: str):
    """Optuna's and SQLAlchemy's errors as :func:`storage_error`."""
    optuna = import_optuna()
    import sqlite3

    from sqlalchemy.exc import SQLAlchemyError
    try:
        yield
    except (optuna.exceptions.StorageInternalError, SQLAlchemyError, sqlite3.Error) as exc:
        raise storage_error(exc, url) from None


def _sqlite_wal(storage) -> None:
    """Write-ahead log, synced at checkpoints: a trial's few small transactions then
    cost well under a millisecond each instead of an fsync each (still safe for
    several processes of one host; a power cut can lose the last trials only)."""
    from sqlalchemy import event, text

    def pragmas(conn, _record):
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()
    event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()          # reconnect with the pragmas
    with storage.engine.connect() as c:
        c.execute(text("SELECT 1"))


class _Deferred:
    """Hold SIGINT/SIGTERM during a storage transaction (claiming or finishing a
    trial), then raise: a trial is never left half-claimed, without its process."""

    def __enter__(self):
        self.got, self.old = None, {}
        for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
            if sig is None:
                continue
            with contextlib.suppress(ValueError):    # not the main thread: nothing to defer
                self.old[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, signum, frame):
        self.got = signum

    def __exit__(self, exc_type, *exc):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        if self.got is not None and exc_type is None:
            handler = self.old.get(self.got)
            if callable(handler) and self.got == signal.SIGINT:
                handler(self.got, None)     # the handler held back decides (the CLI's counts)
                return False
            raise TuneInterrupted() if self.got != signal.SIGINT else KeyboardInterrupt()
        return False


@contextlib.contextmanager
def _claim_lock(url: str):
    """Serialise claiming trials between the processes sharing one SQLite file
    (they are on one host: SQLite over a network file system is unsafe)."""
    path = sqlite_path(url)
    if path is None:
        yield
        return
    import fcntl
    lock = f"{path}.lock"
    try:       # never through a link, never blocking on a FIFO put at its name
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_NONBLOCK", 0), 0o666)
    except OSError as exc:
        raise UserError(f"{lock}: cannot open the study's claim lock ({exc.strerror})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise UserError(f"{lock}: is not a regular file; quadsmc uses it as the study's claim "
                        "lock (move it away)")
    with os.fdopen(fd, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _native_constraints(optuna) -> bool:
    return hasattr(optuna.trial.Trial, "set_constraint")


def make_sampler(tdef: TuneDef, seed: int, optuna):
    kind = tdef.sampler_kind

    def constraints(trial):
        return trial.user_attrs.get("score", {}).get("constraints",
                                                     [PENALTY] * len(tdef.constraints))
    # Optuna >= 5 reads the constraints a trial sets (Trial.set_constraint) itself
    cf = constraints if tdef.constraints and not _native_constraints(optuna) else None
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constraints_func=cf,
                                          n_startup_trials=10)
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=tdef.population,
                                             constraints_func=cf)
    if kind == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise UserError("sampler cmaes needs the cmaes package: pip install 'quadsmc[tune]'") from None
        return optuna.samplers.CmaEsSampler(
            seed=seed, warn_independent_sampling=False,
            independent_sampler=optuna.samplers.RandomSampler(seed=seed))
    return optuna.samplers.RandomSampler(seed=seed)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_stale_trials(study, optuna, locked: bool = False) -> int:
    """Mark FAIL the running trials of dead processes of this host (a killed run).
    Under the SQLite claim lock, a running trial without its process was killed
    in the middle of being claimed (live claims finish before the lock is let go)."""
    host = socket.gethostname()
    n = 0
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        proc = t.user_attrs.get("process")
        dead = (proc is None and locked) or (
            proc is not None and proc.get("host") == host and not _pid_alive(int(proc.get("pid", -1))))
        if dead:
            study.tell(t.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
            n += 1
    return n


def load_study(tdef: TuneDef, storage, optuna):
    """Create the study, or load it and check it holds this very definition."""
    dirs = [optuna.study.StudyDirection.MAXIMIZE if d == "maximize" else
            optuna.study.StudyDirection.MINIMIZE for d in tdef.directions]
    study = optuna.create_study(storage=storage, study_name=tdef.name, directions=dirs,
                                load_if_exists=True)
    stored = study.user_attrs.get("quadsmc_digest")
    if stored is None:
        study.set_user_attr("quadsmc_digest", tdef.digest)
        study.set_user_attr("quadsmc_definition", json.loads(result_files.dumps(tdef.to_dict())))
    elif stored != tdef.digest:
        raise UserError(f"study '{tdef.name}' in this storage holds a different tuning definition "
                        "(parameters, scenarios, objectives, sampler or seed differ); "
                        "pass another --out or --storage")
    if [d.name.lower() for d in study.directions] != tdef.directions:
        raise UserError(f"study '{tdef.name}' in this storage has other objective directions")
    return study


@dataclass
class Timing:
    """Where this process's time went. ``search``: the trial loop; ``wall``: the
    whole run (set at the end; validation and figures included)."""

    trials: int = 0
    kernel: float = 0.0       # run_table of the trials
    optuna: float = 0.0       # counting, ask (sampling), tell, attributes: storage included
    evaluate: float = 0.0     # table building, aggregates (outside the kernel)
    io: float = 0.0           # trials.parquet, figures, best.toml, validation.csv
    wall: float = 0.0
    search: float = 0.0

    def line(self) -> str:
        w = self.wall or 1e-12
        s = self.search or w
        other = max(0.0, w - self.kernel - self.optuna - self.evaluate - self.io)
        return (f"time: {self.trials} trials here, search {s:.1f} s (kernel {self.kernel / s:.1%}, "
                f"Optuna {self.optuna / s:.1%}, scoring {self.evaluate / s:.1%}); whole run "
                f"{w:.1f} s: kernel {self.kernel / w:.1%}, Optuna {self.optuna / w:.1%}, "
                f"I/O {self.io / w:.1%}, other (validation, setup) {other / w:.1%}")


def optimize(tdef: TuneDef, study, scorer: Scorer, url: str, n_trials: int, optuna,
             progress: Callable[[str], None] | None = None, timing: Timing | None = None) -> Timing:
    """Run trials until the study holds ``n_trials`` complete ones (counting those
    of other processes). Ctrl-C / SIGTERM: the running trial is marked FAIL and
    the interrupt propagates; finished trials stay in the storage."""
    TS = optuna.trial.TrialState
    timing = timing or Timing()
    dists = {p.name: p.distribution(optuna) for p in tdef.params}
    host, pid = socket.gethostname(), os.getpid()
    old = None
    if hasattr(signal, "SIGTERM"):
        try:
            old = signal.signal(signal.SIGTERM, _on_sigterm)
        except ValueError:  # not the main thread
            old = None
    t_start = time.perf_counter()
    trial = None
    try:
        while True:
            t0 = time.perf_counter()
            with _Deferred(), _claim_lock(url):
                trials = study.get_trials(deepcopy=False)
                busy = sum(t.state in (TS.COMPLETE, TS.RUNNING) for t in trials)
                if busy >= n_trials:
                    break
                # reseeded per trial number: the same seed and definition repeat the
                # trials, and a resumed or parallel study continues the sequence
                study.sampler = make_sampler(tdef, tdef.seed * 1_000_003 + len(trials), optuna)
                trial = study.ask(dists)
                trial.set_user_attr("process", {"host": host, "pid": pid})
            t1 = time.perf_counter()
            columns = {}
            for p in tdef.params:
                columns.update(p.columns(trial.params[p.name]))
            s = scorer.score(columns)
            t2 = time.perf_counter()
            with _Deferred(), _claim_lock(url):
                # one attribute write: each is a storage transaction
                trial.set_user_attr("score", {
                    "aggregates": json.loads(result_files.dumps(s.raw)), "constraints": s.violations,
                    "kernel_seconds": s.kernel_seconds, "score_seconds": t2 - t1,
                    "invalid": s.invalid})
                if _native_constraints(optuna):
                    for c, v in zip(tdef.constraints, s.violations):
                        trial.set_constraint(c.label, v)
                values = s.values
                if tdef.constraints and not s.feasible and tdef.sampler_kind in ("cmaes", "random"):
                    values = [-PENALTY if o.direction == "maximize" else PENALTY
                              for o in tdef.objectives]
                study.tell(trial, values)
                done_number = trial.number
                trial = None
            t3 = time.perf_counter()
            timing.trials += 1
            timing.kernel += s.kernel_seconds
            timing.evaluate += (t2 - t1) - s.kernel_seconds
            timing.optuna += (t1 - t0) + (t3 - t2)
            if progress:
                progress(f"trial {done_number}: " + ", ".join(
                    f"{o.label} = {_fmt(s.raw.get(o.label, math.nan))}" for o in tdef.objectives)
                    + ("" if s.feasible else " (infeasible)"))
    except KeyboardInterrupt:
        if trial is not None:
            with contextlib.suppress(Exception):
                study.tell(trial, state=TS.FAIL, skip_if_finished=True)
        raise
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
        timing.wall += time.perf_counter() - t_start
    return timing


def _fmt(x) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    if isinstance(x, float) and abs(x) >= PENALTY:
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"


# ---------------------------------------------------------------------------
# after the search: trials table, best, Pareto set
# ---------------------------------------------------------------------------
def trials_frame(tdef: TuneDef, study, optuna):
    """One row per trial: number, state, parameters (as tuned; p and q apart),
    objective values, aggregates, feasibility, timings, process."""
    import pandas as pd
    rows = []
    for t in study.get_trials(deepcopy=False):
        r = {"number": t.number, "state": t.state.name}
        for p in tdef.params:
            if p.name in t.params:
                r.update(p.report(t.params[p.name]))
        vals = t.values if t.values is not None else [math.nan] * len(tdef.objectives)
        for o, v in zip(tdef.objectives, vals):
            r[f"value:{o.label}"] = float(v)
        sc = t.user_attrs.get("score", {})
        for o in tdef.objectives:    # every row has every aggregate column
            r.setdefault(o.label, math.nan)
        for k, v in sc.get("aggregates", {}).items():
            r[k] = float(v)
        viol = sc.get("constraints", [])
        r["feasible"] = bool(t.state.name == "COMPLETE" and not sc.get("invalid")
                             and all(v <= 0 for v in viol))
        r["invalid"] = sc.get("invalid", "")
        r["kernel_seconds"] = float(sc.get("kernel_seconds", math.nan))
        r["trial_seconds"] = (t.duration.total_seconds() if t.duration is not None else math.nan)
        proc = t.user_attrs.get("process", {})
        r["host"] = str(proc.get("host", ""))
        r["pid"] = int(proc.get("pid", -1))
        rows.append(r)
    df = pd.DataFrame(rows, columns=None if rows else _trial_columns(tdef))
    for p in tdef.params:   # modes as labels: one dtype per column
        for name in p.report(p.corners()[0]):
            if name in df.columns and df[name].map(lambda v: isinstance(v, str)).any():
                df[name] = df[name].astype("string")
    return df


def _trial_columns(tdef: TuneDef) -> list[str]:
    """The columns of :func:`trials_frame`, for a study with no trial yet."""
    cols = ["number", "state"]
    for p in tdef.params:
        cols += list(p.report(p.corners()[0]))
    cols += [f"value:{o.label}" for o in tdef.objectives] + [o.label for o in tdef.objectives]
    return cols + ["feasible", "invalid", "kernel_seconds", "trial_seconds", "host", "pid"]


def _dominates(a, b, signs) -> bool:
    better = False
    for x, y, s in zip(a, b, signs):
        if s * x > s * y:
            return False
        if s * x < s * y:
            better = True
    return better


def best_trials(tdef: TuneDef, df) -> tuple[list[int], bool]:
    """Numbers of the best trial (one objective) or the Pareto-optimal ones, among
    the feasible complete trials (or, if none is feasible, the least infeasible),
    and whether they are feasible."""
    done = df[df["state"] == "COMPLETE"]
    if done.empty:
        return [], False
    feas = done[done["feasible"]]
    feasible = not feas.empty
    pool = feas if feasible else done
    cols = [f"value:{o.label}" for o in tdef.objectives]
    signs = [1 if o.direction == "minimize" else -1 for o in tdef.objectives]
    if not feasible and tdef.constraints:
        v = np.zeros(len(pool))
        for c in tdef.constraints:
            if c.label in pool.columns:
                v += np.maximum([c.violation(x) for x in pool[c.label].to_numpy(float)], 0)
        pool = pool[v == v.min()]
    vals = pool[cols].to_numpy(float)
    nums = pool["number"].to_numpy()
    if len(cols) == 1:
        s = signs[0]
        i = int(np.argmin(s * vals[:, 0]))  # first of the ties: the earliest trial
        return [int(nums[i])], feasible
    front = [int(nums[i]) for i in range(len(vals))
             if not any(_dominates(vals[j], vals[i], signs) for j in range(len(vals)) if j != i)]
    # best.toml: the front's best on the first objective (then the next ones)
    order = sorted(front, key=lambda k: tuple(s * vals[list(nums).index(k), j]
                                              for j, s in enumerate(signs)))
    return order, feasible


def candidate_columns(tdef: TuneDef, row) -> dict[str, float]:
    """{expanded name: value} of one trials-table row."""
    out = {}
    for p in tdef.params:
        if p.kind == "pq":
            pp, qq = p.name.split("/")
            out.update(p.columns(f"{int(row[pp])}/{int(row[qq])}"))
        else:
            out.update(p.columns(row[p.name]))
    return out


def candidate_report(tdef: TuneDef, row) -> dict[str, float | str]:
    out = {}
    for p in tdef.params:
        if p.kind == "pq":
            pp, qq = p.name.split("/")
            out.update({pp: int(row[pp]), qq: int(row[qq])})
        else:
            out.update(p.report(row[p.name]))
    return out


def default_report(tdef: TuneDef) -> dict[str, float | str]:
    """The untuned values of the tuned parameters (defaults, --params, --set, base)."""
    base = tdef.scenarios.base_row()
    resolve(base[None, :])
    out = {}
    for p in tdef.params:
        for pat in (p.name.split("/") if p.kind == "pq" else [p.name]):
            nm = expand_name(pat)[0]
            spec = SPECS[nm]
            v = float(base[column(nm)])
            out[pat] = format_value(spec, v) if spec.kind == MODE else v
    return out


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def history_figure(tdef: TuneDef, df, defaults: Mapping[str, float], path_stem: Path,
                   fmt=("png",)) -> list[Path]:
    plt = _plt()
    k = len(tdef.objectives)
    fig, axes = plt.subplots(k, 1, figsize=(7, 2.8 * k), squeeze=False, sharex=True)
    done = df[df["state"] == "COMPLETE"]
    for ax, o in zip(axes[:, 0], tdef.objectives):
        col = f"value:{o.label}"
        v = done[col].to_numpy(float)
        ok = np.abs(v) < PENALTY
        feas = done["feasible"].to_numpy(bool)
        num = done["number"].to_numpy()
        ax.scatter(num[ok & feas], v[ok & feas], s=12, label="trial")
        if (ok & ~feas).any():
            ax.scatter(num[ok & ~feas], v[ok & ~feas], s=12, facecolors="none",
                       edgecolors="tab:gray", label="infeasible")
        if (~ok).any():
            top = np.nanmax(v[ok]) if ok.any() else 0.0
            if o.direction == "maximize":
                top = np.nanmin(v[ok]) if ok.any() else 0.0
            ax.scatter(num[~ok], np.full((~ok).sum(), top), marker="x", color="tab:red",
                       s=14, label="not finite (penalty)")
        if len(tdef.objectives) == 1 and (ok & feas).any():
            s = 1 if o.direction == "minimize" else -1
            vv = np.where(ok & feas, s * v, np.inf)
            ax.step(num, s * np.minimum.accumulate(vv), where="post", color="tab:orange",
                    label="best so far")
        if o.label in defaults and math.isfinite(defaults[o.label]):
            ax.axhline(defaults[o.label], color="k", ls="--", lw=0.8, label="default gains")
        ax.set_ylabel(f"{o.label}\n({o.direction})", fontsize=8)
        if o.metric[0] not in _BOOLEAN and ok.any() and np.nanmin(np.abs(v[ok])) > 0 \
                and np.nanmax(v[ok]) / max(np.nanmin(v[ok]), 1e-300) > 100:
            ax.set_yscale("log")
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("trial")
    fig.suptitle(f"tuning '{tdef.name}': optimisation history", fontsize=10)
    from quadsmc.figures.plots import save_figure
    fig.tight_layout()
    return save_figure(fig, path_stem, fmt)


def pareto_figure(tdef: TuneDef, df, front: list[int], defaults: Mapping[str, float],
                  path_stem: Path, fmt=("png",)) -> list[Path]:
    plt = _plt()
    objs = tdef.objectives
    pairs = [(i, j) for i in range(len(objs)) for j in range(i + 1, len(objs))]
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.5 * len(pairs), 4.3), squeeze=False)
    done = df[df["state"] == "COMPLETE"]
    for ax, (i, j) in zip(axes[0], pairs):
        x = done[f"value:{objs[i].label}"].to_numpy(float)
        y = done[f"value:{objs[j].label}"].to_numpy(float)
        ok = (np.abs(x) < PENALTY) & (np.abs(y) < PENALTY)
        feas = done["feasible"].to_numpy(bool)
        ax.scatter(x[ok & feas], y[ok & feas], s=12, color="tab:blue", alpha=0.6, label="trial")
        if (ok & ~feas).any():
            ax.scatter(x[ok & ~feas], y[ok & ~feas], s=12, facecolors="none",
                       edgecolors="tab:gray", label="infeasible")
        on = done["number"].isin(front).to_numpy() & ok
        order = np.argsort(x[on])
        ax.plot(x[on][order], y[on][order], "o-", color="tab:orange", ms=5, lw=1,
                label="Pareto-optimal")
        dx, dy = defaults.get(objs[i].label, math.nan), defaults.get(objs[j].label, math.nan)
        if math.isfinite(dx) and math.isfinite(dy):
            ax.scatter([dx], [dy], marker="*", s=180, color="k", zorder=5, label="default gains")
        ax.set_xlabel(f"{objs[i].label} ({objs[i].direction})")
        ax.set_ylabel(f"{objs[j].label} ({objs[j].direction})")
        for axis, lab, vals in (("x", objs[i], x), ("y", objs[j], y)):
            v = vals[ok]
            if lab.metric[0] not in _BOOLEAN and v.size and v.min() > 0 and v.max() / v.min() > 100:
                (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"tuning '{tdef.name}': Pareto front on the tuning scenarios", fontsize=10)
    from quadsmc.figures.plots import save_figure
    fig.tight_layout()
    return save_figure(fig, path_stem, fmt)


# ---------------------------------------------------------------------------
# validation on held-out scenarios
# ---------------------------------------------------------------------------
def validate_candidates(tdef: TuneDef, candidates: list[tuple[str, int | None, dict]],
                        tuning_scores: Mapping[str, Score], vdef: SweepDef,
                        n_threads=None):
    """Each candidate ({expanded name: value}, or {} for the defaults) on the
    held-out scenarios: success with its 95 % Wilson interval, each objective on
    both sets and the gap (held-out − tuning)."""
    import pandas as pd
    scorer = Scorer(tdef, vdef, n_threads=n_threads)
    rows = []
    for label, number, cols in candidates:
        held = scorer.score(cols)
        tune = tuning_scores[label]
        r = {"candidate": label, "trial": -1 if number is None else number}
        for tag, s in (("tuning", tune), ("held_out", held)):
            lo, hi = wilson_interval(s.successes, s.n)
            r[f"{tag}_n"] = s.n
            r[f"{tag}_success"] = s.successes
            r[f"{tag}_success_rate"] = s.successes / s.n if s.n else math.nan
            r[f"{tag}_success_lo95"] = lo
            r[f"{tag}_success_hi95"] = hi
        for o in tdef.objectives:
            a, b = tune.raw.get(o.label, math.nan), held.raw.get(o.label, math.nan)
            r[f"tuning:{o.label}"] = a
            r[f"held_out:{o.label}"] = b
            with np.errstate(invalid="ignore"):
                r[f"gap:{o.label}"] = b - a
        for c in tdef.constraints:
            r[f"held_out:{c.label}"] = held.raw.get(c.label, math.nan)
        for key in ("tv_u_roll.p50", "rms_u_roll.p50", "rms_e_late_roll.p50"):
            r[f"held_out:{key}"] = held.raw.get(key, math.nan)
        rows.append(r)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------
# the whole command
# ---------------------------------------------------------------------------
@dataclass
class TuneResult:
    out: Path
    trials: object          # DataFrame
    best: list[int]
    feasible: bool
    validation: object | None
    timing: Timing
    files: list[Path] = field(default_factory=list)


def _scenario_toml(defn: SweepDef, path: Path) -> Path:
    """The scenario set as a sweep file (``quadsweep run`` reproduces the rows)."""
    d = defn.to_dict()

    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        v = float(v)
        if not math.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    lines = ["# the scenario set this tuning scored every trial on, as a sweep file:",
             f"#   quadsweep run {path.name} --params best.toml",
             f"name = {json.dumps(d['name'])}", f"n = {d['n']}", f"seed = {d['seed']}", "", "[base]"]
    lines += [f"{json.dumps(k)} = {val(v)}" for k, v in d["base"].items()]
    for e in d["vary"]:
        lines += ["", f"[vary.{json.dumps(e['name'])}]"]
        lines += [f"{k} = {val(v)}" for k, v in e.items() if k != "name"]
    from quadsmc.files.owned import write_text_with_token
    return write_text_with_token(path, lambda token: "\n".join([*lines, "", f"# {token}"]) + "\n")


def run_tune(tdef: TuneDef, out: Path, *, storage: str | None = None, trials: int | None = None,
             n_threads: int | None = None, validate: bool = True, svg: bool = False,
             echo: Callable[[str], None] = print, progress: Callable[[str], None] | None = None,
             ) -> TuneResult:
    """Search, then write the trials table, figures, best.toml and the validation.

    Bad input raises before anything is written; a KeyboardInterrupt (Ctrl-C,
    SIGTERM) keeps the finished trials in the storage and propagates.
    """
    t_run = time.perf_counter()
    optuna = import_optuna()
    out = Path(out)
    n_trials = tdef.trials if trials is None else trials
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 0:
        raise UserError(f"--trials: must be a whole number >= 0; got {n_trials!r}")
    scorer = Scorer(tdef, n_threads=n_threads)      # validates the scenario set
    scorer.check_ranges()
    vdef = tdef.validation_def() if validate else None
    _tune_dir_records(out)                       # before anything is written
    url = storage or f"sqlite:///{out / 'study.db'}"
    if storage is not None:
        storage_obj = open_storage(url)          # before anything is written
    with outputs.OutputLock(out) as lock:
        prior = _tune_dir_records(out)           # again, under the lock
        tdir = _TuneDir(out, prior, tdef)
        before = _sqlite_files(url)
        try:
            if prior is None:
                try:
                    out.mkdir()
                except OSError as exc:
                    raise UserError(f"--out {out}: cannot create ({exc.strerror})") from None
                tdir.record()                    # the directory is quadsmc's from now on
            if storage is None:
                storage_obj = open_storage(url)
                tdir.record()                    # the database is recorded by its inode
            with _claim_lock(url), _storage_errors(url):
                study = load_study(tdef, storage_obj, optuna)
                stale = fail_stale_trials(study, optuna, locked=sqlite_path(url) is not None)
        except UserError:                        # bad input: leave nothing behind
            with contextlib.suppress(OSError):
                _close_storage(locals().get("storage_obj"))
            _remove_new_files(url, before)
            if prior is None and out.is_dir():
                owned.remove_owned_dir(out)
            raise
        try:
            return _tune_locked(tdef, out, study, scorer, url, n_trials, optuna, stale, vdef,
                                n_threads, svg, echo, progress, t_run, tdir)
        finally:
            tdir.record()


def _close_storage(storage_obj) -> None:
    engine = getattr(storage_obj, "engine", None)
    if engine is not None:
        engine.dispose()


#: files SQLite and the claim lock make beside a study database
_SQLITE_COMPANIONS = ("-wal", "-shm", "-journal", ".lock")


def _tune_dir_records(out: Path) -> dict | None:
    """None if ``out`` does not exist yet; the manifest of a tuning directory
    quadsmc made there; else a one-line UserError. ``tune --out`` follows the
    rule of every command: quadsmc writes only into what it can prove it made,
    and only while nothing there is someone else's."""
    out = Path(out)
    if str(out) in ("", ".") or outputs._protected(out):
        raise UserError(f"--out {out}: is the current directory or a parent of it; quadsmc "
                        "never writes into those (name a new directory)")
    if len(out.name.encode(errors="surrogateescape")) > outputs.MAX_NAME_BYTES:
        raise UserError(f"--out {out}: the name is longer than {outputs.MAX_NAME_BYTES} bytes "
                        "(room for the names quadsmc derives from it)")
    if not os.path.lexists(out):
        return None
    if os.path.islink(out):
        raise UserError(f"--out {out}: is a symbolic link; quadsmc neither writes through nor "
                        "replaces links (give the real path)")
    if not os.path.isdir(out):
        raise UserError(f"--out {out}: exists and is not a directory")
    rec, why = owned.read_manifest(out)
    if rec is None:
        raise UserError(f"--out {out}: exists and {why}; quadsmc writes only into a directory "
                        "it made (name a new directory, or the --out of an earlier tune run)")
    if rec.get("kind") != "tune":
        raise UserError(f"--out {out}: is a quadsmc {rec.get('kind', 'output')} directory, not a "
                        "tuning one (name a new directory)")
    foreign = owned.foreign_entries(out, rec, allow=_companion_of(rec))
    if foreign:
        raise UserError(f"--out {out}: holds {foreign[0]!r}, which quadsmc did not write or which "
                        "changed since; quadsmc writes only where nothing is someone else's "
                        "(move it away or name a new directory)")
    return rec


def _companion_of(rec: dict):
    """Names SQLite makes beside a recorded database (its journal, WAL, lock)."""
    dbs = [n for n, e in rec.get("files", {}).items() if isinstance(e, dict) and "ino" in e]
    return lambda name: any(name == db + c for db in dbs for c in _SQLITE_COMPANIONS)


class _TuneDir:
    """The records of a tuning directory: what this and earlier runs wrote."""

    def __init__(self, out: Path, prior: dict | None, tdef):
        self.out, self.tdef = Path(out), tdef
        self.files = dict(prior.get("files", {})) if prior else {}
        self.written: set[str] = set()

    def wrote(self, *paths) -> None:
        for p in paths:
            p = Path(p)
            if p.parent == self.out:
                self.written.add(p.name)

    def unchanged(self, path) -> str | None:
        """None if ``path`` is the file this directory's records name, unchanged."""
        entry = self.files.get(Path(path).name)
        return None if entry is not None and owned.entry_matches(path, entry) else \
            "it is not the file quadsmc recorded there"

    def record(self) -> None:
        """(Re)write the manifest: the files this run wrote, the study
        database by its inode, and what earlier runs wrote that is unchanged."""
        if not self.out.is_dir():
            return
        files = {n: e for n, e in self.files.items() if owned.entry_matches(self.out / n, e)}
        for name in sorted(self.written):
            if os.path.lexists(self.out / name):
                files[name] = owned.file_entry(self.out / name)
        if os.path.isfile(self.out / "study.db") and not os.path.islink(self.out / "study.db"):
            files["study.db"] = owned.inode_entry(self.out / "study.db")
        self.files = files
        owned.write_manifest(self.out, {"kind": "tune", "name": self.tdef.name,
                                        "tune_digest": self.tdef.digest}, files=files)


def _tune_locked(tdef, out, study, scorer, url, n_trials, optuna, stale, vdef, n_threads, svg,
                 echo, progress, t_run, tdir) -> TuneResult:
    if stale:
        echo(f"marked {stale} trial(s) of a killed run as FAIL")
    n_before = sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))
    echo(f"tune '{tdef.name}': {tdef.sampler_kind} over {len(tdef.params)} parameter(s), "
         f"{len(tdef.objectives)} objective(s), {scorer.defn.n_total} scenarios "
         f"(seed {tdef.scenarios.seed}); storage {_mask(url)}; "
         f"{n_before} of {n_trials} trials already complete")
    timing = Timing()
    try:
        with _storage_errors(url):
            optimize(tdef, study, scorer, url, n_trials, optuna, progress=progress, timing=timing)
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            df = trials_frame(tdef, study, optuna)
            tdir.wrote(_write_trials(tdef, df, out, url))
        raise
    t_io = time.perf_counter()
    with _storage_errors(url):
        df = trials_frame(tdef, study, optuna)
    files = [_write_trials(tdef, df, out, url)]
    files.append(_scenario_toml(tdef.scenarios, out / "scenarios.toml"))
    tdir.wrote(*files)
    timing.io += time.perf_counter() - t_io
    best, feasible = best_trials(tdef, df)
    res = TuneResult(out, df, best, feasible, None, timing, files)
    n_done = int((df["state"] == "COMPLETE").sum()) if len(df) else 0
    echo(f"{n_done} complete trials ({len(df)} in all) -> {files[0]}")
    if not best:
        echo("no complete trial yet: nothing to report")
        return res
    if not feasible and tdef.constraints:
        echo("warning: no trial meets the constraints; reporting the least infeasible")
    # the default gains on the tuning set: a reference in the figures and the table
    base_score = scorer.score({})
    defaults = {o.label: base_score.raw.get(o.label, math.nan) for o in tdef.objectives}
    byn = df.set_index("number")
    t_io = time.perf_counter()
    fmt = ("png", "svg") if svg else ("png",)
    files += history_figure(tdef, df, defaults, out / "history", fmt)
    if len(tdef.objectives) > 1:
        files += pareto_figure(tdef, df, best, defaults, out / "pareto", fmt)
    from quadsmc.scenario.paramfile import write_params_file
    head = byn.loc[best[0]]
    summary = ", ".join(f"{o.label} = {_fmt(float(head[o.label]))}" for o in tdef.objectives
                        if o.label in head)
    files.append(write_params_file(out / "best.toml", candidate_report(tdef, head), [
        f"quadsmc parameter file: the best gains of tuning '{tdef.name}' (trial {best[0]})"
        + ("" if len(best) == 1 else f", the Pareto-optimal trial best on {tdef.objectives[0].label}"),
        f"on its tuning set ({scorer.defn.n_total} scenarios, seed {tdef.scenarios.seed}): {summary}",
        "use: quadsweep amplitude --params best.toml   (--set still overrides a value)"]))
    if len(best) > 1:
        _write_pareto_dir(out / "pareto", tdef, best, byn)
        tdir.wrote(out / "pareto")
    tdir.wrote(*files)
    timing.io += time.perf_counter() - t_io
    echo(("best trial " if len(best) == 1 else f"{len(best)} Pareto-optimal trials, first ")
         + f"{best[0]}: " + ", ".join(f"{k} = {v}" for k, v in candidate_report(tdef, head).items())
         + f" -> {out / 'best.toml'}")
    if vdef is not None:
        cands = best if len(best) <= tdef.max_candidates else \
            [best[int(round(i))] for i in np.linspace(0, len(best) - 1, tdef.max_candidates)]
        listing = [("defaults", None, {})] + [
            ("best" if len(best) == 1 else f"pareto-{k}", k, candidate_columns(tdef, byn.loc[k]))
            for k in cands]
        tuning_scores = {"defaults": base_score}
        for label, k, _cols in listing[1:]:
            tuning_scores[label] = _stored_score(tdef, byn.loc[k], scorer)
        vt = validate_candidates(tdef, listing, tuning_scores, vdef, n_threads=n_threads)
        t_io = time.perf_counter()
        vpath = owned.write_bytes(out / "validation.csv", vt.to_csv(index=False).encode(),
                                  may_replace=tdir.unchanged)
        files.append(vpath)
        tdir.wrote(vpath)
        timing.io += time.perf_counter() - t_io
        res.validation = vt
        _print_validation(tdef, vt, vdef, scorer.defn, echo)
    timing.search = timing.wall
    timing.wall = time.perf_counter() - t_run
    echo(timing.line())
    res.files = files
    return res


def _write_pareto_dir(pdir: Path, tdef, best, byn) -> None:
    """``pareto/``: one parameter file per Pareto-optimal trial, a directory
    with a manifest of its own (the previous run's set is replaced: it was
    checked quadsmc's and unchanged before this run began)."""
    from quadsmc.scenario.paramfile import write_params_file
    if os.path.lexists(pdir):
        owned.remove_owned_dir(pdir)
    pdir.mkdir()
    names = []
    for k in best:
        names.append(write_params_file(pdir / f"trial-{k}.toml", candidate_report(tdef, byn.loc[k]),
                                       [f"Pareto-optimal gains of tuning '{tdef.name}', trial {k}"]).name)
    owned.write_manifest(pdir, {"kind": "tune-pareto"},
                         files={n: owned.file_entry(pdir / n) for n in names})


def _stored_score(tdef: TuneDef, row, scorer: Scorer) -> Score:
    """A trial's tuning-set score from the table (success count from its rate)."""
    n = scorer.defn.n_total
    raw = {o.label: float(row[o.label]) for o in tdef.objectives if o.label in row}
    k = int(round(float(row["success.rate"]) * n)) if "success.rate" in row else 0
    return Score([], raw, [], n=n, successes=k)


def _write_trials(tdef: TuneDef, df, out: Path, url: str) -> Path:
    meta = result_files.provenance(kind="tune", tune=tdef.to_dict(), tune_digest=tdef.digest,
                              storage=_mask(url), study_name=tdef.name,
                              objectives=[o.label for o in tdef.objectives])
    try:
        return result_files.write_parquet(df, out / "trials.parquet", meta)
    except OSError as exc:                  # Arrow's error names no file: say which
        from quadsmc.errors import disk_reason
        raise UserError(f"{out / 'trials.parquet'}: cannot write ({disk_reason(exc)}); the "
                        "trials are kept in the study") from None


def _pct(x) -> str:
    return "—" if isinstance(x, float) and math.isnan(x) else f"{100 * x:.1f}%"


def _print_validation(tdef: TuneDef, vt, vdef: SweepDef, tset: SweepDef, echo) -> None:
    echo(f"validation: {vdef.n_total} held-out scenarios (seed {vdef.seed}) against the "
         f"{tset.n_total} tuning scenarios (seed {tset.seed}); success with its 95 % Wilson interval")
    echo("defaults: " + ", ".join(f"{k} = {_fmt(v) if isinstance(v, float) else v}"
                                  for k, v in default_report(tdef).items()))
    head = f"{'gains':12} {'trial':>5}  {'success tuning':>22}  {'success held-out':>22}"
    for o in tdef.objectives:
        head += f"  {o.label + ' tuning':>24} {'held-out':>10} {'gap':>10}"
    echo(head)
    for r in vt.itertuples(index=False):
        row = dict(zip(vt.columns, r))
        line = f"{row['candidate']:12} {('—' if row['trial'] < 0 else str(row['trial'])):>5}"
        for tag in ("tuning", "held_out"):
            line += (f"  {_pct(row[f'{tag}_success_rate']):>6} "
                     f"[{_pct(row[f'{tag}_success_lo95'])}, {_pct(row[f'{tag}_success_hi95'])}]").rjust(24)
        for o in tdef.objectives:
            line += (f"  {_fmt(row[f'tuning:{o.label}']):>24} {_fmt(row[f'held_out:{o.label}']):>10} "
                     f"{_fmt(row[f'gap:{o.label}']):>10}")
        echo(line)
    echo("gap = held-out − tuning: a tuned set that overfits its scenarios shows a gap "
         "the default gains do not")
