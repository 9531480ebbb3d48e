"""How a sweep draws its varied values: the distributions of a sweep file's
``[vary]`` table (grid, uniform, log-uniform, normal) and the
``scipy.stats.qmc`` sampling plans (``lhs``, ``sobol``, ``halton``), each
checked against its parameter's rule when it is read (SPEC.md §7)."""
from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

import quadsmc.limits as budget
from quadsmc.errors import ParameterError, UserError, check_keys, shown
from quadsmc.scenario.specs import ANGLE, MODE, NONNEG, ODD, POS, POS_INF, SPECS, expand_name, parse_value


# ---------------------------------------------------------------------------
# distributions
# ---------------------------------------------------------------------------
def _check_bound(name: str, what: str, value: float) -> None:
    """A distribution bound must itself obey the parameter's rule."""
    spec = SPECS[name]
    ok = {POS: value > 0, NONNEG: value >= 0, POS_INF: value > 0,
          ANGLE: 0 < value <= math.pi / 2}.get(spec.kind, math.isfinite(value))
    if not ok or math.isnan(value):
        raise ParameterError(name, f"{what} {value:g} breaks the parameter's rule ({spec.rule})")


def _check_interval(name: str, kind: str, low: float, high: float, positive: bool = False):
    """low <= high (and 0 < low for a log scale), both within the parameter's rule."""
    if not (low > 0 if positive else True) or not low <= high:
        need = "0 < low <= high" if positive else "low <= high"
        raise ParameterError(name, f"{kind} needs {need}; got low {low:g}, high {high:g}")
    if not math.isfinite(high - low):   # also catches inf bounds and an overflowing range
        raise ParameterError(name, f"{kind} needs finite low and high with a finite range "
                                   f"high - low; got low {low:g}, high {high:g}")
    _check_bound(name, "low", low)
    _check_bound(name, "high", high)


@dataclass(frozen=True)
class Grid:
    """Every value in ``values`` (crossed with the other grids)."""

    values: tuple[float, ...]
    kind = "grid"

    def check(self, name):
        if not self.values:
            raise ParameterError(name, "grid needs at least one value")
        for v in self.values:
            if SPECS[name].kind not in (MODE, ODD):
                _check_bound(name, "grid value", v)

    def to_dict(self):
        return {"dist": "grid", "values": list(self.values)}


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high]. The base of the other two-bound distributions:
    they change ``kind``, ``positive`` (low must be > 0) and ``draw``."""

    low: float
    high: float
    kind = "uniform"
    positive = False

    def check(self, name):
        _check_interval(name, self.kind, self.low, self.high, positive=self.positive)

    def draw(self, rng, n):
        return rng.uniform(self.low, self.high, n)

    def to_dict(self):
        return {"dist": self.kind, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class LogUniform(Uniform):
    """Uniform in log between low > 0 and high."""

    kind = "loguniform"
    positive = True

    def draw(self, rng, n):
        return np.exp(rng.uniform(math.log(self.low), math.log(self.high), n))


@dataclass(frozen=True)
class Normal:
    """Normal(mean, std), clipped to [low, high] (default: no clipping)."""

    mean: float
    std: float
    low: float = -math.inf
    high: float = math.inf
    kind = "normal"

    def check(self, name):
        if not (math.isfinite(self.std) and self.std >= 0):
            raise ParameterError(name, f"normal needs std >= 0; got {self.std:g}")
        if not math.isfinite(self.mean):
            raise ParameterError(name, f"normal needs a finite mean; got {self.mean:g}")
        if not self.low <= self.high:
            raise ParameterError(name, f"normal needs low <= high; got low {self.low:g}, high {self.high:g}")
        _check_bound(name, "mean", self.mean)
        spec = SPECS[name]
        if spec.kind in (POS, NONNEG, POS_INF) and self.std > 0 and not self.low >= 0:
            raise ParameterError(name, f"a normal distribution can draw values that break the rule "
                                       f"({spec.rule}); give it a 'low' bound")
        for what, v in (("low", self.low), ("high", self.high)):
            if math.isfinite(v):
                _check_bound(name, what, v)

    def draw(self, rng, n):
        return np.clip(rng.normal(self.mean, self.std, n), self.low, self.high)

    def to_dict(self):
        d = {"dist": "normal", "mean": self.mean, "std": self.std}
        if math.isfinite(self.low):
            d["low"] = self.low
        if math.isfinite(self.high):
            d["high"] = self.high
        return d


@dataclass(frozen=True)
class _Plan(Uniform):
    """A design of ``scipy.stats.qmc`` on [low, high]. The parameters of one
    sweep that use the same plan are the dimensions of ONE design (in the
    order of [vary]), drawn from its own seed stream (:func:`plan_points`), so
    adding or removing a random-draw parameter does not move its points."""

    plan = ""

    def draw(self, rng, n):
        """This parameter alone as a one-dimensional design seeded by ``rng``."""
        u = plan_points(self.plan, 1, n, rng)[:, 0]
        return self.low + (self.high - self.low) * u


@dataclass(frozen=True)
class LatinHypercube(_Plan):
    """Latin hypercube on [low, high] (``scipy.stats.qmc.LatinHypercube``):
    in every dimension exactly one point in each of the n equal strata, each
    point placed at random within its stratum."""

    kind = plan = "lhs"


@dataclass(frozen=True)
class Sobol(_Plan):
    """Scrambled Sobol' sequence on [low, high] (``scipy.stats.qmc.Sobol``);
    its balance properties hold when n is a power of 2."""

    kind = plan = "sobol"


@dataclass(frozen=True)
class Halton(_Plan):
    """Scrambled Halton sequence on [low, high] (``scipy.stats.qmc.Halton``)."""

    kind = plan = "halton"


#: the plans' engines and the number that keys each one's seed stream
_PLANS = {"lhs": ("LatinHypercube", 1), "sobol": ("Sobol", 2), "halton": ("Halton", 3)}


def _plan_rng(seed: int, plan: str) -> np.random.Generator:
    """The seed stream of ``plan`` in a sweep of ``seed``: independent of the
    random draws (``default_rng(seed)``), which therefore do not change when a
    sweep gains or loses a plan parameter."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), _PLANS[plan][1]]))


