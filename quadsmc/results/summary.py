"""Summaries of a result table: success rates with Wilson intervals and
metric quantiles, overall and per group of a parameter (categories, grid
values or bins), the tables ``quadsweep summarize`` prints (docs/results.md)."""
from __future__ import annotations

import math
import statistics
from pathlib import Path

import numpy as np

from quadsmc.core import layout as L
from quadsmc.errors import UserError
from quadsmc.results.columns import unit_of
from quadsmc.results.files import _parts_of, _read_table
from quadsmc.scenario.specs import MODE, SPECS, format_value

# ---------------------------------------------------------------------------
# summaries
# ---------------------------------------------------------------------------
QUANTILES = (0.05, 0.5, 0.95)
#: confidence level of every success-rate interval (Wilson score, :func:`wilson`)
CI_LEVEL = 0.95
#: a numeric column with at most this many distinct values, each used twice or
#: more on average (or holding ±inf), is a grid: grouped by value, never binned
MAX_GRID_VALUES = 100
#: most groups one summary may have (the product over the split and --by)
MAX_GROUPS = 10_000
#: ``controller`` is the label twin of ``control.kind`` (sweep files carry both)
_TWIN = {"controller": "control.kind", "control.kind": "controller"}


def is_numeric(col) -> bool:
    """A column that reads as numbers (bool included), not labels."""
    import pandas as pd
    return pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col)


def metric_columns(df) -> list[str]:
    """The metric columns present in a result frame, in the kernel's order."""
    names = list(L.METRIC_NAMES) + [m for m in FEASIBILITY_METRICS if m not in L.METRIC_NAMES]
    return [m for m in names if m in df.columns and m not in OUTCOME_FLAGS]


#: metric columns that are flags or codes, counted and never summarised by
#: quantiles: the divergence flag, test and channel (docs/results.md), feasibility
OUTCOME_FLAGS = ("diverged", "diverged_by", "diverged_channel", "feasible")


#: the actuator-demand metrics (the flag ``feasible`` is counted, not summarised)
FEASIBILITY_METRICS = ("max_rotor_speed", "max_thrust_weight", "feasible")


def wilson(k, n, z: float):
    """Wilson score interval of ``k`` successes in ``n`` trials for the normal
    quantile ``z``, in Newcombe's (1998) form, the one
    ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`` evaluates
    (``tests/test_results.py`` holds the two to 1e-12): centre
    ``(2 n p + z²) / (2 (n + z²))``, half-width ``z √(4 n p q + z²) / (2 (n + z²))``,
    with the ends exactly 0 at ``k = 0`` and 1 at ``k = n``; NaN where ``n <= 0``.

    Written out rather than taken from scipy.stats because importing
    scipy.stats costs a summary about half a second. Arrays broadcast; the result is
    a pair of float arrays (0-d for scalars).
    """
    ka, na = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = ka / na
        denom = 2.0 * (na + z * z)
        centre = (2.0 * na * p + z * z) / denom
        delta = z / denom * np.sqrt(4.0 * na * p * (1.0 - p) + z * z)
        lo = np.where(ka == 0, 0.0, centre - delta)
        hi = np.where(ka == na, 1.0, centre + delta)
    empty = ~(na > 0)
    return np.where(empty, np.nan, lo), np.where(empty, np.nan, hi)


def binomial_interval(k, n, level: float = CI_LEVEL):
    """Wilson score interval of a success rate: ``k`` successes in ``n`` trials,
    at confidence ``level`` (two-sided; :func:`wilson` with the normal
    quantile of ``(1 + level) / 2``). NaN where ``n == 0``. Scalars give a
    ``(lo, hi)`` pair of floats, arrays a pair of arrays of their shape.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level: must be in (0, 1), got {level!r}")
    lo, hi = wilson(k, n, statistics.NormalDist().inv_cdf(0.5 + 0.5 * level))
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


# categories, grids and bins ------------------------------------------------
def mode_spec(name: str):
    """The ParamSpec of a mode parameter (control.kind, ...), else None."""
    spec = SPECS.get(name)
    return spec if spec is not None and spec.kind == MODE else None


def is_categorical(df, name: str) -> bool:
    """A mode parameter (stored as code or label) or a label column.

    Read from the column's dtype, not the column: ``df[name]`` copies
    ``df.attrs`` (pandas deep-copies it into every column it hands out), and
    a result frame's attrs hold a unit per column."""
    return _categorical(name, df.dtypes[name])


