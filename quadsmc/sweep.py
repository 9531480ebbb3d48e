"""Sweeps: a table of sampled scenarios in, a table of metrics out (SPEC.md §7).

A :class:`SweepDef` names a base scenario (``--set``-style overrides), the
parameters it varies with a distribution each, the sample count and the seed.
Its samples are fixed by the definition alone — every varied value is drawn up
front from ``numpy.random.default_rng(seed)`` (a few floats per sample), or, for
the sampling plans ``lhs``, ``sobol`` and ``halton``, from one
``scipy.stats.qmc`` design per plan seeded from the same seed — so the result
does not depend on the chunk size, the thread count or on being resumed.

Running streams chunks of samples through the kernel. Each finished chunk is
written atomically as one Parquet *part* in ``<out>.parts/``; at the end (or on
Ctrl-C / SIGTERM) the parts are merged, one at a time, into ``<out>``. A killed
process leaves the parts directory, which is itself a readable result and what
``resume`` continues from.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import os
import re
import signal
import time
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import budget, nesting, outputs, owned, results
from .console import SweepProgress as Progress  # Rich on a terminal, nothing otherwise
from .core import layout as L
from .errors import ParameterError, UserError, check_keys, shown
from .params import (
    ANGLE,
    MODE,
    NONNEG,
    ODD,
    PARAM_NAMES,
    POS,
    POS_INF,
    SPECS,
    Scenario,
    column,
    expand_name,
    parse_value,
    resolve,
    validate_table,
)
from .store import DAMAGED, done_ranges, part_name, parts_state, pending_chunks

__all__ = ["Grid", "Uniform", "Normal", "LogUniform", "LatinHypercube", "Sobol", "Halton",
           "SweepDef", "plan_points",
           "run_sweep", "sweep", "SweepInterrupted", "DISTRIBUTIONS"]

DEFAULT_CHUNK = 1000
_VALIDATE_CHUNK = 5000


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


def parse_distribution(name: str, spec: Mapping) -> object:
    """A distribution from its TOML/dict form, e.g. ``{dist = "uniform", low = 0, high = 1}``."""
    where = f"vary.{name!r}"
    if not isinstance(spec, Mapping):
        raise UserError(f"{where}: expected a table such as {{ dist = \"uniform\", low = 0, high = 1 }}")
    kind = spec.get("dist")
    if kind not in DISTRIBUTIONS:
        raise UserError(f"{where}.dist: must be one of {', '.join(DISTRIBUTIONS)}; got {shown(kind)}")
    check_keys(where, set(spec) - {"dist"}, _DIST_KEYS[kind], f" for dist = {kind!r}")
    first = expand_name(name)[0]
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
                return Grid(tuple(parse_value(first, v) for v in vals))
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


# ---------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "n", "seed", "base", "vary"}


@dataclass(frozen=True)
class SweepDef:
    """What to run: base overrides, varied parameters, sample count, seed.

    ``n`` is the number of random draws; when some parameters are gridded the
    same ``n`` draws are repeated at every grid point (common random numbers),
    so ``n_total = n × (number of grid points)``. A pattern such as
    ``gain.*.L`` varies the four channels together with one drawn value.
    """

    name: str
    n: int
    seed: int = 0
    base: Mapping[str, float] = field(default_factory=dict)
    vary: tuple[tuple[str, object], ...] = ()
    description: str = ""

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n <= 0:
            raise ParameterError("n", f"must be a positive whole number; got {self.n!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= self.seed < 2 ** 63:
            raise ParameterError("seed", f"must be a whole number in 0..2**63-1; got {self.seed!r}")
        if not isinstance(self.name, str):
            raise UserError(f"name: expected a text; got {self.name!r}")
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", self.name):
            raise UserError(f"name: use letters, digits, '_', '-' or '.'; got {self.name!r}")
        base = {}
        for key, value in dict(self.base).items():
            for nm in expand_name(key):
                base[nm] = parse_value(nm, value)
        object.__setattr__(self, "base", base)
        seen = set()
        for pattern, dist in self.vary:
            for nm in expand_name(pattern):
                if nm in seen:
                    raise ParameterError(nm, "is varied twice")
                if nm in base:
                    raise ParameterError(nm, "is both fixed (--set or [base]) and varied by this "
                                             "sweep; fix it or vary it, not both")
                seen.add(nm)
                dist.check(nm)
        # sizes first: n x grid points in exact integers, within the budget
        budget.check_sweep(self.n, [len(d.values) for _, d in self.vary if isinstance(d, Grid)],
                           len(self.vary))
        scenario = Scenario(base)  # the base scenario alone must be valid
        worst = self._known_worst_steps(scenario)
        if worst is not None:       # the work budget before any sample is drawn or built
            budget.check_work(self.n_total, worst)

    def _known_worst_steps(self, scenario: Scenario) -> float | None:
        """The largest step count of any sample when it is known without
        drawing (sim.horizon and sim.dt fixed or gridded: every combination
        occurs), else None (validate_all finds it)."""
        varied = {nm: d for p, d in self.vary for nm in expand_name(p)}
        ends = {}
        for nm in ("sim.horizon", "sim.dt"):
            d = varied.get(nm)
            if d is None:
                ends[nm] = (scenario[nm], scenario[nm])
            elif isinstance(d, Grid):
                ends[nm] = (min(d.values), max(d.values))
            else:
                return None
        with np.errstate(all="ignore"):
            worst = np.float64(ends["sim.horizon"][1]) / np.float64(ends["sim.dt"][0])
        return float(worst) if np.isfinite(worst) and worst <= budget.MAX_STEPS else None

    # -- sizes and values --------------------------------------------------
    @property
    def grids(self):
        return [(p, d) for p, d in self.vary if isinstance(d, Grid)]

    @property
    def n_grid(self) -> int:
        return math.prod(len(d.values) for _, d in self.grids)

    @property
    def n_total(self) -> int:
        return self.n * self.n_grid

    @property
    def varied_names(self) -> list[str]:
        return [nm for p, _ in self.vary for nm in expand_name(p)]

    def varied_values(self) -> dict[str, np.ndarray]:
        """name → (n_total,) values; sample i = grid point i // n, draw i % n."""
        rng = np.random.default_rng(self.seed)
        draws = {}
        for pattern, dist in self.vary:
            if not isinstance(dist, (Grid, _Plan)):
                draws[pattern] = dist.draw(rng, self.n)
        for plan in _PLANS:     # each plan: one design over the parameters that use it
            group = [(p, d) for p, d in self.vary if isinstance(d, _Plan) and d.plan == plan]
            if group:
                u = plan_points(plan, len(group), self.n, _plan_rng(self.seed, plan))
                for k, (p, d) in enumerate(group):
                    draws[p] = d.low + (d.high - d.low) * u[:, k]
        grids = self.grids
        levels = np.array(np.meshgrid(*[np.asarray(d.values) for _, d in grids],
                                      indexing="ij")).reshape(len(grids), -1) if grids else None
        out = {}
        for pattern, dist in self.vary:
            if isinstance(dist, Grid):
                k = [p for p, _ in grids].index(pattern)
                col = np.repeat(levels[k], self.n)
            else:
                col = np.tile(draws[pattern], self.n_grid)
            for nm in expand_name(pattern):
                out[nm] = col
        return out

    def base_row(self) -> np.ndarray:
        return Scenario(self.base).raw_row

    def table(self, values: Mapping[str, np.ndarray], start: int, stop: int,
              base_row: np.ndarray | None = None, validate: bool = True) -> np.ndarray:
        """Resolved table of samples [start, stop), validated unless the caller
        already did (:meth:`validate_all`)."""
        row = self.base_row() if base_row is None else base_row
        t = np.tile(row, (stop - start, 1))
        for nm, col in values.items():
            t[:, column(nm)] = col[start:stop]
        resolve(t)
        if not validate:
            return t
        try:
            validate_table(t)
        except ParameterError as exc:
            msg = str(exc)
            m = re.search(r" in sample (\d+)$", msg)
            if m:
                msg = msg[: m.start()] + f" in sample {start + int(m.group(1))}"
            elif stop - start == 1:
                msg += f" in sample {start}"
            raise ParameterError(exc.name, msg.split(": ", 1)[1]) from None
        return t

    def checked_values(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """(:meth:`varied_values`, :meth:`base_row`), every sample checked
        (:meth:`validate_all`); a warning raised meanwhile is said only once
        the checks pass (:func:`warnings_after_checks`)."""
        with warnings_after_checks():
            values, row = self.varied_values(), self.base_row()
            self.validate_all(values, row)
        return values, row

    def validate_all(self, values=None, row=None) -> None:
        """Build and check every sample's row (in chunks) before anything runs."""
        values = self.varied_values() if values is None else values
        row = self.base_row() if row is None else row
        worst = 1.0
        for a in range(0, self.n_total, _VALIDATE_CHUNK):
            t = self.table(values, a, min(a + _VALIDATE_CHUNK, self.n_total), row)
            worst = max(worst, float(budget.steps(t).max()))
        budget.check_work(self.n_total, worst)

    def paths(self, values=None, row=None) -> tuple[bool, ...]:
        """The option loops some sample of the study needs (one bool per
        ``core.layout.BLOCK_PATHS``; every one with ``QUADSMC_OPTION_LOOPS=all``):
        the one specialisation of the drivers that every chunk runs on, so a
        study compiles (or loads) it once.
        Builds the rows in chunks, as :meth:`validate_all` does."""
        from .core.blocked import union
        from .simulate import option_paths
        values = self.varied_values() if values is None else values
        row = self.base_row() if row is None else row
        return union(*(option_paths(self.table(values, a, min(a + _VALIDATE_CHUNK, self.n_total),
                                                row, validate=False))
                       for a in range(0, self.n_total, _VALIDATE_CHUNK)))

    # -- (de)serialisation ------------------------------------------------
    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "n": int(self.n),
                "seed": int(self.seed), "base": dict(self.base),
                # a list, not a mapping: the order of the draws is part of the plan
                "vary": [{"name": p, **d.to_dict()} for p, d in self.vary]}

    @property
    def digest(self) -> str:
        d = self.to_dict()
        d.pop("description")
        if any(isinstance(dist, _Plan) for _, dist in self.vary):
            # the LHS points changed with the move to scipy.stats.qmc: never resume older parts
            d["plans"] = "scipy.stats.qmc"
        return hashlib.sha256(results.dumps(d).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "sweep") -> SweepDef:
        if not isinstance(data, Mapping):
            raise UserError(f"{source}: expected a table of keys")
        check_keys(source, data, _TOP_KEYS)
        for key in ("name", "n"):
            if key not in data:
                raise UserError(f"{source}: missing key '{key}'")
        base = data.get("base", {})
        vary = data.get("vary", {})
        if not isinstance(base, Mapping):
            raise UserError(f"{source}: [base] must be a table of NAME = VALUE")
        if isinstance(vary, list):  # the stored form: [{name, dist, ...}, ...] in draw order
            try:
                vary = {e["name"]: {k: v for k, v in e.items() if k != "name"} for e in vary}
            except (TypeError, KeyError):
                raise UserError(f"{source}: vary entries need a 'name'") from None
        if not isinstance(vary, Mapping) or not vary:
            raise UserError(f"{source}: [vary] must name at least one parameter")
        return cls(name=str(data["name"]), n=data["n"], seed=data.get("seed", 0), base=base,
                   vary=tuple((p, parse_distribution(p, s)) for p, s in vary.items()),
                   description=str(data.get("description", "")))

    @classmethod
    def from_toml(cls, path: Path, n: int | None = None, seed: int | None = None,
                  overrides: Iterable[str] = ()) -> SweepDef:
        """Read a sweep file; ``n``, ``seed`` and ``--set`` overrides replace its own."""
        data = outputs.read_toml(path)
        data = _with_cli(data, n, seed, overrides)
        return cls.from_dict(data, source=str(path))

    @classmethod
    def load(cls, source: str | Path, n: int | None = None, seed: int | None = None,
             overrides: Iterable[str] = ()) -> SweepDef:
        """A shipped sweep by name (``"amplitude"``; ``quadsweep sweeps`` lists
        them) or a sweep file: a ``Path``, or text that holds a ``/`` or ends in
        ``.toml`` (:func:`quadsmc.catalog.resolve`)."""
        from . import catalog
        where = source if isinstance(source, Path) else catalog.resolve(source)
        if isinstance(where, Path):
            return cls.from_toml(where, n=n, seed=seed, overrides=overrides)
        data = _with_cli(catalog.read(where), n, seed, overrides)
        return cls.from_dict(data, source=f"{where} (shipped)")


