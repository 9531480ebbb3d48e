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
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import quadsmc.files.targets as outputs
import quadsmc.limits as budget
import quadsmc.results.files as result_files
from quadsmc.core import layout as L
from quadsmc.errors import ParameterError, UserError, check_keys
from quadsmc.scenario.params import Scenario, resolve, validate_table
from quadsmc.scenario.specs import column, expand_name, names_law, parse_value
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
    #: user laws a grid over ``control.kind`` runs beside the built-in ones: the
    #: grid's code ``len(L.CONTROLLERS) + k`` is ``kind_laws[k]`` (``quadsweep compare``)
    kind_laws: tuple[str, ...] = ()
    #: the user laws' fixed parameters, by law name, taken out of ``base``
    #: (set in __post_init__)
    _law_base: Mapping[str, Mapping[str, float]] = field(default_factory=dict, init=False,
                                                         repr=False, compare=False)
    #: the user laws the sweep runs (``law`` or ``kind_laws``), resolved
    _user_laws: tuple = field(default=(), init=False, repr=False, compare=False)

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
        given = self._laws_of(dict(self.base))
        base = {}
        for key, value in given.items():
            for nm in expand_name(key):
                base[nm] = parse_value(nm, value)
        object.__setattr__(self, "base", base)
        seen = set()
        fixed = set(base).union(*self._law_base.values())
        for pattern, dist in self.vary:
            own = self._law_names(pattern)
            for nm in own or expand_name(pattern):
                if nm in seen:
                    raise ParameterError(nm, "is varied twice")
                if nm in fixed:
                    raise ParameterError(nm, "is both fixed (--set or [base]) and varied by this "
                                             "sweep; fix it or vary it, not both")
                seen.add(nm)
                if own is None:
                    dist.check(nm)
                else:
                    _check_law_dist(self._law_of_column(nm), nm, dist)
        # sizes first: n x grid points in exact integers, within the budget
        budget.check_sweep(self.n, [len(d.values) for _, d in self.vary if isinstance(d, Grid)],
                           len(self.vary))
        with warnings.catch_warnings():     # a wind peak is warned of once, by validate_all
            warnings.filterwarnings("ignore", message="wind: at its peak")
            scenario = Scenario(base)  # the base scenario alone must be valid
        worst = self._known_worst_steps(scenario)
        if worst is not None:       # the work budget before any sample is drawn or built
            budget.check_work(self.n_total, worst)

    def _laws_of(self, given: dict) -> dict:
        """``given`` (the base) without the user laws' parameters, which go to
        ``_law_base``; ``law`` set from a ``control.kind`` that names a law
        (docs/laws.md); every user law resolved, its fixed values checked and
        its code compiled, before anything is drawn."""
        object.__setattr__(self, "_law_base", {})
        object.__setattr__(self, "_user_laws", ())
        object.__setattr__(self, "kind_laws", tuple(self.kind_laws))
        kind = given.get("control.kind")
        if names_law(kind):
            given.pop("control.kind")
            object.__setattr__(self, "law", _one_law(self.law, str(kind).strip()))
        if not self.law and not self.kind_laws:
            return given
        from quadsmc.laws import law_table, resolve
        from quadsmc.laws.build import compile_law
        from quadsmc.laws.values import _expand, _value
        laws: list = []
        if self.kind_laws:
            if self.law:
                raise UserError("law: this sweep names its laws in control.kind's grid; give "
                                "no --law (nor a control.kind naming a law) beside it")
            grid = [d for p, d in self.vary if p == "control.kind"]
            top = len(L.CONTROLLERS) + len(self.kind_laws)
            if not grid or not isinstance(grid[0], Grid) or any(
                    not (float(v).is_integer() and 0 <= v < top) for v in grid[0].values):
                raise UserError("kind_laws: go with a grid over control.kind whose codes are "
                                f"0..{top - 1}")
            for spec in self.kind_laws:
                lw = resolve(spec)
                if lw.builtin:
                    raise ParameterError("control.kind", f"kind_laws: {spec} is a built-in law "
                                                         f"(code {lw.kind})")
                if any(o.name == lw.name for o in laws):
                    raise ParameterError("control.kind", f"names law {lw.name} twice")
                laws.append(lw)
        else:
            lw = resolve(self.law)
            if lw.builtin:
                if "control.kind" in given and \
                        parse_value("control.kind", given["control.kind"]) != lw.kind:
                    raise ParameterError("control.kind", f"is set and law {lw.name} is named; "
                                                         "give one of them")
                given["control.kind"] = lw.name
                return given
            if "control.kind" in given:
                raise ParameterError("control.kind", f"is set and law {lw.name} runs instead; "
                                                     "give one of them")
            laws.append(lw)
        taken, own_of = set(), {}
        for lw in laws:
            own: dict[str, float] = {}
            for key, value in given.items():
                names = _expand(lw, str(key))
                if names is not None:
                    taken.add(key)
                    own.update((nm, _value(nm, value)) for nm in names)
            law_table(lw, 1, own)          # its rules, before anything is drawn
            own_of[lw.name] = own
        for lw in laws:                    # and numba compiles it, before any sample runs
            compile_law(lw)
        object.__setattr__(self, "_law_base", own_of)
        object.__setattr__(self, "_user_laws", tuple(laws))
        return {k: v for k, v in given.items() if k not in taken}

    @property
    def user_laws(self) -> tuple:
        """The user laws (quadsmc.laws.Law) the sweep runs: ``law``'s or the
        control.kind grid's, in the order of ``kind_laws``."""
        return self._user_laws

    @property
    def _law_columns(self) -> set[str]:
        return {c for lw in self._user_laws for c in lw.columns()}

    def _law_names(self, pattern: str) -> list[str] | None:
        """The user-law columns ``pattern`` names (``*`` for the channel), or None."""
        from quadsmc.laws.values import _expand
        for lw in self._user_laws:
            got = _expand(lw, pattern)
            if got is not None:
                return got
        return None

    def _law_of_column(self, name: str):
        return next(lw for lw in self._user_laws if name in lw.columns())

    def names(self, pattern: str) -> list[str]:
        """The parameter names a pattern of ``vary`` stands for: a user law's
        columns or the built-in parameters."""
        return self._law_names(pattern) or expand_name(pattern)

    def law_index(self, values: Mapping[str, np.ndarray], start: int, stop: int) -> np.ndarray:
        """Per sample of [start, stop): the index into :attr:`user_laws` of the
        law it runs under, −1 for the built-in drivers (its control.kind)."""
        if self.kind_laws:
            codes = np.asarray(values["control.kind"][start:stop])
            return np.where(codes >= len(L.CONTROLLERS), codes - len(L.CONTROLLERS),
                            -1).astype(np.int64)
        return np.full(stop - start, 0 if self._user_laws else -1, dtype=np.int64)

    def law_values(self, law, values: Mapping[str, np.ndarray], start: int,
                   stop: int) -> np.ndarray:
        """User law ``law``'s parameter columns of samples [start, stop): its
        defaults, the sweep's fixed values, the varied ones."""
        from quadsmc.laws import law_table
        over: dict[str, Any] = dict(self._law_base[law.name])
        over.update((c, values[c][start:stop]) for c in law.columns() if c in values)
        return law_table(law, stop - start, over)

    def _known_worst_steps(self, scenario: Scenario) -> float | None:
        """The largest step count of any sample when it is known without
        drawing (sim.horizon and sim.dt fixed or gridded: every combination
        occurs), else None (validate_all finds it)."""
        varied = {nm: d for p, d in self.vary for nm in self.names(p)}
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
        return [nm for p, _ in self.vary for nm in self.names(p)]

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
            for nm in self.names(pattern):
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
            if nm not in self._law_columns:     # a user law's: its own columns
                t[:, column(nm)] = col[start:stop]
        if self.kind_laws:      # a user law's rows carry the default control.kind, as --law's do
            k = column("control.kind")
            t[:, k] = np.where(t[:, k] >= len(L.CONTROLLERS), 0.0, t[:, k])
        resolve(t)
        if not validate:
            return t
        try:
            validate_table(t, peak_warning=False)     # validate_all warns once for the study
        except ParameterError as exc:
            raise _in_sample(exc, start, stop) from None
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
        from quadsmc.scenario.params import wind_peak, wind_peak_warning
        values = self.varied_values() if values is None else values
        row = self.base_row() if row is None else row
        worst = 1.0
        peaks = []
        for a in range(0, self.n_total, _VALIDATE_CHUNK):
            b = min(a + _VALIDATE_CHUNK, self.n_total)
            t = self.table(values, a, b, row)
            worst = max(worst, float(budget.steps(t).max()))
            for lw in self._user_laws:      # each varied law parameter within its rule
                if any(c in values for c in lw.columns()):
                    try:
                        self.law_values(lw, values, a, b)
                    except ParameterError as exc:
                        raise _in_sample(exc, a, b) from None
            peaks.append(wind_peak(t))
        budget.check_work(self.n_total, worst)
        # a wind whose peak the vehicle cannot hold against: one warning for the study
        text = wind_peak_warning(tuple(np.concatenate(p) for p in zip(*peaks)), self.n_total)
        if text:
            warnings.warn(text, stacklevel=2)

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
        for own in self._law_base.values():
            out["base"].update(own)
        # a law's source hash is in the digest: an edited law never resumes
        if self.law:    # the law resolved (and compiled) at construction, not the file now
            from quadsmc.laws import resolve
            out["law"] = self.law
            out["law_record"] = (self._user_laws[0] if self._user_laws
                                 else resolve(self.law)).record()
        if self.kind_laws:      # the grid by labels: the user laws by what names them
            labels = list(L.CONTROLLERS) + list(self.kind_laws)
            out["vary"] = [{**e, "values": [labels[int(v)] for v in e["values"]]}
                           if e["name"] == "control.kind" else e for e in out["vary"]]
            out["law_records"] = [lw.record() for lw in self._user_laws]
        return out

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
        data = {k: v for k, v in data.items() if k not in ("law_record", "law_records")}  # derived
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
        vary, kind_laws = _kind_grid(vary)
        own = _law_patterns(data, base, kind_laws)
        return cls(name=str(data["name"]), n=data["n"], seed=data.get("seed", 0), base=base,
                   vary=tuple((p, d if isinstance(d, Grid) else
                               parse_distribution(p, d, law_param=own(p)))
                              for p, d in vary.items()),
                   description=str(data.get("description", "")), law=str(data.get("law", "")),
                   kind_laws=kind_laws)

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
    overrides = list(overrides)
    named = [t for t in overrides if t.partition("=")[0].strip() == "control.kind"
             and names_law(t.partition("=")[2])]
    if named:       # --set control.kind=<a law> is --law <that law>
        overrides = [t for t in overrides if t not in named]
        law = _one_law(law, named[-1].partition("=")[2].strip())
    if n is not None:
        data["n"] = n
    if seed is not None:
        data["seed"] = seed
    base = data.get("base", {})
    if not isinstance(base, Mapping):
        raise UserError("[base] must be a table of NAME = VALUE")
    base = dict(base)
    if law:         # the command line's law replaces the file's (and its control.kind)
        data["law"] = law
        base.pop("control.kind", None)
    laws = [str(data["law"])] if data.get("law") else []
    if names_law(base.get("control.kind")):
        laws.append(str(base["control.kind"]).strip())
    vary = data.get("vary")
    if isinstance(vary, Mapping) and isinstance(vary.get("control.kind"), Mapping):
        vals = vary["control.kind"].get("values")
        laws += [v for v in vals if names_law(v)] if isinstance(vals, list) else []
    for spec in laws:   # the laws' own --set go to their parameters
        from quadsmc.laws import split_assignments
        overrides, own = split_assignments(spec, overrides)
        base.update(own)
    for nm, value in parse_assignments(overrides).items():
        base[nm] = value
    data["base"] = base
    return data


