"""Parquet in and out: units in the column metadata, the recipe in the file's
key-value metadata, atomic writes, and summaries of a result table.

A quadsmc Parquet file carries the key ``quadsmc`` in its schema metadata: a
JSON object with the package, numba and numpy versions, the creation time and
whatever describes the run (sweep definition, seed, dt, horizon, ...).
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import statistics
from pathlib import Path

import numpy as np

from . import nesting, owned, store
from .core import layout as L
from .errors import UserError
from .owned import META_KEY
from .params import MODE, OUTPUT_UNIT, RATE_UNIT, SPECS, STATE_UNIT, format_value

# ---------------------------------------------------------------------------
# units
# ---------------------------------------------------------------------------
_U_UNIT = {"roll": "N·m", "pitch": "N·m", "yaw": "N·m", "alt": "N"}
_METRIC_UNIT = {
    "max_abs_e": OUTPUT_UNIT, "max_abs_e_late": OUTPUT_UNIT, "rms_e": OUTPUT_UNIT, "rms_e_late": OUTPUT_UNIT, "final_abs_e": OUTPUT_UNIT,
    "settle_time": dict.fromkeys(L.CHANNELS, "s"), "max_abs_u": _U_UNIT, "rms_u": _U_UNIT,
    "tv_u": {ch: u + "/s" for ch, u in _U_UNIT.items()}, "rms_dtilde_late": RATE_UNIT,
}
_METRIC_HELP = {
    "max_abs_e": "largest |x - ref| over the run",
    "max_abs_e_late": "largest |x - ref| over the second half",
    "rms_e": "RMS of x - ref over the run",
    "rms_e_late": "RMS of x - ref over the second half (steady state)",
    "final_abs_e": "|x - ref| at the horizon (NaN if diverged)",
    "settle_time": "time after which |x - ref| stays below metric.<ch>.band (NaN: never)",
    "max_abs_u": "largest |applied input|",
    "rms_u": "RMS of the applied input (control effort)",
    "tv_u": "total variation of the applied input per second (chattering index)",
    "rms_dtilde_late": "RMS of d - d-hat over the second half",
    "diverged": "1 if the sample diverged",
    "t_diverged": "time of divergence (NaN if it did not)",
    "sat_fraction": "fraction of control updates with a rotor clipped",
    "max_rotor_speed": "largest rotor speed commanded (after the rotor limits, before the motor lag)",
    "max_thrust_weight": "largest applied thrust over the weight, max U1/(m g)",
    "feasible": "1 if max_thrust_weight <= metric.thrust_weight_limit (a plausible vehicle)",
    "max_pos_e": "largest 3-D position error |p - p_ref| over the run",
    "rms_pos_e": "RMS 3-D position error over the run",
    "max_pos_e_late": "largest 3-D position error over the second half",
    "rms_pos_e_late": "RMS 3-D position error over the second half",
    "t_end": "last simulated time",
    "success": "not diverged and every channel settled into its band",
    "controller": "label of control.kind",
}
#: units of the metrics that have no channel
_GLOBAL_METRIC_UNIT = {"max_rotor_speed": "rad/s", "max_thrust_weight": "-", "feasible": "-",
                       "sat_fraction": "-", "max_pos_e": "m", "rms_pos_e": "m",
                       "max_pos_e_late": "m", "rms_pos_e_late": "m", "r_x": "m", "r_y": "m"}


def unit_of(column: str) -> str:
    """The unit of any column quadsmc writes ("-" for dimensionless)."""
    if column in SPECS:
        return SPECS[column].unit
    if column in STATE_UNIT:
        return STATE_UNIT[column]
    if column in _GLOBAL_METRIC_UNIT:
        return _GLOBAL_METRIC_UNIT[column]
    if column in ("t", "t_diverged", "t_end"):
        return "s"
    if column in ("U1",):
        return "N"
    if column in ("U2", "U3", "U4"):
        return "N·m"
    for prefix, units in (("dhat_", RATE_UNIT), ("d_", RATE_UNIT), ("s_", OUTPUT_UNIT),
                          ("r_", OUTPUT_UNIT)):
        if column.startswith(prefix) and column[len(prefix):] in units:
            return units[column[len(prefix):]]
    for m, units in _METRIC_UNIT.items():
        if column.startswith(m + "_") and column[len(m) + 1:] in units:
            return units[column[len(m) + 1:]]
    return "-"


def metric_help(column: str) -> str:
    for m, text in _METRIC_HELP.items():
        if column == m or column in (f"{m}_{ch}" for ch in L.CHANNELS):
            return text
    return ""


# ---------------------------------------------------------------------------
# metadata and writing
# ---------------------------------------------------------------------------
def provenance(**extra) -> dict:
    """Versions and creation time, plus whatever the caller adds."""
    import numba

    from . import __version__
    meta = {
        "package": "quadsmc", "version": __version__,
        "numba": numba.__version__, "numpy": np.__version__,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    meta.update(extra)
    return meta


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"cannot store {type(x).__name__} in metadata")


def dumps(meta: dict) -> str:
    """JSON that keeps inf (as the string "inf") so any reader can parse it."""
    def fix(v):
        if isinstance(v, float) and not math.isfinite(v):
            return repr(v)
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [fix(x) for x in v]
        return v
    return json.dumps(fix(meta), default=_json_default, sort_keys=True)


def arrow_table(df, meta: dict):
    """pandas → pyarrow Table with a unit on every field and our metadata."""
    import pyarrow as pa
    table = pa.Table.from_pandas(df, preserve_index=False)
    fields = []
    for f in table.schema:
        md = {b"unit": unit_of(f.name).encode()}
        text = metric_help(f.name) or (SPECS[f.name].help if f.name in SPECS else "")
        if text:
            md[b"description"] = text.encode()
        fields.append(f.with_metadata(md))
    schema = pa.schema(fields, metadata={META_KEY: dumps(meta).encode()})
    return table.cast(schema)


def write_parquet(df, path: Path, meta: dict, register=None, on_finished=None) -> Path:
    """Write atomically with quadsmc's write token (:mod:`quadsmc.owned`) and
    Parquet page checksums: a temporary file beside ``path``, then a rename.
    ``register``: the output lock's record of temporary files;
    ``on_finished(tmp)``: called with the finished temporary file before it
    takes its name (a sweep journals the part's hash there)."""
    return write_arrow(arrow_table(df, meta), path, register=register, on_finished=on_finished)


def write_arrow(table, path: Path, register=None, on_finished=None) -> Path:
    """An Arrow table written as :func:`write_parquet` writes a DataFrame."""
    import pyarrow.parquet as pq

    from .owned import TOKEN_KEY, OwnedWrite
    path = Path(path)
    with OwnedWrite(path, register, on_finished) as w:
        md = dict(table.schema.metadata or {})
        md[TOKEN_KEY] = w.token.encode()
        pq.write_table(table.replace_schema_metadata(md), w.fh, write_page_checksum=True)
    return path


def _parts_of(path: Path) -> list[Path]:
    """The sound Parquet parts of a sweep's dataset or parts directory, in
    sample order: those its records prove unchanged (:mod:`quadsmc.store`)."""
    st = _directory_state(path)[1]
    if not st.ranges:
        raise UserError(f"{path}: holds no sound part: {st.problems[0]}" if st.problems
                        else f"{path}: holds no finished chunks (no Parquet parts)")
    return [path / store.part_name(a, b) for a, b in st.ranges]


def _read_table(path: Path, columns=None):
    """One Parquet file, or a one-line UserError saying what is wrong with it
    (its page checksums are verified as it is read)."""
    import pyarrow.parquet as pq
    try:
        return pq.read_table(path, columns=columns, page_checksum_verification=True)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        what = "a damaged part" if path.parent.name.endswith(".parts") or \
            (path.parent / owned.MANIFEST).exists() else "damaged or truncated"
        hint = "; --resume recomputes it" if what == "a damaged part" else ""
        raise UserError(f"{path}: {what} ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:120]}){hint}") from None


def _directory_state(path: Path):
    """(manifest metadata, store.PartsState) of a sweep's dataset or parts directory."""
    rec, why = owned.load_records(path)
    if rec is None:
        raise UserError(f"{path}: not a quadsmc sweep directory ({why})")
    meta = rec.get("meta")
    if not isinstance(meta, dict) or not isinstance(meta.get("n_total"), int) \
            or not isinstance(rec.get("sweep_digest"), str):
        raise UserError(f"{path / owned.MANIFEST}: unreadable sweep description")
    return meta, store.parts_state(path, rec["sweep_digest"], meta["n_total"], rec)


def _ranges_of(ids: np.ndarray) -> list[tuple[int, int]]:
    """Sorted distinct sample ids as maximal ranges [a, b)."""
    if not len(ids):
        return []
    cut = np.flatnonzero(np.diff(ids) != 1) + 1
    return [(int(g[0]), int(g[-1]) + 1) for g in np.split(ids, cut)]


def _proven(meta: dict, done: list[tuple[int, int]], problems: list[str]) -> dict:
    """``meta`` with ``complete``, ``n_done`` and ``missing`` as the rows prove them."""
    n_total = int(meta.get("n_total", 0))
    n_done = sum(b - a for a, b in done)
    missing = store.missing_ranges(n_total, done)
    return {**meta, "complete": not missing and n_done == n_total, "n_done": n_done,
            "missing": [list(r) for r in missing], "unread": list(problems)}


def read_meta(path: Path) -> dict:
    """The quadsmc metadata of a Parquet file or dataset directory. For a
    sweep, ``complete``, ``n_done`` and ``missing`` (sample ranges ``[a, b)``)
    are what the rows prove, whatever the stored metadata says; ``unread``
    lists the parts that were not counted, one line each."""
    import pyarrow.parquet as pq

    from .outputs import check_input
    path = check_input(Path(path))
    if path.is_dir():                    # a dataset or parts directory of a sweep
        meta, st = _directory_state(path)
        return _proven(meta, st.ranges, st.problems)
    try:
        f = pq.ParquetFile(path)
        schema = f.schema_arrow
    except Exception as exc:  # pyarrow raises several types for a bad file
        raise UserError(f"{path}: not a readable Parquet file ({type(exc).__name__})") from None
    raw = (schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise UserError(f"{path}: not a quadsmc result (no 'quadsmc' metadata in the file)")
    try:
        meta = nesting.json_loads(raw)
    except ValueError as exc:
        raise UserError(f"{path}: damaged quadsmc metadata ({str(exc)[:120]})") from None
    if not isinstance(meta, dict):
        raise UserError(f"{path}: damaged quadsmc metadata (not a JSON object)")
    if meta.get("kind") == "sweep" and "sample_id" in schema.names:
        if not isinstance(meta.get("n_total"), int):
            raise UserError(f"{path}: damaged quadsmc metadata (no whole n_total)")
        raw_ids = _read_table(path, columns=["sample_id"]).column(0).to_numpy()
        ids = np.unique(raw_ids)
        ids = ids[(ids >= 0) & (ids < meta["n_total"])]
        problems = [] if len(ids) == len(raw_ids) else [
            f"{path}: holds {len(raw_ids)} rows for {len(ids)} distinct samples of this sweep "
            "(repeated or foreign sample ids); not a complete result"]
        proven = _proven(meta, _ranges_of(ids.astype(np.int64)), problems)
        if problems:
            proven["complete"] = False
        return proven
    return meta


def units(path: Path) -> dict[str, str]:
    """{column: unit} of a quadsmc Parquet file or dataset directory, from the
    Arrow field metadata every column carries (``"-"``: dimensionless or a label).

    The same numbers any Arrow reader sees, e.g.
    ``pyarrow.parquet.read_schema(path).field("dist.roll.amplitude").metadata[b"unit"]``.
    """
    import pyarrow.parquet as pq

    from .outputs import check_input
    path = check_input(Path(path))
    read_meta(path)            # one line if it is not a quadsmc result
    first = _parts_of(path)[0] if path.is_dir() else path
    try:
        schema = pq.read_schema(first)
    except Exception as exc:  # pyarrow raises several types for a bad file
        raise UserError(f"{first}: not a readable Parquet file ({type(exc).__name__})") from None
    return {f.name: (f.metadata or {}).get(b"unit", b"-").decode() for f in schema}


def read_results(path: Path):
    """(DataFrame, metadata) of a quadsmc result file or dataset directory.
    Mode parameters come back as categoricals of their labels, also from
    files written when they were stored as float codes."""
    from .frames import label_modes_arrow
    meta = read_meta(path)
    path = Path(path)
    if path.is_dir():
        import pandas as pd
        df = pd.concat([label_modes_arrow(_read_table(p)).to_pandas() for p in _parts_of(path)],
                       ignore_index=True)
    else:
        df = label_modes_arrow(_read_table(path)).to_pandas()
    if "sample_id" in df.columns:
        df = df.sort_values("sample_id", kind="stable").reset_index(drop=True)
    df.attrs["units"] = units_of_file(path)
    return df, meta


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
    return [m for m in names if m in df.columns and m not in ("diverged", "feasible")]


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
    """A mode parameter (stored as code or label) or a label column."""
    return mode_spec(name) is not None or not is_numeric(df[name])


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
    out = []
    for name in df.columns:
        if name in skip or (name == "controller" and "control.kind" in df.columns):
            continue
        if is_categorical(df, name) and df[name].nunique(dropna=True) > 1:
            out.append(name)
    return out


def is_grid(x: np.ndarray, bins: int) -> bool:
    """Whether numbers ``x`` are grouped by value: no more distinct values
    than ``bins``, or at most MAX_GRID_VALUES of them that repeat (each used
    twice or more on average, as a grid's do) or include ±inf (no limit)."""
    values = np.unique(x[~np.isnan(x)])
    return bool(values.size <= bins or (values.size <= MAX_GRID_VALUES and (
        2 * values.size <= x.size or not np.isfinite(values).all())))


def levels_of(df, name: str, bins: int, option: str = "--by"):
    """How column ``name`` groups rows: ``(codes, kind, labels, lo, hi)``.

    ``codes`` (one int per row, -1 where missing) index ``labels``. ``kind`` is
    ``category`` (a mode or label column, one group per label), ``grid`` (one
    group per exact value, see :func:`is_grid`) or ``bins`` (``bins``
    equal-width bins over the finite values, ``pandas.cut``, left-closed, the
    last one closed). ``lo``/``hi`` are each group's bounds (the value of a grid
    level, NaN for a category).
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
    edges = np.linspace(finite[0], finite[-1], bins + 1)
    cut_edges = edges.copy()
    cut_edges[-1] = np.nextafter(edges[-1], np.inf)      # the last bin closed
    codes = pd.cut(x, cut_edges, right=False, labels=False)
    codes = np.where(np.isfinite(x), np.nan_to_num(codes, nan=-1), -1).astype(int)
    labels = [f"[{a:.4g}, {b:.4g}" + ("]" if k == bins - 1 else ")")
              for k, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]
    return codes, "bins", labels, [float(e) for e in edges[:-1]], [float(e) for e in edges[1:]]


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


def _rate_row(key, success: np.ndarray, diverged: np.ndarray, feasible) -> dict:
    """One row of the rates table from a group's flags; ``feasible`` is None
    when the file records no feasibility (then its columns are NaN)."""
    n = success.size
    succ = int(success.sum())
    lo, hi = binomial_interval(succ, n)
    row = {"group": key, "n": n, "success": succ, "success_rate": succ / n if n else np.nan,
           "success_ci_lo": lo, "success_ci_hi": hi,
           "diverged_rate": float(diverged.mean()) if n else np.nan}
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
    if keys:
        flat, combos = grouping(flags, keys, bins)
        groups = [(g, flat == g, combo) for g, combo in enumerate(combos)]
    else:
        groups = [("all", np.ones(len(flags), bool), {})]
    rates = []
    for g, sel, combo in groups:
        row = _rate_row(g, success[sel], diverged[sel],
                        None if feasible is None else feasible[sel])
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
            "diverged_rate", "success_infeasible", "success_infeasible_rate",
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
    ``diverged_rate``, and the feasibility columns (``success_infeasible``:
    successes whose ``feasible`` is 0, its rate among all ``n``, and
    ``feasible_success_rate`` with its interval; NaN when the file records no
    feasibility). ``quantiles`` has one row per group and metric with
    ``count`` (finite values), ``p5, p50, p95, max``: quantiles over finite
    values (a diverged sample's late metrics are NaN).
    """
    from .budget import MAX_BINS, whole_number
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
                          + (["feasible"] if "feasible" in names else [])})
    keys = split_columns(flags)
    return _tables(flags, keys, 10, [m for m in metrics if m in names],
                   lambda m: column(m).astype(float))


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

    from .budget import MAX_BINS, whole_number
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


