"""A tuning's definition, :class:`TuneDef`: read from a TOML file (see
``sweeps/tune.toml``): the tuned parameters, the scenario set every candidate
is scored on (the ``[base]``/``[vary]`` language of sweep files, with its own
``n`` and ``seed``), the objectives and constraints, the sampler and the
held-out validation set."""
from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import quadsmc.files.targets as outputs
import quadsmc.results.files as result_files
from quadsmc.errors import ParameterError, UserError, check_keys, shown
from quadsmc.scenario.specs import SPECS, format_value
from quadsmc.study.definition import SweepDef, _with_cli
from quadsmc.tuning.goals import Constraint, Objective, _parse_goal
from quadsmc.tuning.space import TuneParam, _join_exponents, _parse_param

SAMPLERS = ("auto", "tpe", "nsga2", "cmaes", "random")


DEFAULT_POPULATION = 20


# ---------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "trials", "seed", "sampler", "population", "params",
             "scenarios", "objectives", "constraints", "validation", "law"}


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
        sc = data["scenarios"]
        if not isinstance(sc, Mapping):
            raise UserError(f"{source}: [scenarios] must be a table (name, n, seed, [base], [vary])")
        sc = dict(sc)
        sc.setdefault("name", f"{data['name']}-scenarios")
        law = data.get("law")
        if law is not None and not (isinstance(law, str) and law.strip()):
            raise UserError(f"{source}: law: expected a law's name, PATH.py:NAME or MODULE:NAME")
        if law:         # the tuned law runs every scenario (docs/laws.md)
            sc["law"] = law
        scen = SweepDef.from_dict(_with_cli(sc, None, None, overrides), source=f"{source}: scenarios")
        main, law_over = list(overrides), dict[str, float]()
        if scen.law:    # the law's own --set (which _with_cli gave the scenarios)
            from quadsmc.laws import split_assignments
            main, law_over = split_assignments(scen.law, main)
        if scen.kind_laws:
            raise UserError(f"{source}: scenarios: a tuning runs one law; its scenarios cannot "
                            "vary control.kind over laws")
        user = scen.user_laws[0] if scen.user_laws else None
        from quadsmc.laws.values import _expand
        from quadsmc.tuning.space import parse_law_param
        parsed = _join_exponents([
            parse_law_param(k, v, user) if user is not None and _expand(user, k) is not None
            else _parse_param(k, v) for k, v in params.items()])
        from quadsmc.scenario.specs import parse_assignments
        tuned = {n for p in parsed for n in p.names}
        for nm, v in {**parse_assignments(main), **law_over}.items():
            if nm in tuned:     # as a sweep refuses a parameter both fixed and varied
                shown_v = format_value(SPECS[nm], v) if nm in SPECS else f"{v:g}"
                raise ParameterError(nm, "is tuned ([params]) and also set by --set or --params; "
                                         f"tune it or set it, not both (got {shown_v})")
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
        data = outputs.read_toml(path)
        named = data.get("law")
        if isinstance(named, str) and ":" in named:   # a law file is found beside the tune file
            where, _, name = named.rpartition(":")
            if where.endswith(".py") and not Path(where).is_absolute():
                data["law"] = f"{Path(path).parent / where}:{name}"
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