def _with_cli(data: dict, n, seed, overrides) -> dict:
    from .params import parse_assignments
    data = dict(data)
    if n is not None:
        data["n"] = n
    if seed is not None:
        data["seed"] = seed
    base = data.get("base", {})
    if not isinstance(base, Mapping):
        raise UserError("[base] must be a table of NAME = VALUE")
    base = dict(base)
    for nm, value in parse_assignments(overrides).items():
        base[nm] = value
    data["base"] = base
    return data


# ---------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------
class SweepInterrupted(KeyboardInterrupt):
    """Raised inside a sweep by SIGTERM (SIGINT gives KeyboardInterrupt)."""


@dataclass
class SweepResult:
    path: Path
    n_done: int
    n_total: int
    complete: bool
    seconds: float
    parts: Path | None = None
    #: names left in the parts directory that quadsmc did not write (it stays)
    left: list[str] = field(default_factory=list)


def result_frame(defn: SweepDef | None, start: int, table: np.ndarray, metrics: np.ndarray):
    """One row per sample: sample_id, every parameter (modes as categoricals
    of their labels), every metric, success, and the controller's label."""
    import pandas as pd

    from .frames import label_modes
    cols = {"sample_id": np.arange(start, start + len(table), dtype=np.int64)}
    for i, nm in enumerate(PARAM_NAMES):
        cols[nm] = table[:, i]
    for i, nm in enumerate(L.METRIC_NAMES):
        cols[nm] = metrics[:, i]
    df = pd.DataFrame(cols)
    df["diverged"] = df["diverged"].astype(bool)
    settled = np.all([np.isfinite(metrics[:, L.M_CH + j * L.M_CH_STRIDE + L.M_SETTLE])
                      for j in range(L.N_CH)], axis=0)
    df["success"] = ~df["diverged"].to_numpy() & settled
    kinds = np.asarray(L.CONTROLLERS)
    df["controller"] = pd.Categorical(kinds[table[:, column("control.kind")].astype(int)],
                                      categories=list(L.CONTROLLERS))
    return label_modes(df)


