"""``quadsweep compare``'s table: per controller, the success rate with its
interval and the tracking and effort metrics aggregated over the channels."""
from __future__ import annotations

import numpy as np

from quadsmc.core import layout as L
from quadsmc.results.summary import binomial_interval, category_labels, require_columns

# ---------------------------------------------------------------------------
# controller comparison
# ---------------------------------------------------------------------------
ANGLE_CHANNELS = ("roll", "pitch", "yaw")


def comparison_columns(df):
    """Per-sample summary quantities for comparing controllers (adds columns):
    ``rms_e_angles`` [rad] worst late RMS error of roll/pitch/yaw,
    ``tv_u_torques`` [N·m/s] summed chattering index of U2..U4,
    ``rms_u_torques`` [N·m] RMS torque effort (root of the summed squares)."""
    out = df.copy()
    out["rms_e_angles"] = df[[f"rms_e_late_{c}" for c in ANGLE_CHANNELS]].max(axis=1, skipna=False)
    out["tv_u_torques"] = df[[f"tv_u_{c}" for c in ANGLE_CHANNELS]].sum(axis=1)
    out["rms_u_torques"] = np.sqrt((df[[f"rms_u_{c}" for c in ANGLE_CHANNELS]] ** 2).sum(axis=1))
    return out


def compare_table(df):
    """One row per controller: success rate with its 95 % Wilson interval,
    divergence rate, the share of samples that succeeded on infeasible thrust
    (NaN when the file records no feasibility); median and 95th percentile of
    the late RMS errors; median chattering and effort. The quantiles are over
    the samples that did not diverge."""
    import pandas as pd
    require_columns(df.columns, "compare", ["success", "diverged", "controller",
                                            *(f"{k}_{c}" for k in ("rms_e_late", "tv_u", "rms_u")
                                              for c in L.CHANNELS)],
                    "the comparison table needs them")
    d = comparison_columns(df)
    labels = np.asarray(category_labels(d, "controller").astype(object))
    feasible = d["feasible"].to_numpy(float) if "feasible" in d.columns else None
    rows = []
    order = list(category_labels(d, "controller").categories)   # built-in laws, then users'
    for name in [c for c in order if (labels == c).any()]:
        sel = labels == name
        g = d[sel]
        ok = g[~g["diverged"].to_numpy(bool)]
        succ = g["success"].to_numpy(bool)

        def q(col, p, ok=ok):
            v = ok[col].to_numpy(float)
            v = v[np.isfinite(v)]
            return float(np.quantile(v, p)) if v.size else np.nan
        lo, hi = binomial_interval(int(succ.sum()), len(g))
        bad = (float((succ & (feasible[sel] == 0.0)).mean()) if feasible is not None
               else np.nan)
        rows.append({
            "controller": name, "n": len(g), "success_rate": float(succ.mean()),
            "success_ci_lo": lo, "success_ci_hi": hi,
            "diverged_rate": float(g["diverged"].mean()), "success_infeasible_rate": bad,
            "rms_e_angles_p50": q("rms_e_angles", 0.5), "rms_e_angles_p95": q("rms_e_angles", 0.95),
            "rms_e_alt_p50": q("rms_e_late_alt", 0.5), "rms_e_alt_p95": q("rms_e_late_alt", 0.95),
            "tv_u_torques_p50": q("tv_u_torques", 0.5), "tv_u_alt_p50": q("tv_u_alt", 0.5),
            "rms_u_torques_p50": q("rms_u_torques", 0.5), "rms_u_alt_p50": q("rms_u_alt", 0.5),
        })
    return pd.DataFrame(rows, columns=list(COMPARE_COLUMNS))


#: the columns of :func:`compare_table`, in order (its CSV header)
COMPARE_COLUMNS = ("controller", "n", "success_rate", "success_ci_lo", "success_ci_hi",
                   "diverged_rate", "success_infeasible_rate", "rms_e_angles_p50",
                   "rms_e_angles_p95", "rms_e_alt_p50", "rms_e_alt_p95", "tv_u_torques_p50",
                   "tv_u_alt_p50", "rms_u_torques_p50", "rms_u_alt_p50")


COMPARE_UNITS = {"rms_e_angles": "rad", "rms_e_alt": "m", "tv_u_torques": "N·m/s",
                 "tv_u_alt": "N/s", "rms_u_torques": "N·m", "rms_u_alt": "N"}