_VALIDATE_CHUNK = 5000


def _in_sample(exc: ParameterError, start: int, stop: int) -> ParameterError:
    """A refusal of rows [start, stop) naming the sweep's sample number."""
    msg = str(exc)
    m = re.search(r" in sample (\d+)$", msg)
    if m:
        msg = msg[: m.start()] + f" in sample {start + int(m.group(1))}"
    elif stop - start == 1:
        msg += f" in sample {start}"
    return ParameterError(exc.name, msg.split(": ", 1)[1])


def _one_law(law, other):
    from quadsmc.laws.load import one_law
    return one_law(law, other)


def _kind_grid(vary: Mapping) -> tuple[dict, tuple[str, ...]]:
    """``vary`` with a grid over control.kind that names user laws as a
    :class:`Grid` of codes (a user law's is ``len(L.CONTROLLERS) + k``), and
    those laws (:attr:`SweepDef.kind_laws`)."""
    spec = vary.get("control.kind")
    if not (isinstance(spec, Mapping) and spec.get("dist") == "grid"
            and isinstance(spec.get("values"), list)
            and any(names_law(v) for v in spec["values"])):
        return dict(vary), ()
    laws: list[str] = []
    codes = []
    for v in spec["values"]:
        if names_law(v):
            v = v.strip()
            if v not in laws:
                laws.append(v)
            codes.append(float(len(L.CONTROLLERS) + laws.index(v)))
        else:
            codes.append(parse_value("control.kind", v))
    if set(spec) - {"dist", "values"}:
        raise UserError("vary.'control.kind': a grid of laws takes values only")
    return {**vary, "control.kind": Grid(tuple(codes))}, tuple(laws)