def _meta(defn: SweepDef, row: np.ndarray, *, complete: bool, n_done: int, chunk: int) -> dict:
    varied = set(defn.varied_names)
    return results.provenance(
        kind="sweep", sweep=defn.to_dict(), sweep_digest=defn.digest, seed=int(defn.seed),
        n_total=defn.n_total, n_done=int(n_done), complete=complete, chunk_size=int(chunk),
        dt="varied" if "sim.dt" in varied else float(row[column("sim.dt")]),
        horizon="varied" if "sim.horizon" in varied else float(row[column("sim.horizon")]),
        varied=defn.varied_names)


def sound_parts(parts: Path, defn: SweepDef, repair: bool) -> list[tuple[int, int]]:
    """The parts of ``parts`` that belong to ``defn``, one per chunk, in order.

    Without ``repair`` any other part-named file is one line (UserError).
    With ``repair`` (under the output lock, before a resume) a recorded part
    that changed since it was written is set aside as ``<name>.damaged`` (kept,
    never deleted: quadsmc deletes only what still matches its record) and
    its samples are recomputed; a part-named file of nobody's record is left
    alone, and refused only if its name is one this run must write."""
    st = parts_state(parts, defn.digest, defn.n_total)
    if not repair:
        if st.problems:
            raise UserError(st.problems[0] + "; run with --resume to recompute it")
        return st.ranges
    for name in st.damaged:
        aside = parts / (name + DAMAGED)
        k = 1
        while os.path.lexists(aside):      # never over a file already there
            k += 1
            aside = parts / f"{name}{DAMAGED}-{k}"
        with contextlib.suppress(FileNotFoundError):
            os.rename(parts / name, aside)
            owned.journal_append(parts, {"file": name, "removed": True})
    return st.ranges


