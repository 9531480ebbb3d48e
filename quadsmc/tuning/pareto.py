"""After the search: the trials as a table, the best trial (one objective)
or the Pareto set (several), and each candidate's figures beside the
defaults'."""
from __future__ import annotations

import math

import numpy as np

from quadsmc.scenario.params import resolve
from quadsmc.scenario.specs import MODE, SPECS, column, expand_name, format_value
from quadsmc.tuning.definition import TuneDef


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
    out: dict[str, float | str] = {}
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
    out: dict[str, float | str] = {}
    for p in tdef.params:
        if p.law_columns:      # a user law's parameter: the scenario set's value, else the default
            law = tdef.scenarios.user_laws[0]
            nm = p.law_columns[0]
            out[p.name] = float(tdef.scenarios.law_values(law, {}, 0, 1)[0, law.columns().index(nm)])
            continue
        for pat in (p.name.split("/") if p.kind == "pq" else [p.name]):
            nm = expand_name(pat)[0]
            spec = SPECS[nm]
            v = float(base[column(nm)])
            out[pat] = format_value(spec, v) if spec.kind == MODE else v
    return out
