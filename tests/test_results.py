"""Summaries and figures of a sweep: the drivers of failure, categories and
grids kept apart, units, binomial intervals and feasibility. Synthetic result
frames written with result_files.write_parquet keep these tests fast."""
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import quadsmc.results.columns as result_columns
import quadsmc.results.files as result_files
import quadsmc.results.ranking as result_ranking
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.figures import plots
from quadsmc.results import summary as results

runner = CliRunner()
FREQS = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25, 1.5, 1.75, 2.0]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def wilson(k, n, z=1.959963984540054):
    """The Wilson score interval in closed form (Wilson 1927), independent of scipy."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def amplitude_frame(n=4000, seed=1):
    """Four amplitudes uniform on [0, 10]; success decided by yaw and altitude
    only (a diagonal boundary), feasibility by a thrust ratio."""
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"sample_id": np.arange(n)})
    for ch in L.CHANNELS:
        df[f"dist.{ch}.amplitude"] = rng.uniform(0, 10, n)
    s = df["dist.yaw.amplitude"] + df["dist.alt.amplitude"] < 10
    df["diverged"] = ~s & (rng.random(n) < 0.5)
    df["success"] = s
    for ch in L.CHANNELS:
        df[f"rms_e_late_{ch}"] = rng.lognormal(-5, 1, n)
        df[f"max_abs_e_{ch}"] = rng.random(n)
    df["max_thrust_weight"] = rng.uniform(1, 5, n)
    df["max_rotor_speed"] = 400 * np.sqrt(df["max_thrust_weight"])
    df["feasible"] = (df["max_thrust_weight"] <= 4.0).astype(float)
    df.loc[:9, "feasible"] = np.nan                      # NaN-safe
    meta = {"varied": [f"dist.{ch}.amplitude" for ch in L.CHANNELS],
            "sweep": {"name": "amplitude"}}
    return df, meta


def mismatch_frame(n=20, seed=2, labels=False):
    """Three controllers × 13 grid values of the observer frequency × n draws.
    Each controller has its own error level, so pooling them would show."""
    rng = np.random.default_rng(seed)
    kinds = [0.0, 1.0, 3.0]
    k, f = np.meshgrid(kinds, FREQS, indexing="ij")
    k = np.repeat(k.ravel(), n)
    f = np.repeat(f.ravel(), n)
    m = k.size
    df = pd.DataFrame({"sample_id": np.arange(m), "control.kind": k})
    for ch in L.CHANNELS:
        df[f"dist.{ch}.observer_frequency"] = f
        df[f"dist.{ch}.amplitude"] = rng.uniform(0, 3, m)
        df[f"rms_e_late_{ch}"] = np.select([k == 0, k == 1], [0.01, 0.1], 1.0) * (1 + 0.01 * rng.random(m))
    df["diverged"] = False
    df["success"] = rng.random(m) < np.select([k == 0, k == 1], [0.9, 0.5], 0.1)
    df["controller"] = pd.Categorical(np.asarray(L.CONTROLLERS)[k.astype(int)],
                                      categories=list(L.CONTROLLERS))
    if labels:     # a mode stored as its labels, as another writer may do
        df["control.kind"] = df["controller"].astype(str)
    meta = {"varied": ["control.kind"] + [f"dist.{ch}.observer_frequency" for ch in L.CHANNELS]
            + [f"dist.{ch}.amplitude" for ch in L.CHANNELS], "sweep": {"name": "fm"}}
    return df, meta


@pytest.fixture(scope="module")
def amp_file(tmp_path_factory):
    df, meta = amplitude_frame()
    return result_files.write_parquet(df, tmp_path_factory.mktemp("amp") / "amp.parquet", meta)


@pytest.fixture(scope="module")
def fm_file(tmp_path_factory):
    df, meta = mismatch_frame()
    return result_files.write_parquet(df, tmp_path_factory.mktemp("fm") / "fm.parquet", meta)


# --------------------------------------------------------------------------
# intervals
# --------------------------------------------------------------------------
@pytest.mark.parametrize("k,n", [(0, 8), (3, 8), (8, 8), (50, 100), (731, 1000), (1, 5000)])
def test_wilson_interval_equals_the_closed_form(k, n):
    lo, hi = results.binomial_interval(k, n)
    rlo, rhi = wilson(k, n)
    assert lo == pytest.approx(max(rlo, 0.0), abs=1e-12) and hi == pytest.approx(min(rhi, 1.0), abs=1e-12)
    assert lo <= k / n <= hi


def test_wilson_interval_equals_scipy_at_every_level_and_shape():
    """The written-out interval against scipy.stats.binomtest's, which it
    replaced (so that a summary need not import scipy.stats)."""
    from scipy.stats import binomtest
    ks, ns = [], []
    for n in (1, 2, 7, 40, 333, 5000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            ks.append(k), ns.append(n)
    ks, ns = np.array(ks), np.array(ns)
    for level in (0.5, 0.9, 0.95, 0.99, 0.999):
        lo, hi = results.binomial_interval(ks.reshape(-1, 1), ns.reshape(-1, 1), level)
        assert lo.shape == (len(ks), 1)
        for i, (k, n) in enumerate(zip(ks, ns)):
            ci = binomtest(int(k), int(n)).proportion_ci(level, method="wilson")
            assert lo[i, 0] == pytest.approx(ci.low, abs=1e-12)
            assert hi[i, 0] == pytest.approx(ci.high, abs=1e-12)
            assert 0.0 <= lo[i, 0] <= k / n <= hi[i, 0] <= 1.0
    assert results.binomial_interval(0, 9)[0] == 0.0 and results.binomial_interval(9, 9)[1] == 1.0
    assert all(math.isnan(v) for v in results.binomial_interval(0, 0))
    for bad in (0.0, 1.0, 95):
        with pytest.raises(ValueError, match="level"):
            results.binomial_interval(1, 2, bad)


def test_intervals_contain_the_estimate_and_shrink_with_n():
    widths = []
    for n in (10, 100, 1000, 10000):
        lo, hi = results.binomial_interval(3 * n // 10, n)
        assert lo < 0.3 < hi
        widths.append(hi - lo)
    assert all(a > b for a, b in zip(widths, widths[1:]))
    lo, hi = results.binomial_interval(np.array([0, 5]), np.array([0, 10]))
    assert np.isnan(lo[0]) and np.isnan(hi[0]) and lo[1] < 0.5 < hi[1]


# --------------------------------------------------------------------------
# the drivers of failure
# --------------------------------------------------------------------------
def test_ranking_finds_the_parameters_that_decide_success():
    df, meta = amplitude_frame()
    ranking = result_ranking.rank_drivers(df, meta["varied"])
    assert set(ranking["parameter"][:2]) == {"dist.yaw.amplitude", "dist.alt.amplitude"}
    assert result_ranking.boundary_pair(ranking) in (("dist.yaw.amplitude", "dist.alt.amplitude"),
                                              ("dist.alt.amplitude", "dist.yaw.amplitude"))
    noise = ranking.set_index("parameter").loc[["dist.roll.amplitude", "dist.pitch.amplitude"]]
    top = ranking["mutual_information"].iloc[1]
    assert (noise["mutual_information"] < 0.05 * top).all()
    assert (noise["spread"] < 0.15).all()


def test_ranking_counts_identical_columns_once_and_keeps_controllers_apart():
    df, meta = mismatch_frame()
    ranking = result_ranking.rank_drivers(df, meta["varied"])
    # control.kind, the observer frequency (one column, tied across channels), four amplitudes
    assert len(ranking) == 6
    row = ranking.set_index("parameter").loc["dist.roll.observer_frequency"]
    assert row["same_as"] == "dist.pitch.observer_frequency, dist.yaw.observer_frequency, " \
                             "dist.alt.observer_frequency" and row["kind"] == "grid"
    assert ranking["parameter"].iloc[0] == "control.kind"      # the only thing that matters here


def test_summarize_prints_the_ranking_and_plot_maps_the_top_two(amp_file, figures):
    r = invoke("summarize", amp_file)
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("what explains success"))
    assert "mutual information" in lines[at]
    first = [line.split()[1] for line in lines[at:] if line.lstrip().startswith(("1.", "2."))]
    assert set(first[:2]) == {"dist.yaw.amplitude", "dist.alt.amplitude"}
    r = invoke("plot", amp_file, "--bins", 5)
    assert r.exit_code == 0, r.output
    maps = [p for p in r.output.split() if "-success-" in p]
    assert len(maps) == 1 and "dist.yaw.amplitude" in maps[0] and "dist.alt.amplitude" in maps[0]
    assert [str(p) for p in figures.made(amp_file.parent, "*-success-*")] == maps
    assert any(p.endswith("-drivers.png") for p in r.output.split())
    r = invoke("plot", amp_file, "--x", "dist.roll.amplitude", "--y", "dist.pitch.amplitude",
               "--overwrite")      # the -drivers figure is there from the first plot
    assert r.exit_code == 0 and "success-dist.roll.amplitude-dist.pitch.amplitude" in r.output


# --------------------------------------------------------------------------
# categories and grids
# --------------------------------------------------------------------------
@pytest.mark.parametrize("labels", [False, True])
def test_a_file_with_three_controllers_never_yields_a_pooled_median(labels):
    df, _ = mismatch_frame(labels=labels)
    rates, quants = results.summarize(df, by="dist.roll.observer_frequency",
                                      metrics=["rms_e_late_roll"])
    assert len(rates) == 3 * 13 and (rates["n"] == 20).all()
    assert list(dict.fromkeys(rates["control.kind"])) == ["do_ntsmc", "ntsmc_no_observer", "pid"]
    for kind, level in (("do_ntsmc", 0.01), ("ntsmc_no_observer", 0.1), ("pid", 1.0)):
        p50 = quants.loc[quants["control.kind"] == kind, "p50"]
        assert len(p50) == 13 and np.allclose(p50, level, rtol=0.02)
    # no --by: still one row per controller
    rates, quants = results.summarize(df, metrics=["rms_e_late_roll"])
    assert list(rates["control.kind"]) == ["do_ntsmc", "ntsmc_no_observer", "pid"]
    assert np.allclose(quants["p50"], [0.01, 0.1, 1.0], rtol=0.02)


def test_the_13_value_grid_gives_13_groups_by_exact_value():
    df, _ = mismatch_frame()
    rates, _ = results.summarize(df, by="dist.roll.observer_frequency", split=False, metrics=[])
    assert rates["dist.roll.observer_frequency.lo"].tolist() == FREQS
    assert (rates["n"] == 60).all()
    codes, kind, labels, lo, hi = results.levels_of(df, "dist.roll.observer_frequency", 10)
    assert kind == "grid" and lo == FREQS and len(labels) == 13


def test_by_a_and_by_b_group_by_every_combination():
    df, _ = mismatch_frame()
    rates, _ = results.summarize(df, by=["control.kind", "dist.roll.observer_frequency"],
                                 metrics=[])
    pairs = list(zip(rates["control.kind"], rates["dist.roll.observer_frequency.lo"]))
    assert pairs == [(k, f) for k in ("do_ntsmc", "ntsmc_no_observer", "pid") for f in FREQS]
    sel = df[(df["control.kind"] == 1.0) & (df["dist.roll.observer_frequency"] == 1.25)]
    row = rates[(rates["control.kind"] == "ntsmc_no_observer")
                & (rates["dist.roll.observer_frequency.lo"] == 1.25)].iloc[0]
    assert row["n"] == len(sel) and row["success"] == int(sel["success"].sum())


def test_cli_by_twice_and_mode_labels(fm_file):
    r = invoke("summarize", fm_file, "--by", "control.kind", "--by",
               "dist.roll.observer_frequency", "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    assert data["by"] == ["control.kind", "dist.roll.observer_frequency"]
    assert len(data["rates"]) == 39
    assert {x["control.kind"] for x in data["rates"]} == {"do_ntsmc", "ntsmc_no_observer", "pid"}
    for x in data["rates"]:
        lo, hi = wilson(x["success"], x["n"])
        assert x["success_ci_lo"] == pytest.approx(max(lo, 0), abs=1e-12)
        assert x["success_ci_hi"] == pytest.approx(min(hi, 1), abs=1e-12)
    r = invoke("summarize", fm_file, "--by", "dist.roll.observer_frequency")
    assert r.exit_code == 0 and "pid" in r.output and "1.75" in r.output
    data = json.loads(invoke("summarize", fm_file, "--where", "control.kind=pid", "--json").output)
    assert "control.kind" not in {d["parameter"] for d in data["drivers"]}   # held at one label
    assert [x["n"] for x in data["rates"]] == [13 * 20] and data["split"] == []
    r = invoke("summarize", fm_file, "--by", "control.kind", "--by", "control.kind")
    assert r.exit_code == 2 and r.output.count("\n") == 1 and "given twice" in r.output


def test_figures_draw_one_series_per_controller(monkeypatch, tmp_path):
    df, meta = mismatch_frame()
    axes_seen = []
    real_save = plots._save

    def keep(fig, path, fmt):
        axes_seen.append((path.name, fig.axes))
        return real_save(fig, path, fmt)
    monkeypatch.setattr(plots, "_save", keep)
    plots.metric_vs_param(df, "dist.roll.observer_frequency", "rms_e_late_roll", 10,
                          tmp_path / "m")
    top = axes_seen[-1][1][0]
    texts = [t.get_text() for t in top.get_legend().get_texts()]
    for kind in ("do_ntsmc", "ntsmc_no_observer", "pid"):
        assert sum(t.startswith(kind + ":") for t in texts) == 1, texts
    assert len(texts) == 3 and all("median" in t and "5–95 %" in t for t in texts)
    # grid values as 13 ticks, never 10 bins
    assert [t.get_text() for t in axes_seen[-1][1][1].get_xticklabels()] == \
        [f"{v:.4g}" for v in FREQS]
    plots.success_map(df, "dist.roll.observer_frequency", "dist.roll.amplitude", 4,
                      tmp_path / "s")
    titles = [a.get_title() for a in axes_seen[-1][1] if a.get_title()]
    assert {"do_ntsmc", "ntsmc_no_observer", "pid"} <= set(titles)
    plots.histograms(df, ["rms_e_late_roll"], tmp_path / "h")
    fig_axes = axes_seen[-1][1]
    legend = fig_axes[0].figure.legends[0]
    labels = [t.get_text() for t in legend.get_texts()]
    assert "pid: successful" in labels and "pid: failed" in labels and len(labels) == 6
    assert fig_axes[0].get_ylabel() == "samples"


# --------------------------------------------------------------------------
# units
# --------------------------------------------------------------------------
def test_every_axis_label_carries_the_unit_from_the_file(monkeypatch, amp_file):
    df, _ = result_files.read_results(amp_file)
    assert df.attrs["units"]["dist.yaw.amplitude"] == "rad/s"
    assert df.attrs["units"]["max_rotor_speed"] == "rad/s"
    df.attrs["units"]["dist.alt.amplitude"] = "m/s (from the file)"   # the file's word wins
    labels = []
    real_save = plots._save

    def keep(fig, path, fmt):
        for a in fig.axes:
            if a.get_visible() and a.get_xlabel():
                labels.extend([a.get_xlabel(), a.get_ylabel()])
        return real_save(fig, path, fmt)
    monkeypatch.setattr(plots, "_save", keep)
    base = amp_file.parent / "u"
    plots.metric_vs_param(df, "dist.alt.amplitude", "rms_e_late_alt", 5, base)
    plots.success_map(df, "dist.yaw.amplitude", "dist.alt.amplitude", 5, base)
    plots.histograms(df, ["rms_e_late_roll", "max_thrust_weight", "max_rotor_speed"], base)
    assert "dist.alt.amplitude [m/s (from the file)]" in labels
    assert "dist.yaw.amplitude [rad/s]" in labels
    assert any("max_rotor_speed [rad/s]" in lab for lab in labels)
    assert any("max_thrust_weight [-]" in lab for lab in labels)
    for lab in labels:
        if lab not in ("samples",):
            assert "[" in lab and "]" in lab, lab


def test_colour_maps_are_colour_blind_safe(monkeypatch, amp_file):
    df, _ = result_files.read_results(amp_file)
    maps = []
    real_save = plots._save

    def keep(fig, path, fmt):
        maps.extend(im.get_cmap().name for a in fig.axes for im in a.collections
                    if hasattr(im, "get_array") and im.get_array() is not None
                    and im.__class__.__name__ == "QuadMesh")
        return real_save(fig, path, fmt)
    monkeypatch.setattr(plots, "_save", keep)
    plots.success_map(df, "dist.yaw.amplitude", "dist.alt.amplitude", 5, amp_file.parent / "c")
    assert maps and set(maps) <= {"viridis", "cividis"}


# --------------------------------------------------------------------------
# feasibility
# --------------------------------------------------------------------------
def test_summaries_report_infeasible_successes_separately(amp_file):
    df, _ = result_files.read_results(amp_file)
    rates, _ = results.summarize(df, metrics=[])
    r = rates.iloc[0]
    s = df["success"].to_numpy(bool)
    f = df["feasible"].to_numpy(float)
    assert r["success_infeasible"] == int((s & (f == 0)).sum()) > 0
    assert r["feasible_success_rate"] == pytest.approx((s & (f == 1)).sum() / len(df))
    assert r["success_infeasible_rate"] == pytest.approx((s & (f == 0)).sum() / len(df))
    out = invoke("summarize", amp_file)
    assert out.exit_code == 0
    line = next(x for x in out.output.splitlines() if x.startswith("success & infeasible"))
    assert line.split()[3] == str(int(r["success_infeasible"]))
    assert "max_thrust_weight" in out.output and "max_rotor_speed" in out.output


def test_files_without_feasibility_say_so(tmp_path):
    df, meta = amplitude_frame(n=200)
    df = df.drop(columns=["feasible", "max_thrust_weight", "max_rotor_speed"])
    p = result_files.write_parquet(df, tmp_path / "old.parquet", meta)
    r = invoke("summarize", p)
    assert r.exit_code == 0 and "feasibility: not recorded" in r.output


# --------------------------------------------------------------------------
# trajectory figures
# --------------------------------------------------------------------------
def test_input_envelope_holds_the_extremes_of_a_chattering_signal():
    t = np.arange(20000) * 1e-3
    u = np.sin(t) + 0.3 * np.where(np.arange(t.size) % 2, 1.0, -1.0)   # 1 kHz chattering
    tm, lo, hi, mean = plots.envelope(t, u, windows=400)
    assert tm.size == 400
    # the band holds the chattering (0.6 peak to peak) plus what sin moves in a 50 ms window
    assert (hi - lo >= 0.6 - 1e-12).all() and (hi - lo <= 0.6 + 0.051).all()
    np.testing.assert_allclose(mean, np.sin(tm), atol=0.01)


@pytest.mark.parametrize("rendered", [pytest.param(False, id="built"),
                                      pytest.param(True, id="rendered", marks=pytest.mark.slow)])
def test_trajectory_figures_draw_log_observer_error_and_sliding_variables(monkeypatch, tmp_path,
                                                                          rendered):
    """What the figures hold, read off their axes at savefig; the fast tier
    skips the drawing itself (test_cli's simulate --plot renders the set)."""
    t = np.arange(2000) * 1e-3
    frame = pd.DataFrame({name: np.zeros_like(t) for name in L.TRACE_NAMES})
    frame["t"] = t
    for ch in L.CHANNELS:
        frame[f"d_{ch}"] = np.sin(t)
        frame[f"dhat_{ch}"] = np.sin(t) + 1e-4 * np.exp(-t)
        frame[f"s_{ch}"] = np.exp(-3 * t)
    seen = []
    import matplotlib.figure
    real = matplotlib.figure.Figure.savefig

    def keep(self, path, *a, **k):
        # quadsmc saves into a temporary file (.<name>.quadsmc-tmp-...) renamed over <name>
        tmp = Path(getattr(path, "name", path))
        name = re.sub(r"^\.(.*)\.quadsmc-tmp-\d+-[0-9a-f]+$", r"\1", tmp.name)
        seen.append((str(tmp.with_name(name)), self.axes))
        return real(self, path, *a, **k) if rendered else None
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    written = plots.trajectory_figures(frame, dict.fromkeys(L.CHANNELS, 0.0), tmp_path)
    names = {p.name for p in written}
    assert "sliding.png" in names and "overview.png" in names and len(names) == 14
    figs = dict(seen)
    dist = figs[str(tmp_path / "fig06_roll_disturbance.png")]
    assert dist[1].get_yscale() == "log" and "d - \\hat d" in dist[1].get_ylabel()
    sliding = figs[str(tmp_path / "sliding.png")]
    assert [a.get_ylabel() for a in sliding] == [f"s_{ch} [{result_columns.unit_of(f's_{ch}')}]"
                                                 for ch in L.CHANNELS]
    inp = figs[str(tmp_path / "fig05_roll_input.png")]
    assert len(inp[0].child_axes) == 1          # the zoomed inset of the raw signal
    assert any("min–max" in t.get_text() for t in inp[0].get_legend().get_texts())


# --------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------
@pytest.mark.parametrize("args,fragment", [
    (["--by", "nosuch"], "--by nosuch: not a column"),
    (["--by", "dist.roll.amplitude", "--by", "dist.pitch.amplitude", "--by",
      "dist.yaw.amplitude", "--by", "dist.alt.amplitude", "--bins", 20], "at most 10000"),
    (["--where", "control.kind=bang"], "control.kind"),
    (["--by", "success"], "--by success: names a column of the rates table"),
])
def test_bad_summary_input_is_one_line(fm_file, args, fragment):
    r = invoke("summarize", fm_file, *args)
    assert r.exit_code == 2 and r.output.count("\n") == 1 and fragment in r.output, r.output


def test_plot_refuses_y_without_x(amp_file):
    before = sorted(p.name for p in amp_file.parent.iterdir())
    r = invoke("plot", amp_file, "--y", "dist.alt.amplitude")
    assert r.exit_code == 2 and "--y: goes with --x" in r.output
    assert sorted(p.name for p in amp_file.parent.iterdir()) == before


def test_the_real_amplitude_study_maps_yaw_and_altitude(tmp_path, figures):
    """One small real run: the boundary the issue found by hand (yaw ×
    altitude, not roll × pitch) is the one the figures choose."""
    out = tmp_path / "amp.parquet"
    r = invoke("amplitude", "--n", 200, "--out", out, "--plot", "-q")
    assert r.exit_code == 0, r.output
    maps = [p.name for p in figures.made(tmp_path, "amp-success-*.png")]
    assert maps in (["amp-success-dist.alt.amplitude-dist.yaw.amplitude.png"],
                    ["amp-success-dist.yaw.amplitude-dist.alt.amplitude.png"]), maps
    data = json.loads(invoke("summarize", out, "--json").output)
    assert {d["parameter"] for d in data["drivers"][:2]} == {"dist.yaw.amplitude",
                                                             "dist.alt.amplitude"}
    assert "mutual information" in data["drivers_method"]


# --------------------------------------------------------------------------
# the HTML report
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def report_file(tmp_path_factory):
    from pathlib import Path

    from quadsmc.study.definition import SweepDef
    df, meta = mismatch_frame()
    sweep = SweepDef.from_toml(Path(__file__).parents[1] / "sweeps" / "frequency_mismatch.toml")
    meta["sweep"] = sweep.to_dict()
    out = tmp_path_factory.mktemp("rep") / "fm.parquet"
    result_files.write_parquet(df, out, meta)
    r = invoke("report", out, "--bins", 5)
    assert r.exit_code == 0, r.output
    return out.parent / "fm-report.html", sweep


def _images(page: str):
    from html.parser import HTMLParser
    found = []

    class P(HTMLParser):
        def handle_starttag(self, tag, attrs):
            if tag == "img":
                found.append(dict(attrs)["src"])
    P().feed(page)
    return found


def test_report_is_one_page_with_every_figure_embedded(report_file):
    import base64
    import io

    import matplotlib.image
    page = report_file[0].read_text()
    srcs = _images(page)
    assert len(srcs) >= 4
    for src in srcs:
        assert src.startswith("data:image/png;base64,")       # self-contained
        img = matplotlib.image.imread(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        assert img.shape[0] > 100 and img.shape[1] > 100
    for kind in ("do_ntsmc", "ntsmc_no_observer", "pid"):
        assert f"<td class='l'>{kind}</td>" in page                   # a row per controller
    assert "95 % Wilson" in page and "What explains success" in page
    assert "quadsweep run sweep.toml" in page


def test_report_definition_reproduces_the_sweep(report_file):
    import html as html_lib
    import re
    import tomllib

    from quadsmc.study.definition import SweepDef
    page, sweep = report_file[0].read_text(), report_file[1]
    text = html_lib.unescape(re.search(r"<pre>(.*?)</pre>", page, re.S).group(1))
    again = SweepDef.from_dict(tomllib.loads(text))
    assert again.digest == sweep.digest


def test_report_refuses_to_replace_a_file_it_did_not_write(tmp_path, amp_file):
    foreign = tmp_path / "mine.html"
    foreign.write_text("<p>my notes</p>")
    r = invoke("report", amp_file, "--out", foreign)
    assert r.exit_code == 2 and r.output.count("\n") == 1 and "carries no quadsmc write record" in r.output
    assert foreign.read_text() == "<p>my notes</p>"
    r = invoke("report", amp_file, "--out", tmp_path / "x.png")
    assert r.exit_code == 2 and "an .html file" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.html"]