def _check_names_free(parts: Path, todo) -> None:
    """No file of someone else's holds a part name this run will write."""
    for a, b in todo:
        p = parts / part_name(a, b)
        if os.path.lexists(p):
            raise UserError(f"{p}: a file quadsmc did not write has the name of a part it must "
                            "write; move it away and rerun")


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM while a temporary file is cleaned up."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def merge_parts(parts: Path, out: Path, meta: dict, ranges=None, register=None) -> int:
    """Stream the part files, in sample order, into one Parquet file (atomic,
    with quadsmc's write token and page checksums).

    Only parts the journal proves unchanged (their SHA-256), carrying this
    sweep's digest (``meta["sweep_digest"]``), one per chunk and holding
    exactly their chunk's samples, are accepted."""
    import pyarrow.parquet as pq

    from .frames import label_modes_arrow
    digest = meta["sweep_digest"]
    ranges = done_ranges(parts) if ranges is None else ranges
    cur = 0
    for a, b in ranges:
        if a < cur:
            raise UserError(f"{parts}: parts overlap at sample {a}; run with --resume to repair")
        cur = b
    if not ranges:
        return 0
    rec, why = owned.read_manifest(parts)
    if rec is None:
        raise UserError(f"{parts}: {why}")
    files = owned.recorded_files(parts, rec)
    n = 0
    with owned.OwnedWrite(out, register) as w:
        writer = None
        try:
            for a, b in ranges:
                f = parts / part_name(a, b)
                if not owned.entry_matches(f, files.get(f.name)):
                    raise UserError(f"{f}: changed since quadsmc wrote it (its SHA-256 no longer "
                                    "matches); run with --resume to recompute it")
                try:
                    t = pq.read_table(f, page_checksum_verification=True)
                    raw = (t.schema.metadata or {}).get(results.META_KEY)
                    ok = raw is not None and nesting.json_loads(raw).get("sweep_digest") == digest
                except Exception as exc:
                    if isinstance(exc, OSError) and exc.errno:
                        raise        # the disk, not the part
                    raise UserError(f"{f}: damaged part ({type(exc).__name__}); run with "
                                    "--resume to recompute it") from None
                if not ok:
                    raise UserError(f"{f}: belongs to another sweep; run with --resume to "
                                    "recompute it")
                if t.num_rows != b - a or not np.array_equal(t.column("sample_id").to_numpy(),
                                                             np.arange(a, b)):
                    raise UserError(f"{f}: does not hold samples {a}..{b - 1}; run with --resume "
                                    "to recompute it")
                t = label_modes_arrow(t)   # a part written before mode labels reads as a new one
                if writer is None:
                    schema = t.schema.with_metadata({
                        results.META_KEY: results.dumps(meta).encode()})
                    writer = pq.ParquetWriter(w.fh, schema, write_page_checksum=True)
                writer.write_table(t.cast(schema))
                n += t.num_rows
        except BaseException:
            with _signals_deferred():
                if writer is not None:
                    with contextlib.suppress(Exception):
                        writer.close()
            raise
        with _signals_deferred():
            # the token goes in last, naming the time the merge ended
            writer.add_key_value_metadata({owned.TOKEN_KEY.decode(): w.retoken()})
            writer.close()
    return n


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _check_parts(parts: Path, defn: SweepDef) -> None:
    rec, why = owned.read_manifest(parts)
    if rec is None:
        raise UserError(f"--resume: {parts} {why}; quadsmc continues only what it wrote")
    if rec.get("sweep_digest") != defn.digest:
        raise UserError(f"--resume: {parts} holds a different sweep (definition, n or seed differ); "
                        "run it with the same arguments, or start afresh without --resume")


