"""Scoring one candidate: one :func:`quadsmc.run_table` call on the whole
scenario set with common random numbers. The scenario table is drawn once,
and a trial only writes its candidate's values into the tuned columns (then
re-derives k1, k2 and the observer frequency), so two trials differ by their
gains alone."""
from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from quadsmc.errors import ParameterError
from quadsmc.scenario.params import resolve, validate_table
from quadsmc.scenario.specs import column
from quadsmc.study.definition import SweepDef
from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.goals import CHANNELS, PENALTY, metric_arrays
from quadsmc.tuning.space import _values_of


# ---------------------------------------------------------------------------
# scoring a candidate
# ---------------------------------------------------------------------------
def _raw_table(defn: SweepDef) -> np.ndarray:
    """The scenario set's rows before the derived columns are filled, so that a
    tuned observer pole still sets k1 and k2."""
    values, row = defn.checked_values()
    t = np.tile(row, (defn.n_total, 1))
    own = {c for lw in defn.user_laws for c in lw.columns()}
    for nm, col in values.items():
        if nm not in own:
            t[:, column(nm)] = col
    return t


def _law_table(defn: SweepDef) -> np.ndarray | None:
    """The scenario set's columns of its user law (None: a built-in law)."""
    if not defn.user_laws:
        return None
    values, _ = defn.checked_values()
    return defn.law_values(defn.user_laws[0], values, 0, defn.n_total)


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
        #: a user law (quadsmc.laws) and its columns, or None
        self.law = self.defn.user_laws[0] if self.defn.user_laws else None
        self.law_raw = _law_table(self.defn)
        self.n_threads = n_threads
        #: the option loops every trial runs on (simulate.option_paths):
        #: the scenario set's, widened by check_ranges to what the tuned
        #: ranges can reach, so the trials share one compiled specialisation
        self.paths: tuple[bool, ...] | None = None

    def table(self, columns: Mapping[str, float]) -> np.ndarray:
        own = set(self.law.columns()) if self.law is not None else set()
        t = self.raw.copy()
        for nm, v in columns.items():
            if nm not in own:
                t[:, column(nm)] = v
        resolve(t)
        validate_table(t)
        return t

    def law_values(self, columns: Mapping[str, float]) -> np.ndarray | None:
        """The user law's columns with a candidate's values, each rule checked."""
        if self.law is None:
            return None
        from quadsmc.laws import law_table
        assert self.law_raw is not None
        cols = self.law.columns()
        over: dict[str, object] = {c: self.law_raw[:, k] for k, c in enumerate(cols)}
        over.update((nm, v) for nm, v in columns.items() if nm in over)
        return law_table(self.law, len(self.raw), over)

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
            self.law_values(cols)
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
            vals = self.law_values(columns)
        except ParameterError as exc:
            pen = [-PENALTY if o.direction == "maximize" else PENALTY for o in tdef.objectives]
            return Score(pen, {}, [PENALTY] * len(tdef.constraints), invalid=str(exc))
        paths = self.paths
        if paths is not None:   # a trial outside the gathered set widens it, never fails
            paths = union(paths, option_paths(t))
        t0 = time.perf_counter()
        if self.law is None:
            metrics = run_table(t, n_threads=self.n_threads, validate=False, paths=paths).metrics
        else:
            from quadsmc.laws import run_table as run_law
            metrics = run_law(t, self.law, vals, n_threads=self.n_threads, paths=paths,
                              validate=False).metrics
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