def _categorical(name: str, dtype) -> bool:
    return mode_spec(name) is not None or not is_numeric(dtype)


def category_labels(df, name: str):
    """Column ``name`` as an ordered pandas Categorical of labels.

    A mode may be stored as its float code (0.0, 1.0, ...: turned into labels
    with the parameter's choice table in params.py) or as labels (strings or a
    Categorical). Categories follow the choice table's order (other labels
    after, sorted) and only those present are kept; missing values stay missing.
    """
    import pandas as pd
    col = df[name]
    spec = mode_spec(name)
    if is_numeric(col):
        v = col.to_numpy(float)
        text = [None if np.isnan(x) else (format_value(spec, x) if spec else f"{x:.4g}")
                for x in v]
    else:
        text = [None if pd.isna(x) else str(x) for x in col.astype(object)]
    if spec is not None:
        order = list(spec.choices)
    elif isinstance(col.dtype, pd.CategoricalDtype):
        order = [str(c) for c in col.cat.categories]
    else:
        order = []
    present = {t for t in text if t is not None}
    cats = [c for c in order if c in present] + sorted(present - set(order))
    return pd.Categorical(text, categories=cats, ordered=True)


def split_columns(df, exclude=()) -> list[str]:
    """The categorical columns that vary in ``df`` (two labels or more): every
    summary and figure is split by them, never pooled. ``controller`` is
    dropped when ``control.kind`` is there (the same thing); a column in
    ``exclude`` (or its twin) is left out."""
    skip = set(exclude) | {_TWIN[e] for e in exclude if e in _TWIN}
    # a user law's samples have no control.kind: then controller, which names every law, splits
    users = "controller" in df.columns and "control.kind" in df.columns and \
        bool(df["control.kind"].isna().any())
    out = []
    dtypes = df.dtypes
    for name in df.columns:
        if name in skip or (name == "controller" and "control.kind" in df.columns and not users) \
                or (name == "control.kind" and users):
            continue
        if _categorical(name, dtypes[name]) and df[name].nunique(dropna=True) > 1:
            out.append(name)
    return out


def is_grid(x: np.ndarray, bins: int) -> bool:
    """Whether numbers ``x`` are grouped by value: no more distinct values
    than ``bins``, or at most MAX_GRID_VALUES of them that repeat (each used
    twice or more on average, as a grid's do) or include ±inf (no limit)."""
    values = np.unique(x[~np.isnan(x)])
    return bool(values.size <= bins or (values.size <= MAX_GRID_VALUES and (
        2 * values.size <= x.size or not np.isfinite(values).all())))


#: a numeric column whose sampling no sweep definition records is binned on a
#: log scale when its finite values are all positive and span more than this
#: ratio (one decade)
LOG_SPAN = 10.0


def sampled_log(df, name: str, meta: dict | None = None) -> bool:
    """Whether column ``name`` is binned on a log scale: the sweep definition
    in ``meta`` (default ``df.attrs["quadsmc"]``) draws it ``loguniform``;
    a definition that draws it otherwise says no; without either, its finite
    values are all positive, span more than :data:`LOG_SPAN`, and their
    median lies nearer (in log10) the geometric than the arithmetic middle of
    their range: they spread evenly in log, as log-uniform draws do (the
    median of uniform draws over 0.5 .. 8 is near 4.25, of log-uniform ones
    near 2)."""
    from quadsmc.errors import QuadsmcError
    from quadsmc.scenario.specs import expand_name
    meta = df.attrs.get("quadsmc") if meta is None else meta
    for entry in ((meta or {}).get("sweep") or {}).get("vary") or []:
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            continue
        try:
            names = expand_name(entry["name"])
        except QuadsmcError:            # another version's names: not this column's record
            continue
        if name in names:
            return entry.get("dist") == "loguniform"
    if name not in df.columns or not is_numeric(df[name]):
        return False
    x = df[name].to_numpy(float)
    x = x[np.isfinite(x)]
    if not (x.size and x.min() > 0 and x.max() > LOG_SPAN * x.min()):
        return False
    lo, hi, med = math.log10(x.min()), math.log10(x.max()), math.log10(float(np.median(x)))
    return abs(med - 0.5 * (lo + hi)) < abs(med - math.log10(0.5 * (x.min() + x.max())))