def find_resumable(defn: SweepDef, root: Path = Path("results"),
                   single_file: bool = True) -> Path | None:
    """The newest unfinished sweep under ``root`` holding this very sweep, as its
    output path (a ``*.parquet.parts`` directory, or a dataset directory)."""
    best = None
    for parts in root.glob(f"{outputs.glob_escape(defn.name)}-*"):
        if not parts.is_dir() or parts.is_symlink() or parts.name.endswith(".parts") != single_file:
            continue
        rec, _ = owned.read_manifest(parts)
        if rec is not None and rec.get("sweep_digest") == defn.digest and (
                best is None or parts.stat().st_mtime > best.stat().st_mtime):
            best = parts
    if best is None:
        return None
    return best.with_name(best.name[: -len(".parts")]) if best.name.endswith(".parts") else best


class _Terminate:
    """SIGTERM → SweepInterrupted for the duration of a sweep (main thread only)."""

    def __enter__(self):
        self.old = None
        if hasattr(signal, "SIGTERM"):
            try:
                self.old = signal.signal(signal.SIGTERM, self._raise)
            except ValueError:  # not the main thread
                self.old = None
        return self

    @staticmethod
    def _raise(signum, frame):
        raise SweepInterrupted()

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)
        return False


INFO = owned.MANIFEST   # in a parts or dataset directory: the sweep, its digest, completeness


