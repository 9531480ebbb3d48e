"""What a tuning scores: the metric columns, their aggregates over the
scenario set (mean, median, pN, min, max, the rate of ``success`` or
``diverged``), and the objectives and constraints built from them.

A scenario's metric that is undefined because it diverged (NaN) counts as the
worst value of its direction; an aggregate that is not finite (say, every
scenario diverged) is reported to Optuna as the penalty ``±PENALTY``: a valid,
bad score."""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

import quadsmc.results.summary as results
from quadsmc.core import layout as L
from quadsmc.errors import UserError, check_keys, shown

#: what a non-finite aggregate is reported as to Optuna (with the sign of "worst")
PENALTY = 1e30


AGGREGATES = ("mean", "median", "min", "max", "rate", "pN")


CHANNELS = L.CHANNELS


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
    found = [re.fullmatch(r"(.+)_(roll|pitch|yaw|alt)", n) for n in names]
    m = [x for x in found if x is not None]
    if m and len(m) == len(found) and len({x.group(1) for x in m}) == 1:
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
