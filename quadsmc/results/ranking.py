"""Which varied parameters explain success: mutual information between
success and each parameter's groups, and the pair a success map is drawn over."""
from __future__ import annotations

import math

import numpy as np

from quadsmc.results.summary import (
    _TWIN,
    _check_column,
    category_labels,
    grouping,
    is_categorical,
    is_grid,
    is_numeric,
    split_columns,
)


# ---------------------------------------------------------------------------
# the drivers of failure
# ---------------------------------------------------------------------------
def _same_column(a, b) -> bool:
    if is_numeric(a) and is_numeric(b):
        x, y = a.to_numpy(float), b.to_numpy(float)
        return bool(np.array_equal(x, y, equal_nan=True))
    return bool((a.astype(str) == b.astype(str)).all())


def _mutual_information(x: np.ndarray, s: np.ndarray) -> float:
    """Plug-in mutual information in bits between group codes ``x`` and
    flags ``s``, less its bias under independence, (kx−1)(ks−1)/(2 n ln 2)
    (Miller–Madow), floored at 0."""
    n = x.size
    if n == 0:
        return 0.0
    _, xi = np.unique(x, return_inverse=True)
    _, si = np.unique(s, return_inverse=True)
    table = np.zeros((xi.max() + 1, si.max() + 1))
    np.add.at(table, (xi, si), 1.0)
    p = table / n
    px, ps = p.sum(1, keepdims=True), p.sum(0, keepdims=True)
    nz = p > 0
    mi = float((p[nz] * np.log2(p[nz] / (px @ ps)[nz])).sum())
    bias = (table.shape[0] - 1) * (table.shape[1] - 1) / (2 * n * math.log(2))
    mi -= bias
    return mi if mi > 1e-12 else 0.0     # rounding leaves ~1e-16 for independent columns


def driver_codes(df, name: str, bins: int):
    """Groups of ``name`` for ranking: labels of a categorical column,
    values of a grid, else ``bins`` equal-count bins (``pandas.qcut``);
    ``(codes, kind)``, code -1 where missing."""
    import pandas as pd
    if is_categorical(df, name):
        return np.asarray(category_labels(df, name).codes, int), "category"
    x = df[name].to_numpy(float)
    if is_grid(x, bins):
        values = np.unique(x[~np.isnan(x)])
        return np.where(np.isnan(x), -1, np.searchsorted(values, x)), "grid"
    codes = pd.qcut(pd.Series(x).where(np.isfinite(x)), bins, labels=False, duplicates="drop")
    return codes.fillna(-1).to_numpy(int), "equal-count bins"


#: one line saying how :func:`rank_drivers` ranks (printed with the ranking)
RANK_METHOD = ("mutual information in bits between success and the parameter's groups - labels, "
               "grid values or equal-count bins - bias-corrected, within each combination of the "
               "other categorical parameters; spread = highest minus lowest group success rate")


def rank_drivers(df, params: list[str], bins: int = 10):
    """Rank parameters by how much they explain success.

    Method: each parameter is cut into groups (labels of a categorical one,
    values of a grid, else ``bins`` equal-count bins); its score is the mutual
    information in bits between that group and the success flag, bias-corrected
    (Miller–Madow) and averaged over the strata of the *other* varied
    categorical columns weighted by their sizes (a conditional mutual
    information: controllers are not pooled). ``spread`` is the largest minus
    the smallest group success rate, averaged over the strata the same way.
    Identical columns (``dist.*.x`` varied together) count once, the others
    named in ``same_as``; a parameter held at one value is left out.

    Returns a DataFrame sorted by ``mutual_information`` (then ``spread``),
    one row per parameter: ``parameter, same_as, kind, groups,
    mutual_information, spread, categorical``.
    """
    import pandas as pd

    from quadsmc.limits import MAX_BINS, whole_number
    whole_number("--bins", bins, 2, MAX_BINS)
    classes: list[list[str]] = []
    for p in dict.fromkeys(params):
        _check_column(df, p, "rank")
        for c in classes:
            if _same_column(df[c[0]], df[p]):
                c.append(p)
                break
        else:
            classes.append([p])
    s = df["success"].to_numpy(bool)
    cats = split_columns(df)
    rows = []
    for names in classes:
        p = names[0]
        codes, kind = driver_codes(df, p, bins)
        others = [c for c in cats if c not in names and _TWIN.get(c) not in names]
        strata = grouping(df, others, bins)[0] if others else np.zeros(len(df), int)
        mi = spread = 0.0
        used = 0
        for st in np.unique(strata[strata >= 0]):
            sel = (strata == st) & (codes >= 0)
            k = int(sel.sum())
            if k == 0:
                continue
            mi += k * _mutual_information(codes[sel], s[sel])
            rates = [s[sel & (codes == c)].mean() for c in np.unique(codes[sel])]
            spread += k * (max(rates) - min(rates))
            used += k
        if np.unique(codes[codes >= 0]).size < 2:
            continue                         # held at one value (e.g. by --where): no driver
        rows.append({"parameter": p, "same_as": ", ".join(names[1:]), "kind": kind,
                     "groups": int(np.unique(codes[codes >= 0]).size),
                     "mutual_information": mi / used if used else 0.0,
                     "spread": spread / used if used else 0.0,
                     "categorical": kind == "category"})
    out = pd.DataFrame(rows, columns=["parameter", "same_as", "kind", "groups",
                                      "mutual_information", "spread", "categorical"])
    return out.sort_values(["mutual_information", "spread"], ascending=False,
                           kind="stable").reset_index(drop=True)


