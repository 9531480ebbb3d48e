"""The pandas face: quadsmc.run on a DataFrame of parameters, modes as labels
in every frame and Parquet file (old files with float codes read as labels),
and the readers of mode columns (summarize, --where, plot, compare)."""
import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import quadsmc
import quadsmc.results.compare as result_compare
import quadsmc.results.files as result_files
from quadsmc import ParameterError
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.engine.runner import run_table
from quadsmc.scenario.modes import MODE_NAMES, codes_of, label_modes
from quadsmc.scenario.params import make_table
from quadsmc.scenario.specs import PARAM_NAMES, SPECS

runner = CliRunner()
SHORT = 0.4


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_the_mode_names_are_the_choice_parameters():
    assert set(MODE_NAMES) == {n for n, s in SPECS.items() if s.choices}
    assert {"control.kind", "control.switching", "control.derivative"} <= set(MODE_NAMES)


def test_run_equals_the_low_level_path_and_defaults_the_rest():
    amps = np.array([0.0, 1.5, 4.0])
    df = pd.DataFrame({"dist.roll.amplitude": amps, "gain.*.L": [1.0, 2.0, 3.0],
                       "control.switching": ["sign", "tanh", "sat"], "sim.horizon": SHORT},
                      index=["a", "b", "c"])
    out = quadsmc.run(df)
    assert list(out.index) == ["a", "b", "c"]
    table = make_table(3, {"dist.roll.amplitude": amps, "gain.*.L": [1.0, 2.0, 3.0],
                           "control.switching": [0, 2, 1], "sim.horizon": SHORT})
    ref = run_table(table).metrics
    for i, m in enumerate(L.METRIC_NAMES):
        if m == "diverged":
            assert out[m].tolist() == ref[:, i].astype(bool).tolist()
        else:
            np.testing.assert_array_equal(out[m].to_numpy(float), ref[:, i], err_msg=m)
    for ch in L.CHANNELS:
        assert out[f"gain.{ch}.L"].tolist() == [1.0, 2.0, 3.0]
    assert out["vehicle.mass"].tolist() == [SPECS["vehicle.mass"].default] * 3
    assert out["control.switching"].tolist() == ["sign", "tanh", "sat"]
    assert set(PARAM_NAMES) <= set(out.columns) and "success" in out.columns
    settled = np.all([np.isfinite(out[f"settle_time_{ch}"]) for ch in L.CHANNELS], axis=0)
    assert out["success"].tolist() == (settled & ~out["diverged"].to_numpy()).tolist()


def test_every_mode_column_of_a_result_is_a_categorical_of_its_labels():
    out = quadsmc.run(pd.DataFrame({"control.kind": [3, 0], "sim.horizon": SHORT}))  # codes in
    for name in MODE_NAMES:
        col = out[name]
        assert isinstance(col.dtype, pd.CategoricalDtype), name
        assert list(col.cat.categories) == list(SPECS[name].choices), name
    assert out["control.kind"].tolist() == ["pid", "do_ntsmc"]


def test_run_takes_samples_drawn_with_scipy_qmc():
    from scipy.stats import qmc
    u = qmc.Sobol(2, scramble=True, rng=np.random.default_rng(0)).random(4)
    x = qmc.scale(u, [0.0, 0.5], [3.0, 4.0])
    out = quadsmc.run(pd.DataFrame(x, columns=["dist.*.amplitude", "gain.*.beta"]).assign(
        **{"sim.horizon": SHORT}))
    assert len(out) == 4
    np.testing.assert_array_equal(out["dist.yaw.amplitude"], x[:, 0])
    np.testing.assert_array_equal(out["gain.alt.beta"], x[:, 1])


@pytest.mark.parametrize("df,needles", [
    (pd.DataFrame({"dist.roll.amplitud": [1.0]}), ["dist.roll.amplitud", "did you mean dist.roll.amplitude"]),
    (pd.DataFrame({"control.switching": ["bang"]}), ["control.switching", "cannot read 'bang'", "row 0"]),
    (pd.DataFrame({"gain.roll.L": [1.0, -2.0]}), ["gain.roll.L", "> 0", "row 1"]),
    (pd.DataFrame({"gain.roll.L": [1.0, np.nan]}), ["gain.roll.L", "NaN", "row 1"]),
    (pd.DataFrame({"gain.roll.L": ["x"]}), ["gain.roll.L", "needs numbers"]),
    (pd.DataFrame({"gain.roll.L": []}), ["needs at least one row"]),
])
def test_bad_frames_are_one_line_naming_the_column(df, needles):
    with pytest.raises(ParameterError) as err:
        quadsmc.run(df)
    text = str(err.value)
    assert "\n" not in text
    for n in needles:
        assert n in text, (n, text)


def test_progress_bar_only_when_asked(capfd):
    df = pd.DataFrame({"sim.horizon": [SHORT, SHORT]})
    quadsmc.run(df)
    assert capfd.readouterr().err == ""
    quadsmc.run(df, progress=True, chunk_size=1)
    assert "2/2 samples" in capfd.readouterr().err


