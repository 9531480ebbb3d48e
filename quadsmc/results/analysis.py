"""One analysis API for Python and the command line: :func:`summarize` and
:func:`save` (and, in :mod:`quadsmc.figures`, ``plot`` and ``report``) take
either the DataFrame that :func:`quadsmc.run` or :func:`quadsmc.sweep`
returns, whose quadsmc metadata travels in ``DataFrame.attrs["quadsmc"]``,
or the path of a result file (also one written by ``DataFrame.to_parquet``,
which keeps ``attrs``)."""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadsmc.errors import UserError

__all__ = ["Summary", "result_of", "summarize", "save", "frame_meta", "to_xarray"]

#: where the metadata of a result DataFrame lives
ATTRS_KEY = "quadsmc"


def frame_meta(df, varied: list[str], **extra) -> dict:
    """The metadata :func:`quadsmc.run` puts in ``df.attrs["quadsmc"]``:
    versions, creation time, ``kind: "frame"``, the parameters that vary in
    it (what the rankings and figures are about) and the sample count."""
    from quadsmc.results.files import provenance
    return provenance(kind="frame", varied=list(varied), n_total=len(df), **extra)


def result_of(result, what: str = "summarize"):
    """``(df, meta, label)`` of a result DataFrame or file, or a one-line
    UserError saying what is missing. ``label`` names it in messages."""
    import pandas as pd
    if isinstance(result, pd.DataFrame):
        meta = result.attrs.get(ATTRS_KEY)
        if not isinstance(meta, dict):
            raise UserError(f"{what}: the DataFrame has no quadsmc metadata (df.attrs['quadsmc'] "
                            "is missing; quadsmc.run and quadsmc.sweep set it, and pandas keeps it "
                            "through to_parquet/read_parquet and most row selections)")
        label = "the DataFrame"
        df = result
    elif isinstance(result, (str, Path)):
        from quadsmc.results.files import read_results
        df, meta = read_results(Path(result))
        label = str(result)
    else:
        raise UserError(f"{what}: expected a result DataFrame or the path of a result file; "
                        f"got {type(result).__name__}")
    if "success" not in df.columns:
        raise UserError(f"{label}: not a quadsmc sweep result (no 'success' column)")
    if not df.attrs.get("units"):
        from quadsmc.results.columns import unit_of
        df = df.copy(deep=False)
        df.attrs = {**df.attrs, "units": {c: unit_of(c) for c in df.columns}}
    return df, meta, label


def _table_html(df) -> str:
    return df.to_html(index=False, na_rep="—", float_format=lambda v: f"{v:.4g}", border=0)


@dataclass(frozen=True)
class Summary:
    """What :func:`summarize` returns: three DataFrames and what they describe.

    rates : one row per group: key columns, ``n``, ``success``,
        ``success_rate`` and its 95 % Wilson interval ``success_ci_lo/hi``,
        ``diverged_rate`` and the feasibility columns (docs/results.md §4).
    quantiles : one row per group and metric: ``count`` (finite values),
        ``p5, p50, p95, max``.
    drivers : the varied parameters ranked by how much they explain success
        (mutual information, bits; None when nothing varies).
    """

    rates: Any          # pandas.DataFrame
    quantiles: Any      # pandas.DataFrame
    drivers: Any = None  # pandas.DataFrame or None
    label: str = ""
    meta: dict = field(default_factory=dict, repr=False)
    by: tuple = ()
    #: samples summarised (after ``where``)
    n_samples: int = 0

    #: the tables :meth:`table` (and ``quadsweep summarize --csv TABLE``) names
    TABLES = ("rates", "quantiles", "drivers")

    def table(self, name: str):
        """One of the three tables by name; an unknown name is one line
        naming the allowed ones."""
        if name not in self.TABLES:
            raise UserError(f"table {name!r}: not a table of a summary; choose one of "
                            f"{', '.join(self.TABLES)}")
        t = getattr(self, name)
        if t is None:
            import pandas as pd
            return pd.DataFrame(columns=["parameter", "mutual_information", "spread"])
        return t

    def __iter__(self):          # rates, quantiles = quadsmc.summarize(df)
        return iter((self.rates, self.quantiles))

    def _headline(self) -> str:
        r = self.rates
        n = self.n_samples
        k = int(r["success"].sum()) if len(r) else 0
        name = (self.meta.get("sweep") or {}).get("name")
        what = f"sweep '{name}'" if name else self.meta.get("kind", "result")
        return (f"{self.label}: {what}, {n} samples, {k} succeeded ({k / n:.1%})" if n else
                f"{self.label}: {what}, no samples")

    def __repr__(self) -> str:
        groups = len(self.rates)
        top = ""
        if self.drivers is not None and len(self.drivers):
            d = self.drivers.iloc[0]
            top = f"; explains success best: {d['parameter']} ({d['mutual_information']:.3g} bit)"
        return (f"Summary({self._headline()}; {groups} group{'s' * (groups != 1)}, "
                f"{self.quantiles['metric'].nunique() if len(self.quantiles) else 0} metrics"
                f"{top}; .rates, .quantiles, .drivers)")

    def _repr_html_(self) -> str:
        parts = [f"<p><b>{html.escape(self._headline())}</b>; success: not diverged and every "
                 "channel settled into its band; intervals: 95 % Wilson</p>",
                 "<h4>rates</h4>", _table_html(self.rates)]
        if self.drivers is not None and len(self.drivers):
            parts += ["<h4>drivers (what explains success)</h4>", _table_html(self.drivers)]
        if len(self.quantiles):
            parts += ["<h4>quantiles (finite values)</h4>", _table_html(self.quantiles)]
        return "<div class='quadsmc-summary'>" + "".join(parts) + "</div>"