def levels_of(df, name: str, bins: int, option: str = "--by", log: bool = False):
    """How column ``name`` groups rows: ``(codes, kind, labels, lo, hi)``.

    ``codes`` (one int per row, -1 where missing) index ``labels``. ``kind`` is
    ``category`` (a mode or label column, one group per label), ``grid`` (one
    group per exact value, see :func:`is_grid`) or ``bins`` (``bins``
    equal-width bins over the finite values, ``pandas.cut``, left-closed, the
    last one closed) or, with ``log`` and positive values, ``log bins`` (the
    same with edges equally spaced in log10, ``numpy.geomspace``).
    ``lo``/``hi`` are each group's bounds (the value of a grid level, NaN for
    a category).
    """
    import pandas as pd
    if is_categorical(df, name):
        cat = category_labels(df, name)
        labels = list(cat.categories)
        nan = [np.nan] * len(labels)
        return np.asarray(cat.codes, int), "category", labels, nan, list(nan)
    x = df[name].to_numpy(float)
    values = np.unique(x[~np.isnan(x)])
    if values.size == 0:
        raise UserError(f"{option} {name}: the column has no values")
    if is_grid(x, bins):
        codes = np.where(np.isnan(x), -1, np.searchsorted(values, x))
        vs = [float(v) for v in values]
        return codes, "grid", [f"{v:.4g}" for v in vs], vs, list(vs)
    finite = values[np.isfinite(values)]
    log = bool(log and finite[0] > 0)
    edges = (np.geomspace if log else np.linspace)(finite[0], finite[-1], bins + 1)
    edges[0], edges[-1] = finite[0], finite[-1]       # exact ends (geomspace rounds them)
    cut_edges = edges.copy()
    cut_edges[-1] = np.nextafter(edges[-1], np.inf)      # the last bin closed
    codes = pd.cut(x, cut_edges, right=False, labels=False)
    codes = np.where(np.isfinite(x), np.nan_to_num(codes, nan=-1), -1).astype(int)
    labels = [f"[{a:.4g}, {b:.4g}" + ("]" if k == bins - 1 else ")")
              for k, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]
    return (codes, "log bins" if log else "bins", labels, [float(e) for e in edges[:-1]],
            [float(e) for e in edges[1:]])


