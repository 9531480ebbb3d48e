"""A sweep's definition: :class:`SweepDef` (base scenario, varied parameters,
sample count, seed) read from a TOML file, a mapping or a shipped name, and
the parameter table of any range of its samples.

Its samples are fixed by the definition alone — every varied value is drawn up
front from ``numpy.random.default_rng(seed)``, or from one ``scipy.stats.qmc``
design per plan seeded from the same seed — so a result does not depend on the
chunk size, the thread count or on being resumed."""
from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import quadsmc.files.targets as outputs
import quadsmc.limits as budget
import quadsmc.results.files as result_files
from quadsmc.errors import ParameterError, UserError, check_keys
from quadsmc.scenario.params import Scenario, resolve, validate_table
from quadsmc.scenario.specs import column, expand_name, parse_value
from quadsmc.study.sampling import (
    _PLANS,
    Grid,
    _Plan,
    _plan_rng,
    parse_distribution,
    plan_points,
    warnings_after_checks,
)

# ---------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "n", "seed", "base", "vary", "law"}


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
    vary: tuple[tuple[str, Any], ...] = ()   # (pattern, a distribution of study.sampling)
    description: str = ""
    #: a control law of quadsmc.laws (name, PATH.py:NAME or MODULE:NAME) run
    #: instead of control.kind's; its parameters may be fixed in ``base``
    law: str = ""
    #: the user law's fixed parameters, taken out of ``base`` (set in __post_init__)
    _law_base: Mapping[str, float] = field(default_factory=dict, init=False, repr=False,
                                           compare=False)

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
        given = dict(self.base)
        object.__setattr__(self, "_law_base", {})
        if self.law:
            from quadsmc.laws import law_table, resolve, split
            from quadsmc.laws.values import _expand
            lw = resolve(self.law)
            given, own = split(lw, given)
            own = {nm: float(v) for k, v in own.items() for nm in _expand(lw, k)}
            law_table(lw, 1, own)          # its rules, before anything is drawn
            if not lw.builtin:             # and numba compiles it, before any sample runs
                from quadsmc.laws.build import compile_law
                compile_law(lw)
            object.__setattr__(self, "_law_base", own)
            for pattern, _ in self.vary:
                if not lw.builtin and _expand(lw, pattern) is not None:
                    raise ParameterError(pattern, f"a parameter of law {lw.name} cannot be varied "
                                                  "by a sweep yet; fix it in [base] or --set")
            if lw.builtin:
                given["control.kind"] = lw.name
        base = {}
        for key, value in given.items():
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
                assert levels is not None        # there is a grid: this is one of its axes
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
        from quadsmc.core.blocked import union
        from quadsmc.engine.runner import option_paths
        values = self.varied_values() if values is None else values
        row = self.base_row() if row is None else row
        return union(*(option_paths(self.table(values, a, min(a + _VALIDATE_CHUNK, self.n_total),
                                                row, validate=False))
                       for a in range(0, self.n_total, _VALIDATE_CHUNK)))

    # -- (de)serialisation ------------------------------------------------
    def to_dict(self) -> dict:
        out: dict = {"name": self.name, "description": self.description, "n": int(self.n),
               "seed": int(self.seed), "base": dict(self.base),
               # a list, not a mapping: the order of the draws is part of the plan
               "vary": [{"name": p, **d.to_dict()} for p, d in self.vary]}
        if self.law:     # the law's source hash is in the digest: an edited law never resumes
            from quadsmc.laws import resolve
            out["base"].update(self._law_base)
            out["law"] = self.law
            out["law_record"] = resolve(self.law).record()
        return out

    @property
    def law_columns(self) -> bool:
        """Whether the study runs a user law (whose parameters are columns of their own)."""
        if not self.law:
            return False
        from quadsmc.laws import resolve
        return not resolve(self.law).builtin

    def law_values(self, start: int, stop: int) -> np.ndarray:
        """The user law's parameter columns of samples [start, stop)."""
        from quadsmc.laws import law_table
        return law_table(self.law, stop - start, self._law_base)

    @property
    def digest(self) -> str:
        d = self.to_dict()
        d.pop("description")
        if any(isinstance(dist, _Plan) for _, dist in self.vary):
            # the LHS points changed with the move to scipy.stats.qmc: never resume older parts
            d["plans"] = "scipy.stats.qmc"
        return hashlib.sha256(result_files.dumps(d).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "sweep") -> SweepDef:
        if not isinstance(data, Mapping):
            raise UserError(f"{source}: expected a table of keys")
        data = {k: v for k, v in data.items() if k != "law_record"}   # derived (to_dict)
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
                   description=str(data.get("description", "")), law=str(data.get("law", "")))

    @classmethod
    def from_toml(cls, path: Path, n: int | None = None, seed: int | None = None,
                  overrides: Iterable[str] = (), law: str | None = None) -> SweepDef:
        """Read a sweep file; ``n``, ``seed``, ``law`` and ``--set`` overrides replace its own."""
        data = outputs.read_toml(path)
        named = data.get("law")
        if isinstance(named, str) and ":" in named:   # a law file is found beside the sweep file
            where, _, name = named.rpartition(":")
            if where.endswith(".py") and not Path(where).is_absolute():
                data["law"] = f"{Path(path).parent / where}:{name}"
        data = _with_cli(data, n, seed, overrides, law)
        return cls.from_dict(data, source=str(path))

    @classmethod
    def load(cls, source: str | Path, n: int | None = None, seed: int | None = None,
             overrides: Iterable[str] = (), law: str | None = None) -> SweepDef:
        """A shipped sweep by name (``"amplitude"``; ``quadsweep sweeps`` lists
        them) or a sweep file: a ``Path``, or text that holds a ``/`` or ends in
        ``.toml`` (:func:`quadsmc.study.catalog.resolve`)."""
        import quadsmc.study.catalog as catalog
        where = source if isinstance(source, Path) else catalog.resolve(source)
        if isinstance(where, Path):
            return cls.from_toml(where, n=n, seed=seed, overrides=overrides, law=law)
        data = _with_cli(catalog.read(where), n, seed, overrides, law)
        return cls.from_dict(data, source=f"{where} (shipped)")


def _with_cli(data: dict, n, seed, overrides, law=None) -> dict:
    from quadsmc.scenario.specs import parse_assignments
    data = dict(data)
    if law:
        data["law"] = law
    if n is not None:
        data["n"] = n
    if seed is not None:
        data["seed"] = seed
    base = data.get("base", {})
    if not isinstance(base, Mapping):
        raise UserError("[base] must be a table of NAME = VALUE")
    base = dict(base)
    if data.get("law"):           # the law's own --set go to its parameters
        from quadsmc.laws import split_assignments
        overrides, own = split_assignments(str(data["law"]), list(overrides))
        base.update(own)
    for nm, value in parse_assignments(overrides).items():
        base[nm] = value
    data["base"] = base
    return data


_VALIDATE_CHUNK = 5000