def boundary_pair(ranking) -> tuple[str, str] | None:
    """The two numeric parameters that explain success best (the axes of the
    success map), or None when fewer than two numeric parameters vary."""
    top = [r.parameter for r in ranking.itertuples() if not r.categorical]
    return (top[0], top[1]) if len(top) >= 2 else None


def declared_ties(meta: dict) -> list[list[str]]:
    """The parameters a sweep's definition ties together: the names each
    ``[vary]`` pattern with a ``*`` expands to (``gain.*.beta``: one drawn
    value on every channel), from the result's metadata (``meta["sweep"]``;
    none for a file without a sweep definition)."""
    from quadsmc.errors import QuadsmcError
    from quadsmc.scenario.specs import expand_name
    vary = (meta.get("sweep") or {}).get("vary") or []
    out = []
    for entry in vary:
        pattern = entry.get("name") if isinstance(entry, dict) else None
        if isinstance(pattern, str) and "*" in pattern:
            try:
                out.append(expand_name(pattern))
            except QuadsmcError:       # a pattern of another version's names: no tie known
                continue
    return out


def tied_groups(df, names: list[str], meta: dict | None = None) -> list[list[str]]:
    """``names`` in groups of tied parameters: declared together by one sweep
    pattern (:func:`declared_ties`) or holding identical columns. Groups keep
    the order of ``names`` (a group where its first member is, the members in
    order); a parameter tied to nothing is a group of one."""
    declared = {nm: i for i, group in enumerate(declared_ties(meta or {})) for nm in group}
    groups: list[list[str]] = []
    tag: list[int | None] = []
    for p in dict.fromkeys(names):
        for g, t in zip(groups, tag):
            if (t is not None and declared.get(p) == t) or _same_column(df[g[0]], df[p]):
                g.append(p)
                break
        else:
            groups.append([p])
            tag.append(declared.get(p))
    return groups


def group_name(names: list[str]) -> str:
    """A file-name part for a group of tied parameters: the one name, the
    channels joined where the names differ only in their channel
    (``gain.roll+pitch+yaw+alt.beta``), else the names joined by ``+``."""
    from quadsmc.core import layout as L
    if len(names) == 1:
        return names[0]
    parts = [n.split(".") for n in names]
    if len({len(p) for p in parts}) == 1:
        differ = [k for k in range(len(parts[0])) if len({p[k] for p in parts}) > 1]
        if len(differ) == 1 and all(p[differ[0]] in L.CHANNELS for p in parts):
            k = differ[0]
            return ".".join(parts[0][:k] + ["+".join(p[k] for p in parts)] + parts[0][k + 1:])
    return "+".join(names)


def metrics_name(metrics: list[str]) -> str:
    """A file-name part for the metrics of one figure: the metric, the stem
    shared by one metric per channel (``rms_e_late``), else joined by ``+``."""
    from quadsmc.core import layout as L
    if len(metrics) == 1:
        return metrics[0]
    stems = {m.rsplit("_", 1)[0] for m in metrics}
    if len(stems) == 1 and all(m.rsplit("_", 1)[-1] in L.CHANNELS for m in metrics):
        return stems.pop()
    return "+".join(metrics)
