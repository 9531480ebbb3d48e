"""Held-out validation: the candidates (and the defaults) run on a fresh
scenario set drawn with another seed, so a gain that only fits the tuning
set shows it."""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from quadsmc.study.definition import SweepDef
from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.goals import wilson_interval
from quadsmc.tuning.scoring import Score, Scorer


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