def test_top_level_sweep_is_the_function_and_labels_modes(capfd):
    from quadsmc.study.definition import SweepDef
    assert callable(quadsmc.sweep) and SweepDef
    df = quadsmc.sweep({"name": "d", "n": 2, "base": {"sim.horizon": SHORT},
                        "vary": {"control.kind": {"dist": "grid", "values": ["pid", "linear_smc"]},
                                 "dist.roll.amplitude": {"dist": "uniform", "low": 0, "high": 1}}})
    assert df["control.kind"].tolist() == ["pid", "pid", "linear_smc", "linear_smc"]
    assert capfd.readouterr().err == ""


def _old_style(path, out):
    """Rewrite a result as files were before labels: mode columns as float codes."""
    t = pq.read_table(path)
    for name in MODE_NAMES:
        i = t.schema.get_field_index(name)
        codes = codes_of(t.column(i).to_pandas(), name)
        t = t.set_column(i, t.schema.field(i).with_type(pa.float64()), pa.array(codes))
    pq.write_table(t, out)
    return out


def test_sweep_files_store_labels_and_old_files_with_codes_read_as_labels(tmp_path, figures):
    out = tmp_path / "s.parquet"
    r = invoke("run", "switching", "--n", 2, "--set", "sim.horizon=0.3", "--out", out, "-q")
    assert r.exit_code == 0, r.output
    schema = pq.read_schema(out)
    for name in MODE_NAMES:
        f = schema.field(name)
        assert pa.types.is_dictionary(f.type) and f.metadata[b"unit"] == b"-", name
    new, _ = result_files.read_results(out)
    old = _old_style(out, tmp_path / "old.parquet")
    assert pa.types.is_floating(pq.read_schema(old).field("control.switching").type)
    back, _ = result_files.read_results(old)
    pd.testing.assert_frame_equal(back, new)
    for f in (out, old):   # the readers of mode columns, on both
        r = invoke("summarize", f, "--where", "control.switching=tanh", "--json")
        assert json.loads(r.output)["rates"][0]["n"] == 2
        r = invoke("summarize", f, "--by", "control.switching")
        assert r.exit_code == 0 and all(lab in r.output for lab in ("sign", "sat", "tanh"))
        r = invoke("plot", f, "--x", "control.switching", "--y", "dist.roll.amplitude")
        assert r.exit_code == 0, r.output
        assert figures.made(f.parent, f.stem + "-success-*")


def test_a_resume_merges_old_float_parts_with_new_label_parts(tmp_path):
    from quadsmc.study.definition import SweepDef
    from quadsmc.study.merge import merge_parts
    from quadsmc.study.sweep import parts_dir, run_sweep
    defn = SweepDef.load("switching", n=2, overrides=["sim.horizon=0.3"])
    out = tmp_path / "s.parquet"
    res = run_sweep(defn, tmp_path / "full.parquet", chunk_size=2)
    from quadsmc.files import owned
    parts = parts_dir(out)
    parts.mkdir()
    full = pq.read_table(res.path)
    meta = json.loads(full.schema.metadata[result_files.META_KEY])
    owned.write_manifest(parts, {"sweep_digest": defn.digest, "meta": meta}, journal=True)
    for a in range(0, 6, 2):
        piece = full.slice(a, 2).replace_schema_metadata(full.schema.metadata)
        pq.write_table(piece, parts / f"part-{a:09d}-{a + 2:09d}.parquet")
    _old_style(parts / "part-000000000-000000002.parquet", parts / "part-000000000-000000002.parquet")
    for a in range(0, 6, 2):          # recorded in the journal, as a sweep records its parts
        name = f"part-{a:09d}-{a + 2:09d}.parquet"
        owned.journal_append(parts, {"file": name, **owned.file_entry(parts / name)})
    assert merge_parts(parts, out, meta) == 6
    a, _ = result_files.read_results(out)
    b, _ = result_files.read_results(res.path)
    pd.testing.assert_frame_equal(a, b)


def test_compare_table_reads_labelled_results(tmp_path):
    out = tmp_path / "c.parquet"
    r = invoke("compare", "--n", 2, "--set", "sim.horizon=0.3", "--out", out, "--no-plots", "-q")
    assert r.exit_code == 0, r.output
    df, _ = result_files.read_results(out)
    assert (df["controller"].astype(str) == df["control.kind"].astype(str)).all()
    assert list(result_compare.compare_table(df)["controller"]) == list(L.CONTROLLERS)


def test_label_modes_turns_codes_outside_the_choices_into_missing():
    df = label_modes(pd.DataFrame({"control.switching": [0.0, 2.0, 7.0, np.nan]}))
    assert df["control.switching"].tolist()[:2] == ["sign", "tanh"]
    assert df["control.switching"].isna().tolist() == [False, False, True, True]