def compute_chunk(defn: SweepDef, values, row, a: int, b: int, n_threads=None,
                  paths=None) -> np.ndarray:
    """Metrics (b − a, M) of samples [a, b): the one unit of work of any backend.
    The rows were validated (``validate_all``) before any chunk was sent.
    ``paths``: the study's :meth:`SweepDef.paths` (default: the chunk's own)."""
    from .simulate import run_table
    table = defn.table(values, a, b, row, validate=False)
    return run_table(table, n_threads=n_threads, validate=False, paths=paths).metrics


def chunk_frame(defn: SweepDef, values, row, a: int, b: int, metrics=None, n_threads=None,
                paths=None):
    """The result rows (:func:`result_frame`) of samples [a, b), simulating
    them here unless a backend already did (``metrics``)."""
    from .simulate import run_table
    table = defn.table(values, a, b, row, validate=False)
    if metrics is None:
        metrics = run_table(table, n_threads=n_threads, validate=False, paths=paths).metrics
    budget.check_metrics(table, metrics)
    return result_frame(defn, a, table, metrics)


def local_executor(todo, compute):
    """Run the chunks one after the other in this process."""
    for a, b in todo:
        yield a, b, compute(a, b)


def _write_info(target: Path, defn: SweepDef, meta: dict, register=None) -> None:
    """The directory's manifest: the sweep, its digest and the metadata (its
    parts are recorded in the journal beside it)."""
    owned.write_manifest(target, {"kind": "sweep-parts", "sweep_digest": defn.digest,
                                  "sweep": defn.to_dict(), "meta": meta},
                         register=register, journal=True)


class _WriteFailed(Exception):
    """An OSError (full disk, file-size limit, ...) while writing a part."""


def run_sweep(defn: SweepDef, out: Path, *, chunk_size: int = DEFAULT_CHUNK,
              n_threads: int | None = None, resume: bool = False, overwrite: bool = False,
              progress: bool = False, executor: Callable | None = None,
              single_file: bool = True, on_start: Callable[..., object] | None = None
              ) -> SweepResult:
    """Run ``defn`` into ``out``, chunk by chunk.

    ``single_file`` (default) writes one Parquet file ``out``, building it from
    part files in ``<out>.parts/``; otherwise ``out`` is a Parquet dataset
    directory of parts. ``resume`` continues from the parts already written;
    without it an existing target is an error unless ``overwrite`` — and even
    then only a target quadsmc wrote is replaced (:mod:`quadsmc.outputs`).
    Every input and budget is checked before anything is written; the output
    is locked while it is written (a second writer is refused).
    ``executor(todo, compute)`` yields ``(a, b, metrics)`` per finished chunk in
    any order (default: :func:`local_executor`); parts are written here, one per
    chunk, so no sample appears twice. On Ctrl-C or SIGTERM the finished chunks
    are kept (a single file is merged with metadata ``complete: false``) and
    :class:`SweepInterrupted` / ``KeyboardInterrupt`` propagates with the
    :class:`SweepResult` as its first argument. A full disk keeps the finished
    parts for ``resume`` and raises a one-line :class:`UserError`.
    ``on_start(paths)`` runs once every input is checked and before the clock
    of :attr:`SweepResult.seconds` starts, with ``paths()`` giving the study's
    :meth:`SweepDef.paths`: the CLI compiles the kernels there
    (:func:`quadsmc.warm.warm`), so bad input is refused without a compile and
    the compile is not counted as sweep time.
    """
    chunk_size = budget.whole_number("--chunk-size", chunk_size, 1, budget.MAX_CHUNK)
    n_threads = budget.check_threads(n_threads)
    t0 = time.perf_counter()
    out = Path(out)
    if not out.name:        # ".", "" or "/": refused before a parts name is made of it
        outputs.check_target(out, overwrite=overwrite, resume=resume)
    parts = parts_dir(out) if single_file else out
    companions = (parts,) if single_file else ()
    with warnings_after_checks():           # nor before a refused target
        values, row = defn.checked_values()     # bad input: nothing written
        outputs.check_target(out, overwrite=overwrite, resume=resume, companions=companions)
    study_paths = functools.cache(lambda: defn.paths(values, row))   # built once
    if on_start is not None:
        on_start(study_paths)
        t0 = time.perf_counter()
    paths = study_paths()                   # every chunk: one specialisation
    try:
        if hasattr(executor, "start"):
            executor.start()                # e.g. connect to a cluster, before writing
        with outputs.OutputLock(out) as lock:
            return _Locked(defn, out, parts, values, row, chunk_size, n_threads, single_file,
                           paths, lock).run(resume, overwrite, progress, executor, t0)
    finally:
        if hasattr(executor, "close"):
            executor.close()


