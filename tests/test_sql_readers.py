"""Result files in SQL tools, as docs/api.md shows them: one DuckDB query and
one polars SQL query on dotted (quoted) column names, each checked against
pandas on the same file; units through quadsmc.units and the Arrow metadata.
The slow tier (a docs transcript; duckdb and polars come with the dev extra)."""
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import quadsmc
import quadsmc.results.files as result_files
from quadsmc import UserError
from quadsmc.study.definition import SweepDef
from quadsmc.study.sweep import run_sweep

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("sql") / "switching.parquet"
    run_sweep(SweepDef.load("switching", n=4, overrides=["sim.horizon=0.3"]), out)
    return out


def reference(path):
    df, _ = result_files.read_results(path)
    g = df.groupby(df["control.switching"].astype(str))
    return pd.DataFrame({"n": g.size(), "amp": g["dist.roll.amplitude"].mean(),
                         "rms": g["rms_e_late_roll"].mean()}).sort_index()


def test_duckdb_query_with_quoted_dotted_names(result):
    import duckdb
    got = duckdb.sql(f"""
        SELECT "control.switching" AS switching, count(*) AS n,
               avg("dist.roll.amplitude") AS amp, avg(rms_e_late_roll) AS rms
        FROM read_parquet('{result}')
        GROUP BY "control.switching" ORDER BY switching""").df().set_index("switching")
    ref = reference(result)
    assert list(got.index) == list(ref.index) == ["sat", "sign", "tanh"]   # labels, not codes
    assert got["n"].tolist() == ref["n"].tolist() == [4, 4, 4]
    np.testing.assert_allclose(got["amp"], ref["amp"], rtol=1e-12)
    np.testing.assert_allclose(got["rms"], ref["rms"], rtol=1e-12)


def test_polars_sql_query_with_quoted_dotted_names(result):
    import polars as pl
    ctx = pl.SQLContext(results=pl.scan_parquet(result))
    got = ctx.execute("""
        SELECT CAST("control.switching" AS VARCHAR) AS switching, count(*) AS n,
               avg("dist.roll.amplitude") AS amp, avg(rms_e_late_roll) AS rms
        FROM results GROUP BY 1 ORDER BY switching""").collect().to_pandas().set_index("switching")
    ref = reference(result)
    assert list(got.index) == list(ref.index)
    assert got["n"].tolist() == ref["n"].tolist()
    np.testing.assert_allclose(got["amp"], ref["amp"], rtol=1e-12)
    np.testing.assert_allclose(got["rms"], ref["rms"], rtol=1e-12)


def test_units_from_the_file_match_the_arrow_metadata_and_the_parameter_table(result):
    u = quadsmc.units(result)
    schema = pq.read_schema(result)
    assert set(u) == set(schema.names)
    for f in schema:
        assert u[f.name] == f.metadata[b"unit"].decode()
    assert u["dist.roll.amplitude"] == "rad/s" and u["dist.alt.amplitude"] == "m/s"
    assert u["rms_e_late_alt"] == "m" and u["settle_time_roll"] == "s"
    assert u["vehicle.mass"] == "kg" and u["control.switching"] == "-"


def test_units_refuses_a_file_that_is_not_ours(tmp_path):
    f = tmp_path / "x.parquet"
    pd.DataFrame({"a": [1.0]}).to_parquet(f)
    with pytest.raises(UserError, match="not a quadsmc result"):
        quadsmc.units(f)
    with pytest.raises(UserError, match="no such file"):
        quadsmc.units(tmp_path / "missing.parquet")