def summarize(result, by=None, *, bins: int = 10, metrics: list[str] | None = None,
              where: list[str] | None = None) -> Summary:
    """Success rates with 95 % Wilson intervals, metric quantiles and the
    ranking of the varied parameters, of a result DataFrame
    (:func:`quadsmc.run`, :func:`quadsmc.sweep`) or a result file.

    ``by``: a column or a list of them to group by (labels, grid values or
    ``bins`` equal-width bins); the groups are always split by the
    categorical parameters that vary (controllers are never pooled).
    ``metrics``: the quantiles' metrics (default: all, or the late RMS
    errors with ``by``). ``where``: ``NAME=VALUE`` filters. Returns a
    :class:`Summary` (``.rates``, ``.quantiles``, ``.drivers``); it unpacks
    as ``rates, quantiles``.
    """
    import quadsmc.results.ranking as result_ranking
    import quadsmc.results.summary as results
    from quadsmc.core import layout as L
    from quadsmc.limits import MAX_BINS, whole_number
    whole_number("--bins", bins, 1, MAX_BINS)
    df, meta, label = result_of(result, "summarize")
    results.require_columns(df.columns, label, results.SUMMARY_COLUMNS,
                            "a summary's rates need success and diverged")
    df = results.where(df, list(where or []))
    by = results._by_list(by)
    chosen = metrics if (metrics or not by) else [f"rms_e_late_{ch}" for ch in L.CHANNELS]
    if not metrics and by:
        results.require_columns(df.columns, label, chosen,
                                "the metrics --by summarises by default; name others with --metric")
    rates, quants = results.summarize(df, by=by, bins=bins, metrics=chosen)
    varied = results.varied_columns(df, meta)
    ranking = result_ranking.rank_drivers(df, varied, bins=max(bins, 2)) if varied else None
    return Summary(rates, quants, ranking, label, meta, tuple(by), len(df))


def save(result, path, *, overwrite: bool = False) -> Path:
    """Write a result DataFrame (:func:`quadsmc.run`, :func:`quadsmc.sweep`)
    as a quadsmc result file: Parquet with a unit (and description) on every
    column and the metadata of ``df.attrs["quadsmc"]``, atomically, with
    quadsmc's write token. An existing ``path`` is replaced only with
    ``overwrite`` and only if quadsmc wrote it. Returns the path."""
    import pandas as pd

    from quadsmc.files.targets import OutputLock, check_target
    from quadsmc.results.files import write_parquet
    if not isinstance(result, pd.DataFrame):
        raise UserError(f"save: expected a result DataFrame; got {type(result).__name__}")
    df, meta, _ = result_of(result, "save")
    path = Path(path)
    if path.suffix != ".parquet":
        raise UserError(f"save: {path}: a result file is a .parquet file")
    check_target(path, overwrite=overwrite, option="save")
    plain = df.copy(deep=False)
    plain.attrs = {}
    with OutputLock(path, option="save") as lock:
        check_target(path, overwrite=overwrite, option="save")   # again, under the lock
        write_parquet(plain, path, meta, register=lock.register)
    return path


def to_xarray(result):
    """A grid study (every combination of its varied parameters' values, each
    once) as an ``xarray.Dataset`` over its grid axes: one dimension per varied
    parameter, one variable per other numeric column, each with its
    ``units`` attribute. A result that is not a full grid is one line saying
    why. Needs xarray (``pip install xarray``)."""
    try:
        import xarray  # noqa: F401 - checked here, used by pandas' to_xarray
    except ImportError:
        raise ImportError("to_xarray needs xarray, which is not installed: pip install xarray") \
            from None
    from quadsmc.results.summary import is_numeric, varied_columns
    df, meta, label = result_of(result, "to_xarray")
    axes = [v for v in varied_columns(df, meta) if df[v].nunique(dropna=False) > 1]
    # parameters varied together (dist.*.amplitude) are one axis: keep the first
    axes = [a for k, a in enumerate(axes)
            if not any(df[a].equals(df[b]) for b in axes[:k])]
    if not axes:
        raise UserError(f"{label}: varies no parameter; nothing to make a grid of")
    size = 1
    for a in axes:
        size *= df[a].nunique(dropna=False)
    if size != len(df) or df.duplicated(subset=axes).any():
        raise UserError(f"{label}: not a full grid over {', '.join(axes)} ({len(df)} samples, "
                        f"{size} combinations of their values); a random sample has no grid axes")
    units = df.attrs.get("units") or {}
    keep = [c for c in df.columns if c not in axes and is_numeric(df[c])]
    ds = df.set_index(axes)[keep].to_xarray()
    for c in list(ds.variables):
        ds[c].attrs["units"] = units.get(c, "-")
    ds.attrs["quadsmc"] = json_meta(meta)
    return ds


def json_meta(meta: dict) -> str:
    """The metadata as the JSON text result files carry (inf as "inf")."""
    from quadsmc.results.files import dumps
    return dumps(meta)
