"""Result files, in and out: units in the column metadata, the recipe in the
file's key-value metadata, tokened atomic writes, and reading a result file
or a parts directory with its completeness proven from its sample ids.

A quadsmc Parquet file carries the key ``quadsmc`` in its schema metadata: a
JSON object with the package, numba and numpy versions, the creation time and
whatever describes the run (sweep definition, seed, dt, horizon, ...).
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path

import numpy as np

import quadsmc.files.nesting as nesting
import quadsmc.files.owned as owned
import quadsmc.files.parts as store
from quadsmc.errors import UserError
from quadsmc.files.owned import META_KEY
from quadsmc.results.columns import metric_help, unit_of
from quadsmc.scenario.specs import SPECS


# ---------------------------------------------------------------------------
# metadata and writing
# ---------------------------------------------------------------------------
def provenance(**extra) -> dict:
    """Versions and creation time, plus whatever the caller adds."""
    import importlib.metadata
    import sys

    from quadsmc._version import __version__
    numba = sys.modules.get("numba")       # not imported for this: reading a file needs no numba
    meta = {
        "package": "quadsmc", "version": __version__,
        "numba": numba.__version__ if numba else importlib.metadata.version("numba"),
        "numpy": np.__version__,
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
    """Write atomically with quadsmc's write token (:mod:`quadsmc.files.owned`) and
    Parquet page checksums: a temporary file beside ``path``, then a rename.
    ``register``: the output lock's record of temporary files;
    ``on_finished(tmp)``: called with the finished temporary file before it
    takes its name (a sweep journals the part's hash there)."""
    return write_arrow(arrow_table(df, meta), path, register=register, on_finished=on_finished)


def write_arrow(table, path: Path, register=None, on_finished=None) -> Path:
    """An Arrow table written as :func:`write_parquet` writes a DataFrame."""
    import pyarrow.parquet as pq

    from quadsmc.files.owned import TOKEN_KEY, OwnedWrite
    path = Path(path)
    with OwnedWrite(path, register, on_finished) as w:
        md = dict(table.schema.metadata or {})
        md[TOKEN_KEY] = w.token.encode()
        pq.write_table(table.replace_schema_metadata(md), w.fh, write_page_checksum=True)
    return path


def _parts_of(path: Path) -> list[Path]:
    """The sound Parquet parts of a sweep's dataset or parts directory, in
    sample order: those its records prove unchanged (:mod:`quadsmc.files.parts`)."""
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

    from quadsmc.files.targets import check_input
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
        raw = _attrs_meta(schema.metadata or {})
    if raw is None:
        raise UserError(f"{path}: not a quadsmc result (no 'quadsmc' metadata in the file, nor "
                        "df.attrs['quadsmc'] kept by pandas' to_parquet; write results with "
                        "quadsmc.save or to_parquet of what quadsmc.run returns)")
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


def _attrs_meta(md: dict) -> str | None:
    """The quadsmc metadata that pandas' ``to_parquet`` stored with
    ``df.attrs`` (key ``PANDAS_ATTRS``), as JSON text, or None."""
    raw = md.get(b"PANDAS_ATTRS")
    if raw is None:
        return None
    try:
        attrs = nesting.json_loads(raw)
    except ValueError:
        return None
    inner = attrs.get("quadsmc") if isinstance(attrs, dict) else None
    return dumps(inner) if isinstance(inner, dict) else None


def units(path: Path) -> dict[str, str]:
    """{column: unit} of a quadsmc Parquet file or dataset directory, from the
    Arrow field metadata every column carries (``"-"``: dimensionless or a label).

    The same numbers any Arrow reader sees, e.g.
    ``pyarrow.parquet.read_schema(path).field("dist.roll.amplitude").metadata[b"unit"]``.
    """
    import pyarrow.parquet as pq

    from quadsmc.files.targets import check_input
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
    from quadsmc.scenario.modes import label_modes_arrow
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
