"""``quadsmc.run``: a DataFrame of parameters in, one DataFrame of results out."""
from __future__ import annotations

import numpy as np

import quadsmc.limits as budget
from quadsmc.core import layout as L
from quadsmc.scenario.modes import table_from_frame

__all__ = ["run"]


def run(df, *, n_threads: int | None = None, chunk_size: int = 1000, progress: bool = False,
        law=None):
    """Simulate every row of a DataFrame of parameters and return one
    DataFrame: every parameter, every metric and ``success``.

    ``df`` holds parameter columns (any subset of ``quadsweep params``, ``*``
    patterns allowed, e.g. samples drawn with :mod:`scipy.stats.qmc`); the
    others keep the paper scenario's values. The result keeps ``df``'s index;
    mode parameters are categoricals of their labels. ``success`` means not
    diverged and every channel settled into its band. ``out.attrs["quadsmc"]``
    holds the metadata (versions, the parameters that vary) that
    :func:`quadsmc.summarize`, :func:`quadsmc.plot`, :func:`quadsmc.report`
    and :func:`quadsmc.save` read; ``out.attrs["units"]`` the unit of each
    column. For arrays instead of frames use :func:`quadsmc.make_table` and
    :func:`quadsmc.run_table`. ``progress``: a bar on a terminal's stderr, or
    in a notebook a line that updates in place (no widget needed).

    ``law``: a control law of :mod:`quadsmc.laws` to run instead of
    ``control.kind``'s; ``df`` may then hold its parameters
    (``gain.*.<name>``), which the result keeps as columns, with
    ``t_law_nonfinite`` (when a sample's u was not finite) and
    ``attrs["law"]`` (name, origin, source SHA-256). A ``control.kind``
    column that names such a law (the same in every row) is ``law=``.

    >>> import pandas as pd, quadsmc
    >>> out = quadsmc.run(pd.DataFrame({"dist.roll.amplitude": [0.5, 2.0],
    ...                                 "control.switching": ["sign", "tanh"],
    ...                                 "sim.horizon": 1.0}))
    >>> out["control.switching"].tolist(), out["dist.roll.amplitude"].tolist()
    (['sign', 'tanh'], [0.5, 2.0])
    >>> out[["success", "diverged"]].dtypes.tolist()
    [dtype('bool'), dtype('bool')]
    """
    import pandas as pd

    from quadsmc.engine.runner import run_table
    from quadsmc.study.sweep import LawSamples, Progress, result_frame
    law_cols, vals = [], None
    if "control.kind" in df.columns:        # a column naming a law is law=
        from quadsmc.scenario.specs import names_law
        kinds = set(df["control.kind"].astype(object).dropna().unique())
        named = sorted(str(k) for k in kinds if names_law(k))
        if named:
            from quadsmc.errors import ParameterError
            if len(kinds) > 1:
                raise ParameterError("control.kind", f"names law {named[0]} in some rows and "
                                     "other laws in others; run one law per call (or compare "
                                     "them with quadsweep compare)")
            from quadsmc.laws.load import one_law
            law = one_law(law, named[0].strip())
            df = df.drop(columns=["control.kind"])
    if law is not None:
        from quadsmc.laws import law_table, resolve, split
        law = resolve(law)
        own = split(law, {c: None for c in df.columns})[1]
        law_cols = list(own)
        table = table_from_frame(df.drop(columns=law_cols))
        if law.builtin:
            table[:, L.GLOBAL_PARAMS.index("control.kind")] = float(law.kind)
        else:
            vals = law_table(law, len(table), {c: df[c].to_numpy() for c in law_cols})
    else:
        table = table_from_frame(df)
    chunk_size = budget.whole_number("chunk_size", chunk_size, 1, budget.MAX_CHUNK)
    budget.check_run(table, (), 1)
    n = len(table)
    bar = Progress(n, progress)
    frames = []
    try:
        for a in range(0, n, chunk_size):
            b = min(n, a + chunk_size)
            if vals is None:
                metrics = run_table(table[a:b], n_threads=n_threads, validate=False).metrics
            else:
                from quadsmc.laws import run_table as run_law
                res = run_law(table[a:b], law, vals[a:b], n_threads=n_threads)
                metrics = res.metrics
            budget.check_metrics(table[a:b], metrics)
            laws = None if vals is None else \
                LawSamples((law,), np.zeros(b - a, dtype=np.int64), res.law_nonfinite, [vals[a:b]])
            frames.append(result_frame(None, a, table[a:b], metrics, laws))
            bar.update(b - a)
    finally:
        bar.close()
    out = pd.concat(frames, ignore_index=True).drop(columns=["sample_id"])
    out.index = df.index
    # what quadsmc.summarize/plot/report/save need, carried by the frame (and kept by to_parquet)
    from quadsmc.results.analysis import frame_meta
    from quadsmc.results.columns import unit_of
    from quadsmc.scenario.specs import PARAM_NAMES
    varied = [c for c in PARAM_NAMES if out[c].nunique(dropna=False) > 1]
    out.attrs["quadsmc"] = frame_meta(out, varied)
    out.attrs["units"] = {c: unit_of(c) for c in out.columns}
    if law is not None:
        out.attrs["law"] = law.record()
    return out