def varied_columns(df, meta: dict) -> list[str]:
    """The varied parameters a file names that it holds, in its order."""
    return [v for v in meta.get("varied", []) if v in df.columns]


def units_of_file(path: Path) -> dict[str, str]:
    """The unit stored in the field metadata of each column of a result file."""
    import pyarrow.parquet as pq
    path = Path(path)
    f = _parts_of(path)[0] if path.is_dir() else path
    try:
        schema = pq.read_schema(f)
    except Exception:  # pyarrow raises several types for a bad file
        return {}
    return {fl.name: (fl.metadata or {}).get(b"unit", b"").decode() or unit_of(fl.name)
            for fl in schema}


def label_of(df, column: str) -> str:
    """An axis label: the column and its unit (from the file when it was read
    with :func:`read_results`, else :func:`unit_of`)."""
    unit = (df.attrs.get("units") or {}).get(column) or unit_of(column)
    return f"{column} [{unit}]"


def where(df, assignments: list[str]):
    """Rows whose column equals the value of each ``NAME=VALUE``; a mode may
    be given by label or code and stored as either."""
    from .params import parse_value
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
        else:
            df = df[df[name].astype(str) == value.strip()]
        if df.empty:
            raise UserError(f"--where {text}: no sample matches")
    return df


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
    for name in [c for c in L.CONTROLLERS if (labels == c).any()]:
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
