"""The pandas face: mode parameters as labels, and :func:`run` on a DataFrame.

The kernel reads modes (``control.kind``, ``control.switching``, ...) as
numbers in the parameter row; every DataFrame quadsmc returns, and every
Parquet file a sweep writes, holds them as pandas categoricals of their labels
(``"do_ntsmc"``, ``"tanh"``), in the order of the codes. Files written before
(float codes) are converted on read (:func:`label_modes`).

>>> import pandas as pd
>>> df = label_modes(pd.DataFrame({"control.kind": [0.0, 3.0]}))
>>> df["control.kind"].tolist()
['do_ntsmc', 'pid']
>>> codes_of(df["control.kind"], "control.kind").tolist()
[0.0, 3.0]
"""
from __future__ import annotations

import math

import numpy as np

from quadsmc.errors import ParameterError
from quadsmc.scenario.params import default_row, resolve, validate_table
from quadsmc.scenario.specs import MODE, PARAM_NAMES, SPECS, column

__all__ = ["MODE_NAMES", "label_modes", "codes_of", "label_modes_arrow", "table_from_frame"]

#: the mode parameters: labels in every frame and file, codes in the kernel
MODE_NAMES: tuple[str, ...] = tuple(n for n in PARAM_NAMES if SPECS[n].kind == MODE)


def _categorical(codes: np.ndarray, name: str):
    import pandas as pd
    choices = list(SPECS[name].choices)
    c = np.asarray(codes, dtype=np.float64)
    ok = np.isfinite(c) & (c >= 0) & (c < len(choices)) & (np.mod(c, 1.0) == 0)
    idx = np.where(ok, np.nan_to_num(c, nan=-1.0), -1).astype(np.int64)
    return pd.Categorical.from_codes(idx, categories=choices)


def label_modes(df):
    """``df`` with each mode column as a categorical of its labels (float codes,
    strings and categoricals alike; a code outside the choices becomes NaN).
    Other columns are left alone. Changes ``df`` in place and returns it."""
    import pandas as pd
    for name in MODE_NAMES:
        if name not in df.columns:
            continue
        col = df[name]
        if isinstance(col.dtype, pd.CategoricalDtype) and \
                list(col.cat.categories) == list(SPECS[name].choices):
            continue
        df[name] = _categorical(codes_of(col, name), name)
    return df


def codes_of(col, name: str) -> np.ndarray:
    """The kernel's float codes of a mode column given as labels, a categorical
    or numbers; an unknown label is a :class:`ParameterError` naming ``name``."""
    import pandas as pd
    spec = SPECS[name]
    if pd.api.types.is_bool_dtype(col):
        raise ParameterError(name, f"expected {spec.rule}, got true/false values")
    if pd.api.types.is_numeric_dtype(col):
        return col.to_numpy(dtype=np.float64, na_value=np.nan)
    pos = {c: float(k) for k, c in enumerate(spec.choices)}
    out = np.empty(len(col), dtype=np.float64)
    for i, v in enumerate(col.astype(object)):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            out[i] = np.nan
        elif isinstance(v, str):
            key = v.strip().lower()
            if key not in pos:
                raise ParameterError(name, f"cannot read {v!r} as {spec.rule} (row {i})")
            out[i] = pos[key]
        else:
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                raise ParameterError(name, f"cannot read {v!r} as {spec.rule} (row {i})") from None
    return out


def label_modes_arrow(table):
    """A pyarrow Table with each mode column that holds numbers replaced by a
    dictionary column of its labels (field metadata kept): how the parts and
    files written before labels read like new ones."""
    import pyarrow as pa
    for name in MODE_NAMES:
        i = table.schema.get_field_index(name)
        if i < 0:
            continue
        field = table.schema.field(i)
        if not (pa.types.is_floating(field.type) or pa.types.is_integer(field.type)):
            continue
        cat = _categorical(table.column(i).to_numpy(zero_copy_only=False), name)
        arr = pa.DictionaryArray.from_arrays(
            pa.array(np.asarray(cat.codes, dtype=np.int8), mask=np.asarray(cat.codes) < 0),
            pa.array(list(SPECS[name].choices)))
        table = table.set_column(i, field.with_type(arr.type), arr)
    return table


def table_from_frame(df) -> np.ndarray:
    """The resolved, validated (N, P) parameter table of a DataFrame whose
    columns are parameter names (any subset; ``*`` patterns allowed; the rest
    keep their defaults). Modes may be labels, categoricals or codes. An
    unknown column is one :class:`ParameterError` naming it."""
    import pandas as pd

    from quadsmc.scenario.specs import expand_name
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"expected a pandas DataFrame, got {type(df).__name__}")
    n = len(df)
    if n == 0:
        raise ParameterError("df", "needs at least one row")
    table = np.tile(default_row(), (n, 1))
    for key in df.columns:
        if not isinstance(key, str):
            raise ParameterError(str(key), "column names must be parameter names")
        names = expand_name(key)          # an unknown name: one line with close matches
        col = df[key]
        if SPECS[names[0]].kind == MODE:
            values = codes_of(col, names[0])
        elif pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
            values = col.to_numpy(dtype=np.float64, na_value=np.nan)
        else:
            raise ParameterError(key, f"needs numbers ({SPECS[names[0]].rule}); "
                                      f"the column holds {col.dtype}")
        if np.isnan(values).any():
            i = int(np.flatnonzero(np.isnan(values))[0])
            raise ParameterError(key, f"is missing (NaN) in row {i}; give a value or drop "
                                      "the column to keep the default")
        for nm in names:
            table[:, column(nm)] = values
    resolve(table)
    try:
        validate_table(table)
    except ParameterError as exc:      # "in sample i" is row i of df
        raise ParameterError(exc.name, str(exc).split(": ", 1)[1].replace(" in sample ", " in row "))\
            from None
    return table