def _law_patterns(data: Mapping, base: Mapping, kind_laws: tuple[str, ...]):
    """Whether a pattern of ``vary`` names a parameter of a user law the
    sweep runs (its ``law``, a ``control.kind`` naming one, its grid's)."""
    specs = list(kind_laws) + ([str(data["law"])] if data.get("law") else [])
    if names_law(base.get("control.kind")):
        specs.append(str(base["control.kind"]).strip())
    if not specs:
        return lambda pattern: False
    from quadsmc.laws import resolve
    from quadsmc.laws.values import _expand
    laws = [lw for lw in map(resolve, specs) if not lw.builtin]
    return lambda pattern: any(_expand(lw, pattern) is not None for lw in laws)


def _check_law_dist(law, name: str, dist) -> None:
    """A distribution of a user law's parameter within the parameter's rule
    where its ends say so (every sample is checked before any runs)."""
    from quadsmc.laws.declare import RULES
    spec = law.spec(name)
    ends = list(getattr(dist, "values", ())) + [getattr(dist, k) for k in ("low", "high")
                                                if hasattr(dist, k)]
    if isinstance(dist, Grid) and not ends:
        raise ParameterError(name, "grid needs at least one value")
    if hasattr(dist, "low") and not dist.low <= dist.high:
        raise ParameterError(name, f"needs low <= high; got low {dist.low:g}, high {dist.high:g}")
    for v in ends:
        if spec.breaks(float(v)):
            raise ParameterError(name, f"must be {RULES[spec.rule]} (a parameter of law "
                                       f"{law.name}); the distribution reaches {v!r}")