def _check_column(df, name: str, option: str) -> None:
    if name not in df.columns:
        import difflib
        close = difflib.get_close_matches(name, [str(c) for c in df.columns], n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UserError(f"{option} {name if name.strip() else repr(name)}: not a column of this "
                        f"result{hint}")


#: the columns every summary of a sweep needs (rates: success and divergence)
SUMMARY_COLUMNS = ("success", "diverged")


def require_columns(columns, where, names, purpose: str) -> None:
    """Refuse a file lacking any of ``names``: one line naming the file
    (``where``), every missing column and what needs them."""
    have = set(columns)
    missing = [n for n in dict.fromkeys(names) if n not in have]
    if missing:
        raise UserError(f"{where}: missing column{'s' if len(missing) > 1 else ''} "
                        f"{', '.join(missing)} ({purpose})")


def grouping(df, keys: list[str], bins: int):
    """Rows grouped by every column of ``keys`` at once (the cartesian
    product of their levels, see :func:`levels_of`): ``(group index per row,
    -1 where a key is missing; one dict per group naming its level of each
    key as ``key`` (label), ``key.lo``, ``key.hi``)``."""
    import itertools
    per = [levels_of(df, k, bins) for k in keys]
    total = math.prod(len(p[2]) for p in per)
    if total > MAX_GROUPS:
        raise UserError(f"--by: {' x '.join(keys)} make {total} groups; at most {MAX_GROUPS} "
                        "(fewer --by or --bins)")
    flat = np.zeros(len(df), int)
    valid = np.ones(len(df), bool)
    for codes, _, labels, _, _ in per:
        flat = flat * len(labels) + np.maximum(codes, 0)
        valid &= codes >= 0
    flat = np.where(valid, flat, -1)
    combos = []
    for combo in itertools.product(*[range(len(p[2])) for p in per]):
        row = {}
        for k, (_, _, labels, lo, hi), j in zip(keys, per, combo):
            row[k], row[f"{k}.lo"], row[f"{k}.hi"] = labels[j], lo[j], hi[j]
        combos.append(row)
    return flat, combos


#: the rates table's count of each divergence test (the codes of
#: ``core.layout.DIVERGENCE`` 1..4 that the ``diverged_by`` column holds)
DIVERGED_BY_COLUMNS = ("diverged_nonfinite", "diverged_phi", "diverged_theta", "diverged_alt")


def _outcome_counts(diverged_by, sat_fraction, ceiling=None) -> dict:
    """A group's samples by the divergence test that ended them
    (:data:`DIVERGED_BY_COLUMNS`), those that hit a rotor-speed limit
    (``saturated``: sat_fraction > 0, at least one step with a rotor's
    command clipped to rotor.omega_min or rotor.omega_max) and, of those, the
    ones that ran out of thrust (``out_of_thrust``: ``ceiling`` is 1, a rotor
    commanded to rotor.omega_max itself); NaN where the file records none
    (for ``out_of_thrust``, also where every rotor of the group is unbounded)."""
    row: dict = {}
    for k, name in enumerate(DIVERGED_BY_COLUMNS, start=1):
        row[name] = np.nan if diverged_by is None else int((diverged_by == k).sum())
    if ceiling is not None and np.isnan(ceiling).all():
        ceiling = None      # unbounded rotors only: no ceiling to run into
    for name, hit in (("saturated", None if sat_fraction is None else sat_fraction > 0),
                      ("out_of_thrust", None if ceiling is None else ceiling == 1.0)):
        if hit is None:
            row.update({name: np.nan, f"{name}_rate": np.nan})
        else:
            k = int(hit.sum())
            row.update({name: k, f"{name}_rate": k / hit.size if hit.size else np.nan})
    return row


def reached_ceiling(max_rotor_speed, omega_max) -> np.ndarray:
    """1.0 for a sample whose largest commanded rotor speed (after the
    limits) is rotor.omega_max: the ceiling clipped a command, so the plant
    got less thrust than the law asked for; 0.0 for one that stayed below
    it; NaN for one with unbounded rotors (no ceiling). The applied speed is
    the limit itself (√(ω_max²) = ω_max in IEEE arithmetic); 1e-12 of slack
    all the same."""
    w = np.asarray(omega_max, float)
    m = np.asarray(max_rotor_speed, float)
    return np.where(np.isfinite(w), (m >= w * (1.0 - 1e-12)).astype(float), np.nan)


def _rate_row(key, success: np.ndarray, diverged: np.ndarray, feasible,
              diverged_by=None, sat_fraction=None, ceiling=None) -> dict:
    """One row of the rates table from a group's flags; ``feasible`` is None
    when the file records no feasibility (then its columns are NaN), and so
    for ``diverged_by`` and ``sat_fraction`` (:func:`_outcome_counts`)."""
    n = success.size
    succ = int(success.sum())
    lo, hi = binomial_interval(succ, n)
    row = {"group": key, "n": n, "success": succ, "success_rate": succ / n if n else np.nan,
           "success_ci_lo": lo, "success_ci_hi": hi,
           "diverged_rate": float(diverged.mean()) if n else np.nan,
           **_outcome_counts(diverged_by, sat_fraction, ceiling)}
    if feasible is None:
        row.update(success_infeasible=np.nan, success_infeasible_rate=np.nan,
                   feasible_success_rate=np.nan, feasible_success_ci_lo=np.nan,
                   feasible_success_ci_hi=np.nan)
        return row
    bad = int((success & (feasible == 0.0)).sum())        # NaN feasibility: neither
    good = int((success & (feasible == 1.0)).sum())
    flo, fhi = binomial_interval(good, n)
    row.update(success_infeasible=bad, success_infeasible_rate=bad / n if n else np.nan,
               feasible_success_rate=good / n if n else np.nan,
               feasible_success_ci_lo=flo, feasible_success_ci_hi=fhi)
    return row


def _quantile_row(key, metric: str, values: np.ndarray) -> dict:
    """One row of the quantiles table: a group's finite values of ``metric``."""
    v = values[np.isfinite(values)]
    q = np.quantile(v, QUANTILES) if v.size else [np.nan] * len(QUANTILES)
    return {"group": key, "metric": metric, "unit": unit_of(metric),
            "count": int(v.size), "p5": q[0], "p50": q[1], "p95": q[2],
            "max": float(v.max()) if v.size else np.nan}


def _tables(flags, keys, bins, metrics, values_of):
    """Rates and quantiles of ``flags`` (a frame with success, diverged,
    feasible if recorded, and the key columns) grouped by ``keys``."""
    import pandas as pd
    success = flags["success"].to_numpy(bool)
    diverged = flags["diverged"].to_numpy(bool)
    feasible = flags["feasible"].to_numpy(float) if "feasible" in flags.columns else None
    div_by = flags["diverged_by"].to_numpy(float) if "diverged_by" in flags.columns else None
    sat = flags["sat_fraction"].to_numpy(float) if "sat_fraction" in flags.columns else None
    ceiling = (reached_ceiling(flags["max_rotor_speed"], flags["rotor.omega_max"])
               if {"max_rotor_speed", "rotor.omega_max"} <= set(flags.columns) else None)
    if keys:
        flat, combos = grouping(flags, keys, bins)
        groups = [(g, flat == g, combo) for g, combo in enumerate(combos)]
    else:
        groups = [("all", np.ones(len(flags), bool), {})]
    rates = []
    for g, sel, combo in groups:
        row = _rate_row(g, success[sel], diverged[sel],
                        None if feasible is None else feasible[sel],
                        None if div_by is None else div_by[sel], None if sat is None else sat[sel],
                        None if ceiling is None else ceiling[sel])
        rates.append({"group": g, **combo, **row})
    quants = []
    for m in metrics:
        v = values_of(m)
        quants += [{**combo, **_quantile_row(g, m, v[sel])} for g, sel, combo in groups]
    cols = ["group"] + [c for k in keys for c in (k, f"{k}.lo", f"{k}.hi")]
    quants = pd.DataFrame(quants)
    if len(quants):
        quants = quants[cols + [c for c in quants.columns if c not in cols]]
    return pd.DataFrame(rates), quants


def _by_list(by) -> list[str]:
    by = [] if by is None else ([by] if isinstance(by, str) else list(by))
    for k in by:
        if by.count(k) > 1:
            raise UserError(f"--by {k}: given twice")
    return by


def rate_columns() -> tuple[str, ...]:
    """The columns of a rates table that are not group keys."""
    return ("group", "n", "success", "success_rate", "success_ci_lo", "success_ci_hi",
            "diverged_rate", *DIVERGED_BY_COLUMNS, "saturated", "saturated_rate",
            "out_of_thrust", "out_of_thrust_rate",
            "success_infeasible", "success_infeasible_rate",
            "feasible_success_rate", "feasible_success_ci_lo", "feasible_success_ci_hi")


def summarize(df, by=None, bins: int = 10, metrics: list[str] | None = None, split: bool = True):
    """Success rates and metric quantiles, overall or per group.

    ``by`` is a column name or a list of them: the rows are grouped by all of
    them at once (one group per combination of their levels: labels of a
    categorical column, values of a grid, equal-width bins otherwise; see
    :func:`levels_of`). With ``split`` (the default) the groups are also split
    by every categorical column that varies in ``df`` (:func:`split_columns`),
    so that controllers or switching laws are never pooled.

    Returns ``(rates, quantiles)``: ``rates`` has one row per group with its
    key columns (``K``: label, ``K.lo``/``K.hi``: bounds), ``n, success,
    success_rate``, the 95 % Wilson interval ``success_ci_lo/hi``,
    ``diverged_rate``, the samples each divergence test ended
    (:data:`DIVERGED_BY_COLUMNS`), those that hit a rotor-speed limit
    (``saturated``, ``saturated_rate``), those of them that ran out of thrust
    (``out_of_thrust``, ``out_of_thrust_rate``: a rotor commanded to
    rotor.omega_max, :func:`reached_ceiling`), and the feasibility columns (``success_infeasible``:
    successes whose ``feasible`` is 0, its rate among all ``n``, and
    ``feasible_success_rate`` with its interval; NaN when the file records no
    feasibility). ``quantiles`` has one row per group and metric with
    ``count`` (finite values), ``p5, p50, p95, max``: quantiles over finite
    values (a diverged sample's late metrics are NaN).
    """
    from quadsmc.limits import MAX_BINS, whole_number
    by = _by_list(by)
    for k in by:
        _check_column(df, k, "--by")
        if k in rate_columns():
            raise UserError(f"--by {k}: names a column of the rates table itself; filter on it "
                            f"instead (--where {k}=True)")
    whole_number("--bins", bins, 1, MAX_BINS)
    metrics = metric_columns(df) if metrics is None else metrics
    for m in metrics:
        _check_column(df, m, "--metric")
        if not is_numeric(df[m]):
            raise UserError(f"--metric {m}: holds labels, not numbers; group by it instead "
                            f"(--by {m}) or filter it (--where {m}=...)")
    keys = (split_columns(df, exclude=by) if split else []) + by
    return _tables(df, keys, bins, metrics, lambda m: df[m].to_numpy(float))


def summarize_file(path: Path, metrics: list[str]):
    """:func:`summarize` (no ``by``, split by the varied categorical columns)
    of a result file, reading one metric column at a time so that memory stays
    flat in the number of metrics. Metrics the file lacks are skipped."""
    import pandas as pd
    import pyarrow.parquet as pq
    path = Path(path)
    files = _parts_of(path) if path.is_dir() else [path]
    names = set(pq.read_schema(files[0]).names)
    require_columns(names, path, SUMMARY_COLUMNS, "a summary's rates need success and diverged")

    def column(name):
        return np.concatenate([_read_table(f, columns=[name]).column(0).to_numpy(
            zero_copy_only=False) for f in files])
    cats = [n for n in list(SPECS) + ["controller"] if n in names and
            (mode_spec(n) is not None or n == "controller")]
    flags = pd.DataFrame({n: column(n) for n in ["success", "diverged"] + cats
                          + [f for f in ("feasible", "diverged_by", "sat_fraction",
                                         "max_rotor_speed", "rotor.omega_max") if f in names]})
    keys = split_columns(flags)
    return _tables(flags, keys, 10, [m for m in metrics if m in names],
                   lambda m: column(m).astype(float))


def varied_columns(df, meta: dict) -> list[str]:
    """The varied parameters a file names that it holds, in its order."""
    return [v for v in meta.get("varied", []) if v in df.columns]


def label_of(df, column: str) -> str:
    """An axis label: the column and its unit (from the file when it was read
    with :func:`read_results`, else :func:`unit_of`)."""
    unit = (df.attrs.get("units") or {}).get(column) or unit_of(column)
    return f"{column} [{unit}]"


def _is_number_column(col) -> bool:
    import pandas as pd
    return pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)


def _number(text: str) -> float | None:
    try:
        return float(text.strip())
    except ValueError:
        return None


def where(df, assignments: list[str]):
    """Rows whose column equals the value of each ``NAME=VALUE``; a mode may
    be given by label or code and stored as either."""
    from quadsmc.scenario.specs import parse_value
    for text in assignments:
        name, sep, value = text.partition("=")
        name = name.strip()
        if not sep:
            raise UserError(f"--where {text}: expected NAME=VALUE")
        if name not in df.columns:
            raise UserError(f"--where {name}: not a column of this result")
        if mode_spec(name) is not None:
            code = parse_value(name, value.strip())
            label = format_value(SPECS[name], code)
            df = df[np.asarray(category_labels(df, name).astype(object)) == label]
        elif name in SPECS and is_numeric(df[name]):
            df = df[df[name].to_numpy(float) == parse_value(name, value.strip())]
        elif _is_number_column(df[name]) and _number(value) is not None:   # diverged_by=4
            df = df[df[name].to_numpy(float) == _number(value)]
        else:
            df = df[df[name].astype(str) == value.strip()]
        if df.empty:
            raise UserError(f"--where {text}: no sample matches")
    return df