class _Locked:
    """One sweep's writing, under its output lock: the parts, the merge, the
    clean-up (run_sweep's body)."""

    def __init__(self, defn, out, parts, values, row, chunk_size, n_threads, single_file,
                 paths, lock):
        self.defn, self.out, self.parts = defn, out, parts
        self.values, self.row, self.chunk_size, self.n_threads = values, row, chunk_size, n_threads
        self.single_file, self.paths, self.lock = single_file, paths, lock
        self.companions = (parts,) if single_file else ()
        self.fresh = False

    def _prepare(self, resume: bool, overwrite: bool) -> SweepResult | None:
        defn, out, parts = self.defn, self.out, self.parts
        if resume and parts.is_dir():
            _check_parts(parts, defn)
            if self.single_file and os.path.lexists(out):
                why = outputs.not_ours(out)     # the merge will replace it
                if why:
                    raise UserError(f"--out {out}: exists and {why}; quadsmc replaces only what "
                                    "it can prove it wrote (move it away)")
            return None
        if resume and self.single_file and os.path.lexists(out):
            meta = results.read_meta(out)
            if meta.get("sweep_digest") != defn.digest:
                raise UserError(f"--resume: {out} holds a different sweep")
            if meta.get("complete"):
                return SweepResult(out, defn.n_total, defn.n_total, True, 0.0)
            raise UserError(f"--resume: {out} is incomplete but its parts directory {parts} "
                            "is gone")
        outputs.check_target(out, overwrite=overwrite, companions=self.companions)  # under the lock
        for p in (parts, out):
            if os.path.lexists(p):
                outputs.remove(p)
        try:
            parts.mkdir()
            self.fresh = True
            _write_info(parts, defn, self._meta(False, 0), self.lock.register)
        except OSError as exc:
            if self.fresh:
                owned.remove_owned_dir(parts)
                with contextlib.suppress(OSError):
                    parts.rmdir()
            raise UserError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
        return None

    def _meta(self, complete: bool, n_done: int) -> dict:
        return _meta(self.defn, self.row, complete=complete, n_done=n_done, chunk=self.chunk_size)

    def _write_part(self, a: int, b: int, df, part_meta) -> None:
        name = part_name(a, b)

        def journal(tmp):       # before the part takes its name: every part is recorded
            owned.journal_append(self.parts, {"file": name, **owned.file_entry(tmp)})
        results.write_parquet(df, self.parts / name, part_meta, register=self.lock.register,
                              on_finished=journal)

    def _finish(self, complete: bool) -> tuple[int, list[str]]:
        defn, parts = self.defn, self.parts
        ranges = parts_state(parts, defn.digest, defn.n_total).ranges
        k = sum(b - a for a, b in ranges)
        if complete and k != defn.n_total:   # pragma: no cover - a part vanished mid-run
            raise UserError(f"{parts}: holds {k} of {defn.n_total} samples at the end; "
                            "run with --resume to recompute the rest")
        meta = self._meta(complete, k)
        left: list[str] = []
        if self.single_file:
            if k:
                merge_parts(parts, self.out, meta, ranges, register=self.lock.register)
            if complete:
                left = owned.remove_owned_dir(parts)
        else:
            _write_info(parts, defn, meta, self.lock.register)
        return k, left

    def run(self, resume, overwrite, progress, executor, t0) -> SweepResult:
        done_result = self._prepare(resume, overwrite)
        if done_result is not None:
            return done_result
        defn, out, parts = self.defn, self.out, self.parts
        done = sound_parts(parts, defn, repair=True)
        n_done = sum(b - a for a, b in done)
        todo = pending_chunks(defn.n_total, done, self.chunk_size)
        _check_names_free(parts, todo)
        bar = Progress(defn.n_total, progress, already=n_done)
        part_meta = self._meta(False, 0)

        def compute(a, b):
            return compute_chunk(defn, self.values, self.row, a, b, self.n_threads, self.paths)

        def disk_error(exc, what) -> UserError:
            bar.close()
            k = sum(b - a for a, b in done_ranges(parts))
            why = exc.strerror or str(exc).split("\n")[0]
            return UserError(f"--out {out}: {why} while {what}; the {k} finished samples are kept "
                             f"in {parts}: free some space and rerun with --resume --out {out}")

        try:
            with _Terminate():
                for a, b, metrics in (executor or local_executor)(todo, compute):
                    df = chunk_frame(defn, self.values, self.row, a, b, metrics)
                    try:
                        self._write_part(a, b, df, part_meta)
                    except OSError as exc:
                        raise _WriteFailed(exc, f"writing samples {a}..{b - 1}") from None
                    bar.update(b - a)
        except KeyboardInterrupt as exc:
            bar.close()
            if self.fresh and not done_ranges(parts):   # nothing finished: nothing is kept
                owned.remove_owned_dir(parts)
                raise type(exc)(SweepResult(out, 0, defn.n_total, False,
                                            time.perf_counter() - t0, None)) from None
            try:
                k, _ = self._finish(complete=False)
            except KeyboardInterrupt:   # another Ctrl-C while merging: the parts stay for --resume
                k = sum(b - a for a, b in done_ranges(parts))
            except OSError as err:
                raise disk_error(err, "merging the finished chunks") from None
            res = SweepResult(out, k, defn.n_total, False, time.perf_counter() - t0, parts)
            raise type(exc)(res) from None
        except _WriteFailed as exc:
            raise disk_error(*exc.args) from None
        except BaseException:
            bar.close()
            if self.fresh and not done_ranges(parts):   # nothing finished: leave nothing behind
                owned.remove_owned_dir(parts)
            raise
        bar.close()
        try:
            _, left = self._finish(complete=True)
        except OSError as err:
            raise disk_error(err, "merging the parts") from None
        if left:
            warnings.warn(f"{parts}: kept, because it holds {len(left)} file(s) quadsmc did not "
                          f"write or could not verify ({', '.join(left[:3])}"
                          f"{', ...' if len(left) > 3 else ''}); the result is complete in {out}",
                          stacklevel=2)
        return SweepResult(out, defn.n_total, defn.n_total, True, time.perf_counter() - t0,
                           left=left)


