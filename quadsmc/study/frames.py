"""``quadsmc.run``: a DataFrame of parameters in, one DataFrame of results out."""
from __future__ import annotations

import quadsmc.limits as budget
from quadsmc.scenario.modes import table_from_frame

__all__ = ["run"]


def run(df, *, n_threads: int | None = None, chunk_size: int = 1000, progress: bool = False):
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
    from quadsmc.study.sweep import Progress, result_frame
    table = table_from_frame(df)
    chunk_size = budget.whole_number("chunk_size", chunk_size, 1, budget.MAX_CHUNK)
    budget.check_run(table, (), 1)
    from quadsmc.scenario.hover import warn_hover
    warn_hover(table)
    n = len(table)
    bar = Progress(n, progress)
    frames = []
    try:
        for a in range(0, n, chunk_size):
            b = min(n, a + chunk_size)
            metrics = run_table(table[a:b], n_threads=n_threads, validate=False).metrics
            budget.check_metrics(table[a:b], metrics)
            frames.append(result_frame(None, a, table[a:b], metrics))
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
    return out
