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
import os
from pathlib import Path

import numpy as np

from .core import layout as L
from .errors import UserError
from .params import OUTPUT_UNIT, RATE_UNIT, SPECS, STATE_UNIT

META_KEY = b"quadsmc"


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


def unit_of(column: str) -> str:
    """The unit of any column quadsmc writes ("-" for dimensionless)."""
    if column in SPECS:
        return SPECS[column].unit
    if column in STATE_UNIT:
        return STATE_UNIT[column]
    if column in ("t", "t_diverged", "t_end"):
        return "s"
    if column == "max_rotor_speed":
        return "rad/s"
    if column in ("max_pos_e", "rms_pos_e", "max_pos_e_late", "rms_pos_e_late", "r_x", "r_y"):
        return "m"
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
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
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


def write_parquet(df, path: Path, meta: dict) -> Path:
    """Write atomically: a temporary file beside ``path``, then a rename."""
    import pyarrow.parquet as pq
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(arrow_table(df, meta), tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _parts_of(path: Path) -> list[Path]:
    """The Parquet parts of a dataset or parts directory (regular files only)."""
    parts = sorted(p for p in path.glob("*.parquet") if p.is_file())
    if not parts:
        raise UserError(f"{path}: holds no finished chunks (no Parquet parts)")
    return parts


def _read_table(path: Path, columns=None):
    """One Parquet file, or a one-line UserError saying what is wrong with it."""
    import pyarrow.parquet as pq
    try:
        return pq.read_table(path, columns=columns)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        what = "a damaged part" if path.parent.name.endswith(".parts") or \
            (path.parent / "_quadsmc.json").exists() else "damaged or truncated"
        hint = "; --resume recomputes it" if what == "a damaged part" else ""
        raise UserError(f"{path}: {what} ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:120]}){hint}") from None


def read_meta(path: Path) -> dict:
    """The quadsmc metadata of a Parquet file or dataset directory."""
    import pyarrow.parquet as pq
    from .outputs import check_input
    path = check_input(Path(path))
    info = path / "_quadsmc.json"
    if path.is_dir() and info.exists():   # a dataset or parts directory of a sweep
        try:
            meta = json.loads(info.read_text())["meta"]
            if not isinstance(meta, dict):
                raise ValueError
            return meta
        except (OSError, ValueError, KeyError, TypeError):
            raise UserError(f"{info}: unreadable sweep description") from None
    try:
        if path.is_dir():
            parts = sorted(path.glob("*.parquet"))
            if not parts:
                raise UserError(f"{path}: a directory with no Parquet parts")
            schema = pq.read_schema(check_input(parts[0]))
        else:
            schema = pq.read_schema(path)
    except UserError:
        raise
    except Exception as exc:  # pyarrow raises several types for a bad file
        raise UserError(f"{path}: not a readable Parquet file ({type(exc).__name__})") from None
    raw = (schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise UserError(f"{path}: not a quadsmc result (no 'quadsmc' metadata in the file)")
    try:
        meta = json.loads(raw)
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise UserError(f"{path}: damaged quadsmc metadata")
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
    return df, meta


# ---------------------------------------------------------------------------
# summaries
# ---------------------------------------------------------------------------
QUANTILES = (0.05, 0.5, 0.95)


def is_numeric(col) -> bool:
    """A column that reads as numbers (bool included), not labels."""
    import pandas as pd
    return pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col)


def metric_columns(df) -> list[str]:
    """The metric columns present in a result frame, in the kernel's order."""
    return [m for m in L.METRIC_NAMES if m in df.columns and m != "diverged"]


def _bins(x: np.ndarray, bins: int):
    """Edges of ``bins`` equal-width bins over x, or the distinct values when
    there are no more of them than bins, or when they repeat as a grid's do
    (at most 100 values, each used twice or more on average)."""
    values = np.unique(x[~np.isnan(x)])          # a grid may hold inf (no limit)
    finite = values[np.isfinite(values)]
    if values.size == 0:
        raise UserError("--by: the parameter has no values")
    if values.size <= bins or (values.size <= 100 and 2 * values.size <= x.size):
        return values, None
    if finite.size == 0:
        raise UserError("--by: the parameter has no finite values")
    return None, np.linspace(finite[0], finite[-1], bins + 1)


def bin_labels(df, by: str, bins: int):
    """(label per row, ordered list of (label, lo, hi)) for ``--by``/``--bins``."""
    import pandas as pd
    if by not in df.columns:
        import difflib
        close = difflib.get_close_matches(by, list(df.columns), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UserError(f"--by {by}: not a column of this result{hint}")
    from .budget import MAX_BINS, whole_number
    whole_number("--bins", bins, 1, MAX_BINS)
    if not is_numeric(df[by]):   # a label column such as 'controller': one group per label
        col = df[by]
        labels = ([c for c in col.cat.categories if (col == c).any()]
                  if hasattr(col, "cat") else sorted(col.dropna().astype(str).unique()))
        pos = {lab: k for k, lab in enumerate(labels)}
        idx = col.astype(object).map(lambda v: pos.get(v if v in pos else str(v), -1))
        return pd.Series(idx.to_numpy(int), index=df.index), [(str(v), str(v)) for v in labels]
    x = df[by].to_numpy(float)
    levels, edges = _bins(x, bins)
    if levels is not None:
        idx = np.where(np.isnan(x), -1, np.searchsorted(levels, x))
        spans = [(float(v), float(v)) for v in levels]
    else:
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
        spans = [(float(edges[k]), float(edges[k + 1])) for k in range(bins)]
    return pd.Series(idx, index=df.index), spans


def _rate_row(key, lo, hi, success: np.ndarray, diverged: np.ndarray) -> dict:
    """One row of the rates table from a group's success/diverged flags."""
    n = success.size
    succ = int(success.sum())
    return {"group": key, "lo": lo, "hi": hi, "n": n, "success": succ,
            "success_rate": succ / n if n else np.nan,
            "diverged_rate": float(diverged.mean()) if n else np.nan}


def _quantile_row(key, lo, hi, metric: str, values: np.ndarray) -> dict:
    """One row of the quantiles table: a group's finite values of ``metric``."""
    v = values[np.isfinite(values)]
    q = np.quantile(v, QUANTILES) if v.size else [np.nan] * len(QUANTILES)
    return {"group": key, "lo": lo, "hi": hi, "metric": metric, "unit": unit_of(metric),
            "count": int(v.size), "p5": q[0], "p50": q[1], "p95": q[2],
            "max": float(v.max()) if v.size else np.nan}


def summarize(df, by: str | None = None, bins: int = 10, metrics: list[str] | None = None):
    """Success rates and metric quantiles, overall or per bin of ``by``.

    Returns ``(rates, quantiles)``: ``rates`` has one row per group with
    ``n, success, success_rate, diverged_rate``; ``quantiles`` one row per
    group and metric with ``count`` (finite values), ``p5, p50, p95, max``.
    Quantiles are over finite values (a diverged sample's late metrics are NaN).
    """
    import pandas as pd
    metrics = metric_columns(df) if metrics is None else metrics
    for m in metrics:
        if m not in df.columns:
            raise UserError(f"--metric {m}: not a column of this result")
        if not is_numeric(df[m]):
            raise UserError(f"--metric {m}: holds labels, not numbers; group by it instead "
                            f"(--by {m}) or filter it (--where {m}=...)")
    if by is None:
        groups = [("all", np.nan, np.nan, df)]
    else:
        idx, spans = bin_labels(df, by, bins)
        groups = [(k, lo, hi, df[idx == k]) for k, (lo, hi) in enumerate(spans)]
    rates, quants = [], []
    for key, lo, hi, g in groups:
        rates.append(_rate_row(key, lo, hi, g["success"].to_numpy(bool),
                               g["diverged"].to_numpy(bool)))
        quants += [_quantile_row(key, lo, hi, m, g[m].to_numpy(float)) for m in metrics]
    return pd.DataFrame(rates), pd.DataFrame(quants)


def summarize_file(path: Path, metrics: list[str]):
    """:func:`summarize` (overall) of a result file, reading one column at a
    time so that memory stays flat in the number of samples."""
    import pandas as pd
    path = Path(path)
    files = _parts_of(path) if path.is_dir() else [path]

    def column(name):
        return np.concatenate([_read_table(f, columns=[name]).column(0).to_numpy()
                               for f in files])
    rates = pd.DataFrame([_rate_row("all", np.nan, np.nan, column("success").astype(bool),
                                    column("diverged").astype(bool))])
    quants = [_quantile_row("all", np.nan, np.nan, m, column(m).astype(float)) for m in metrics]
    return rates, pd.DataFrame(quants)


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
    """One row per controller: success and divergence rates; median and 95th
    percentile of the late RMS errors; median chattering and effort. The
    quantiles are over the samples that did not diverge."""
    import pandas as pd
    d = comparison_columns(df)
    rows = []
    for name in [c for c in L.CONTROLLERS if (d["controller"] == c).any()]:
        g = d[d["controller"] == name]
        ok = g[~g["diverged"]]

        def q(col, p):
            v = ok[col].to_numpy(float)
            v = v[np.isfinite(v)]
            return float(np.quantile(v, p)) if v.size else np.nan
        rows.append({
            "controller": name, "n": len(g), "success_rate": float(g["success"].mean()),
            "diverged_rate": float(g["diverged"].mean()),
            "rms_e_angles_p50": q("rms_e_angles", 0.5), "rms_e_angles_p95": q("rms_e_angles", 0.95),
            "rms_e_alt_p50": q("rms_e_late_alt", 0.5), "rms_e_alt_p95": q("rms_e_late_alt", 0.95),
            "tv_u_torques_p50": q("tv_u_torques", 0.5), "tv_u_alt_p50": q("tv_u_alt", 0.5),
            "rms_u_torques_p50": q("rms_u_torques", 0.5), "rms_u_alt_p50": q("rms_u_alt", 0.5),
        })
    return pd.DataFrame(rows, columns=list(COMPARE_COLUMNS))


#: the columns of :func:`compare_table`, in order (its CSV header)
COMPARE_COLUMNS = ("controller", "n", "success_rate", "diverged_rate", "rms_e_angles_p50",
                   "rms_e_angles_p95", "rms_e_alt_p50", "rms_e_alt_p95", "tv_u_torques_p50",
                   "tv_u_alt_p50", "rms_u_torques_p50", "rms_u_alt_p50")

COMPARE_UNITS = {"rms_e_angles": "rad", "rms_e_alt": "m", "tv_u_torques": "N·m/s",
                 "tv_u_alt": "N/s", "rms_u_torques": "N·m", "rms_u_alt": "N"}