def sweep(definition: SweepDef | Mapping | str | Path, *, out: Path | None = None,
          n: int | None = None, seed: int | None = None, chunk_size: int = DEFAULT_CHUNK,
          n_threads: int | None = None, overwrite: bool = False, progress: bool = False):
    """Run a sweep and return its result as a pandas DataFrame.

    ``definition`` is a :class:`SweepDef`, a dict in the sweep-file form, a
    shipped sweep's name (``"amplitude"``) or the path of a TOML sweep file.
    With ``out`` the result is also written there as Parquet; without, it is
    kept in memory only. ``progress`` shows a progress bar on stderr. Mode
    parameters (``control.kind``, ``control.switching``, ...) are categorical
    columns of their labels.

    >>> df = sweep({"name": "demo", "n": 4,
    ...             "vary": {"dist.roll.amplitude": {"dist": "uniform", "low": 0, "high": 2}}})
    >>> len(df), bool(df["success"].all())     # small amplitudes: every sample settles
    (4, True)
    >>> df["control.kind"].iloc[0]
    'do_ntsmc'
    >>> short = sweep("paper", n=2, seed=1)     # a shipped sweep by name
    >>> short.attrs["quadsmc"]["sweep"]["name"], len(short)
    ('paper', 2)
    """
    import pandas as pd

    if isinstance(definition, (str, Path)):
        defn = SweepDef.load(definition, n=n, seed=seed)
    elif isinstance(definition, SweepDef):
        defn = definition
    else:
        defn = SweepDef.from_dict(_with_cli(dict(definition), n, seed, ()))
    if out is not None:
        res = run_sweep(defn, Path(out), chunk_size=chunk_size, n_threads=n_threads,
                        overwrite=overwrite, progress=progress)
        df, meta = results.read_results(res.path)
        df.attrs["quadsmc"] = meta
        return df
    values, row = defn.checked_values()
    paths = defn.paths(values, row)
    bar = Progress(defn.n_total, progress)
    frames = []
    try:
        for a, b in pending_chunks(defn.n_total, [], chunk_size):
            frames.append(chunk_frame(defn, values, row, a, b, n_threads=n_threads, paths=paths))
            bar.update(b - a)
    finally:
        bar.close()
    df = pd.concat(frames, ignore_index=True)
    df.attrs["quadsmc"] = _meta(defn, row, complete=True, n_done=defn.n_total, chunk=chunk_size)
    return df