@contextlib.contextmanager
def warnings_after_checks():
    """Hold the warnings raised while a sweep's samples are drawn and checked,
    and say them only once every check has passed: input that is refused gets
    its one line (the error), not a warning about itself before it (a Sobol'
    plan with n = 3 and an amplitude past the value budget, found by
    tests/test_properties.py). If the block raises, they are dropped."""
    with warnings.catch_warnings(record=True) as held:
        warnings.simplefilter("always")
        yield
    for w in held:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def plan_points(plan: str, d: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, d) points in [0, 1)^d of the scipy.stats.qmc engine ``plan`` seeded by
    ``rng``: the same generator state gives the same points."""
    import inspect

    from scipy.stats import qmc
    cls = getattr(qmc, _PLANS[plan][0])
    key = "rng" if "rng" in inspect.signature(cls).parameters else "seed"   # scipy >= 1.15: rng
    engine = cls(d, scramble=True, **{key: rng})
    if plan == "sobol" and n & (n - 1):
        warnings.warn(f"dist = 'sobol': n = {n} is not a power of 2, so the points lose "
                      "the Sobol' balance properties", stacklevel=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # scipy's own power-of-2 note, said above
        return engine.random(n)


DISTRIBUTIONS = {"grid": Grid, "uniform": Uniform, "normal": Normal,
                 "loguniform": LogUniform, "lhs": LatinHypercube, "sobol": Sobol,
                 "halton": Halton}


_DIST_KEYS = {"grid": {"values", "low", "high", "num"}, "uniform": {"low", "high"},
              "loguniform": {"low", "high"}, "lhs": {"low", "high"},
              "sobol": {"low", "high"}, "halton": {"low", "high"},
              "normal": {"mean", "std", "low", "high"}}


def _num(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{where}: expected a number, got {shown(value)}")
    return float(value)


def parse_distribution(name: str, spec: Mapping, law_param: bool = False) -> object:
    """A distribution from its TOML/dict form, e.g. ``{dist = "uniform", low = 0, high = 1}``.
    ``law_param``: ``name`` is a user law's parameter (numbers only; the
    sweep checks them against the law's rule)."""
    where = f"vary.{name!r}"
    if not isinstance(spec, Mapping):
        raise UserError(f"{where}: expected a table such as {{ dist = \"uniform\", low = 0, high = 1 }}")
    kind = spec.get("dist")
    if kind not in DISTRIBUTIONS:
        raise UserError(f"{where}.dist: must be one of {', '.join(DISTRIBUTIONS)}; got {shown(kind)}")
    check_keys(where, set(spec) - {"dist"}, _DIST_KEYS[kind], f" for dist = {kind!r}")
    first = name if law_param else expand_name(name)[0]
    try:
        if kind == "grid":
            if "values" in spec:
                if set(spec) & {"low", "high", "num"}:
                    raise UserError(f"{where}: give either values or low/high/num, not both")
                vals = spec["values"]
                if not isinstance(vals, list):
                    raise UserError(f"{where}.values: expected a list")
                if len(vals) > budget.MAX_SAMPLES:
                    raise UserError(f"{where}.values: {len(vals)} grid points; the budget is "
                                    f"{budget.MAX_SAMPLES:.0e} samples per sweep")
                return Grid(tuple(_num(f"{where}.values", v) if law_param else
                                  parse_value(first, v) for v in vals))
            missing = {"low", "high", "num"} - set(spec)
            if missing:
                raise UserError(f"{where}: grid needs values, or low, high and num (missing {', '.join(sorted(missing))})")
            num = spec["num"]
            if isinstance(num, bool) or not isinstance(num, int) or num < 1:
                raise UserError(f"{where}.num: must be a positive whole number; got {shown(num)}")
            if num > budget.MAX_SAMPLES:
                raise UserError(f"{where}.num: {num} grid points; the budget is "
                                f"{budget.MAX_SAMPLES:.0e} samples per sweep")
            lo, hi = _num(f"{where}.low", spec["low"]), _num(f"{where}.high", spec["high"])
            if lo > hi:
                raise ParameterError(first, f"grid needs low <= high; got low {lo:g}, high {hi:g}")
            return Grid(tuple(np.linspace(lo, hi, num).tolist()))
        missing = {"low", "high"} - set(spec) if kind != "normal" else {"mean", "std"} - set(spec)
        if missing:
            raise UserError(f"{where}: dist = {kind!r} needs {', '.join(sorted(missing))}")
        args = {k: _num(f"{where}.{k}", v) for k, v in spec.items() if k != "dist"}
        return DISTRIBUTIONS[kind](**args)
    except TypeError as exc:  # pragma: no cover - guarded by the key checks
        raise UserError(f"{where}: {exc}") from None
