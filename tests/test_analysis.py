"""One analysis API for Python and the CLI: quadsmc.summarize, plot, report and
save take the DataFrame quadsmc.run returns (metadata in DataFrame.attrs) or
a result file; figures are Figure objects that leave matplotlib's global
state alone; Trajectory.plot returns its figures."""
import io
import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import quadsmc
from quadsmc import UserError
from quadsmc.cli import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def out():
    """16 scenarios over two parameters, short runs."""
    rng = np.random.default_rng(3)
    df = pd.DataFrame({"dist.*.amplitude": rng.uniform(0, 12, 16),
                       "gain.roll.beta": rng.uniform(0.5, 8, 16), "sim.horizon": 3.0})
    return quadsmc.run(df)


def test_run_carries_its_metadata_and_units(out):
    meta = out.attrs["quadsmc"]
    assert meta["kind"] == "frame" and meta["n_total"] == 16
    # the parameters that vary, every * expanded; sim.horizon is held
    assert set(meta["varied"]) == {f"dist.{c}.amplitude" for c in ("roll", "pitch", "yaw", "alt")} \
        | {"gain.roll.beta"}
    assert out.attrs["units"]["dist.roll.amplitude"] == "rad/s"


def test_summarize_a_frame_against_counts_and_scipy(out):
    from scipy.stats import binomtest
    s = quadsmc.summarize(out)
    r = s.rates.iloc[0]
    k, n = int(out["success"].sum()), len(out)
    assert (r["n"], r["success"]) == (n, k) and s.n_samples == n
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert r["success_ci_lo"] == pytest.approx(ci.low, abs=1e-12)
    assert r["success_ci_hi"] == pytest.approx(ci.high, abs=1e-12)
    q = s.quantiles.set_index("metric").loc["max_abs_e_roll"]
    v = out["max_abs_e_roll"].to_numpy(float)
    assert q["p50"] == pytest.approx(np.percentile(v[np.isfinite(v)], 50))
    assert set(s.drivers["parameter"]) <= set(out.attrs["quadsmc"]["varied"])
    rates, quants = s                                   # unpacks as the two tables
    assert rates is s.rates and quants is s.quantiles
    assert "16 samples" in repr(s) and "<table" in s._repr_html_()


def test_the_same_summary_from_the_frame_a_to_parquet_file_and_a_saved_file(out, tmp_path):
    pandas_file = tmp_path / "by-pandas.parquet"
    out.to_parquet(pandas_file)                     # pandas keeps df.attrs in the file
    saved = quadsmc.save(out, tmp_path / "saved.parquet")
    want = quadsmc.summarize(out).rates
    for f in (pandas_file, saved):
        pd.testing.assert_frame_equal(quadsmc.summarize(f).rates, want)
        r = invoke("summarize", f, "--json")
        assert r.exit_code == 0, r.output
        assert json.loads(r.output)["rates"][0]["success"] == int(out["success"].sum())
    assert quadsmc.units(saved)["dist.roll.amplitude"] == "rad/s"
    with pytest.raises(UserError, match="exists; pass --overwrite"):
        quadsmc.save(out, saved)
    assert quadsmc.save(out, saved, overwrite=True) == saved


def test_without_metadata_one_line_says_what_is_missing(out, tmp_path):
    bare = pd.DataFrame(out)                # a copy ...
    bare.attrs = {}                         # ... that lost its attrs
    for call in (quadsmc.summarize, quadsmc.plot):
        with pytest.raises(UserError, match=r"no quadsmc metadata \(df.attrs\['quadsmc'\]") as e:
            call(bare)
        assert "\n" not in str(e.value)
    plain = tmp_path / "plain.parquet"
    bare.to_parquet(plain)
    for cmd in ("summarize", "plot", "report"):
        r = invoke(cmd, plain)
        assert r.exit_code == 2 and r.output.count("\n") == 1, (cmd, r.output)
        assert "no 'quadsmc' metadata in the file" in r.output
    assert not (tmp_path / "plain-report.html").exists()


def test_plot_returns_figures_and_leaves_matplotlib_alone(out):
    import matplotlib
    import matplotlib.figure
    before = dict(matplotlib.rcParams)
    backend = dict.__getitem__(matplotlib.rcParams, "backend")    # without resolving it
    figs = quadsmc.plot(out, bins=4)
    assert {"drivers", "histograms"} <= set(figs) and any(n.startswith("success-") for n in figs)
    assert all(isinstance(f, matplotlib.figure.Figure) for f in figs.values())
    assert dict.__getitem__(matplotlib.rcParams, "backend") is backend
    assert dict(matplotlib.rcParams) == before
    png = figs["drivers"]._repr_png_()
    assert png.startswith(b"\x89PNG")
    # the notebook view: a PNG under each name (two of them drawn: the rest is the same code)
    two = type(figs)({k: figs[k] for k in ("drivers", "histograms")})
    page = two._repr_html_()
    assert page.count("data:image/png;base64,") == 2 and "<code>histograms</code>" in page


def test_plot_refuses_an_axis_the_result_does_not_vary(out, tmp_path):
    with pytest.raises(UserError, match=r"--x vehicle.mass: this result does not vary it"):
        quadsmc.plot(out, x="vehicle.mass")
    f = quadsmc.save(out, tmp_path / "r.parquet")
    r = invoke("plot", f, "--x", "vehicle.mass")
    assert r.exit_code == 2 and r.output.count("\n") == 1 and "does not vary" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.parquet"]


def test_tied_parameters_get_one_figure_named_and_labelled_with_the_whole_group(out, tmp_path,
                                                                                figures):
    # dist.*.amplitude: one column on four channels; gain.roll.beta alone
    amps = [f"dist.{c}.amplitude" for c in ("roll", "pitch", "yaw", "alt")]
    assert all(np.array_equal(out[a], out[amps[0]]) for a in amps)
    figs = quadsmc.plot(out, bins=4)
    group = "rms_e_late-vs-dist.roll+pitch+yaw+alt.amplitude"
    assert sorted(n for n in figs if "-vs-" in n) == [group, "rms_e_late_roll-vs-gain.roll.beta"]
    fig = figs[group]
    assert len(fig.axes) == 5                  # one metric panel per channel, the success rate
    assert [a.get_ylabel().split()[0] for a in fig.axes[:4]] == [f"rms_e_late_{c}" for c in
                                                                 ("roll", "pitch", "yaw", "alt")]
    label = fig.axes[-1].get_xlabel().replace("\n", " ")
    assert all(a in label for a in amps) and all(a in fig.axes[0].get_title().replace("\n", " ")
                                                 for a in amps[1:])
    # --x names one member: the same group's figure
    assert [n for n in quadsmc.plot(out, bins=4, x="dist.pitch.amplitude") if "-vs-" in n] == \
        ["rms_e_late-vs-dist.pitch+roll+yaw+alt.amplitude"]
    # the command line writes the same set
    f = quadsmc.save(out, tmp_path / "r.parquet")
    r = invoke("plot", f, "--bins", 4)
    assert r.exit_code == 0, r.output
    assert [p.name for p in figures.made(tmp_path, "r-*-vs-*.png")] == \
        [f"r-{group}.png", "r-rms_e_late_roll-vs-gain.roll.beta.png"]


def test_tied_groups_from_the_sweep_definition_and_from_identical_columns():
    from quadsmc.results.ranking import group_name, metrics_name, tied_groups
    df = pd.DataFrame({"gain.roll.L": [1.0, 2.0, 3.0], "gain.pitch.L": [1.0, 2.5, 3.0],
                       "a": [4.0, 5.0, 6.0], "b": [4.0, 5.0, 6.0], "c": [4.0, 5.0, 7.0]})
    meta = {"sweep": {"vary": [{"name": "gain.*.L", "dist": "loguniform"}]}}
    names = ["gain.roll.L", "a", "gain.pitch.L", "c", "b"]
    # declared: tied though the columns differ (here by hand); identical: a and b
    assert tied_groups(df, names, meta) == [["gain.roll.L", "gain.pitch.L"], ["a", "b"], ["c"]]
    assert tied_groups(df, names) == [["gain.roll.L"], ["a", "b"], ["gain.pitch.L"], ["c"]]
    assert group_name(["gain.roll.L", "gain.pitch.L"]) == "gain.roll+pitch.L"
    assert group_name(["a", "b"]) == "a+b" and group_name(["c"]) == "c"
    assert metrics_name(["rms_e_late_roll", "rms_e_late_alt"]) == "rms_e_late"
    assert metrics_name(["tv_u_roll", "max_abs_e_roll"]) == "tv_u_roll+max_abs_e_roll"


def test_one_panel_figures_draw_into_the_callers_axes(out):
    from matplotlib.figure import Figure

    from quadsmc.figures.plots import ranking_chart
    fig = Figure()
    ax1, ax2 = fig.subplots(1, 2)
    got = ranking_chart(quadsmc.summarize(out).drivers, ax=ax2)
    assert got is fig and len(fig.axes) == 2 and ax2.patches and not ax1.patches


def test_summarize_csv_is_one_table_a_call(out, tmp_path):
    f = quadsmc.save(out, tmp_path / "r.parquet")
    s = quadsmc.summarize(f)
    for name in ("rates", "quantiles", "drivers"):
        r = invoke("summarize", f, "--csv", name)
        assert r.exit_code == 0, r.output
        got = pd.read_csv(io.StringIO(r.output))
        assert list(got.columns) == list(s.table(name).columns) and len(got) == len(s.table(name))
    r = invoke("summarize", f, "--csv", "tables")
    assert r.exit_code == 2 and r.output.count("\n") == 1
    assert "choose one of rates, quantiles, drivers" in r.output


def test_report_from_a_frame_and_the_overwrite_rule(out, tmp_path, monkeypatch):
    from conftest import quick_save

    from quadsmc.figures import plots
    # figures stood in for (test_results draws a report's figures for real)
    monkeypatch.setattr(plots, "_save", quick_save)
    page = quadsmc.report(out, tmp_path / "page.html", bins=4)
    text = page.read_text()
    assert "the DataFrame: 16 samples" in text and text.count("data:image/png;base64,") >= 3
    with pytest.raises(UserError, match="exists; pass --overwrite"):
        quadsmc.report(out, page)
    with pytest.raises(UserError, match="pass out="):
        quadsmc.report(out)
    f = quadsmc.save(out, tmp_path / "r.parquet")
    r = invoke("report", f, "--bins", 4, "-q")
    assert r.exit_code == 0 and r.output == ""
    r = invoke("report", f, "--bins", 4)
    assert r.exit_code == 2 and "pass --overwrite" in r.output
    assert invoke("report", f, "--bins", 4, "--overwrite").exit_code == 0


def test_trajectory_plot_returns_its_figures_and_writes_nothing(tmp_path, monkeypatch):
    import matplotlib.figure
    monkeypatch.chdir(tmp_path)
    traj = quadsmc.simulate({"sim.horizon": 1.0}, every=10)
    figs = traj.plot()
    assert len(figs) == 16 and {"overview", "sliding", "path3d", "tracking_error",
                                "fig04_roll_output", "fig15_alt_disturbance"} <= set(figs)
    assert all(isinstance(f, matplotlib.figure.Figure) for f in figs.values())
    assert list(tmp_path.iterdir()) == []
    fig = matplotlib.figure.Figure()
    ax = fig.add_subplot()
    assert traj.plot("fig04_roll_output", ax=ax) is fig and ax.lines
    with pytest.raises(UserError, match=r"not a figure of a trajectory.*save_figures\(out_dir\)"):
        traj.plot("figs/")
    assert "ran to the horizon" in traj._repr_html_() and "<table>" in traj._repr_html_()


def test_a_diverged_run_says_which_test_fired_when_and_its_figures_mark_it():
    traj = quadsmc.simulate({"dist.roll.amplitude": 40.0, "sim.horizon": 2.0}, every=7)
    assert traj.status is quadsmc.Status.DIVERGED
    t = traj.t_diverged
    why = traj.divergence
    assert 0 < t < 2 and why["criterion"] == "|phi| >= sim.max_angle" and why["channel"] == "roll"
    # the last recorded point is the last state before the step that diverged
    assert why["last_t"] == traj.frame["t"].iloc[-1] < t
    assert why["last_value"] == abs(traj.frame["phi"].iloc[-1]) < np.pi / 2
    assert f"diverged at t = {t:.4g} s: |phi| >= sim.max_angle" in repr(traj)
    one = traj.plot("fig04_roll_output")
    assert [list(ln.get_xdata()) for ln in one.axes[0].lines].count([t, t]) == 1
    overview = traj.plot("overview")          # 16 panels, each marked
    assert sum([list(ln.get_xdata()) for ln in a.lines].count([t, t]) for a in overview.axes) == 16
    assert quadsmc.simulate({"sim.horizon": 0.5}, every=50).divergence is None


def test_a_scenario_that_cannot_hover_is_refused_and_simulate_says_its_headroom(tmp_path):
    """4 k Ω_max² < m g: refused in one line before it runs (SPEC §15); a
    vehicle that can hover gets its hover speed √(m g / 4k) and thrust-to-weight
    4 k Ω_max² / (m g), computed here from the parameters, in --json."""
    from quadsmc import ParameterError
    with pytest.raises(ParameterError, match="rotor.omega_max: cannot hover"):
        quadsmc.simulate({"vehicle.mass": 1.5, "rotor.omega_max": 900, "sim.horizon": 0.1},
                         every=10)
    r = invoke("simulate", "--set", "vehicle.mass=1.5", "--set", "rotor.omega_max=900",
               "--set", "sim.horizon=0.1", "--out", tmp_path / "no")
    assert r.exit_code == 2 and "cannot hover" in r.output and not (tmp_path / "no").exists()
    r = invoke("simulate", "--set", "vehicle.mass=1.5", "--set", "rotor.omega_max=1200",
               "--set", "sim.horizon=0.1", "--out", tmp_path / "sim", "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["hover_rotor_speed"] == pytest.approx(np.sqrt(1.5 * 9.81 / (4 * 2.980e-6)))
    assert data["thrust_weight_max"] == pytest.approx(4 * 2.980e-6 * 1200 ** 2 / (1.5 * 9.81))
    assert data["headroom"]["hover_throttle"] == pytest.approx(data["hover_rotor_speed"] / 1200)
    r = invoke("simulate", "--set", "sim.horizon=0.1", "--out", tmp_path / "sim2", "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["thrust_weight_max"] is None   # unbounded


def test_series_have_distinct_colour_blind_safe_colours_and_markers():
    from quadsmc.figures import plots
    df = pd.DataFrame({"control.kind": ["do_ntsmc", "ntsmc_no_observer", "linear_smc", "pid"] * 4,
                       "dist.roll.amplitude": np.repeat([0.5, 2.0, 4.0, 6.0], 4),
                       "sim.horizon": 2.0})
    res = quadsmc.run(df)
    fig = plots.metric_figure(res, "dist.roll.amplitude", "rms_e_late_roll", 4)
    lines = [c.lines[0] for c in fig.axes[1].containers]     # grid values: points with bars
    assert len(lines) == 4
    assert len({ln.get_color() for ln in lines}) == 4
    assert {ln.get_color() for ln in lines} <= set(plots.OKABE_ITO)
    assert len({ln.get_marker() for ln in lines}) == 4
    legend = fig.axes[0].get_legend()
    box = legend.get_bbox_to_anchor().transformed(fig.axes[0].transAxes.inverted())
    assert box.x0 >= 1.0                       # beside the axes, not over the data


def test_success_map_bins_follow_the_sample_count(out):
    from quadsmc.figures import plots
    assert plots.map_bins(250, 10) == 5 and plots.map_bins(10_000, 10) == 10
    assert plots.map_bins(5, 10) == 2
    fig = plots.success_map_figure(out, "dist.roll.amplitude", "gain.roll.beta", 10)
    mesh = next(c for c in fig.axes[0].collections if c.__class__.__name__ == "QuadMesh")
    assert mesh.get_array().size == 4                   # 16 samples: 2 × 2 cells, not 10 × 10
    counts = [int(t.get_text()) for t in fig.axes[0].texts]
    assert sum(counts) == len(out) and len(counts) == 4


def test_a_grid_study_as_an_xarray_dataset_over_its_axes(out):
    amps, betas = [0.5, 2.0, 4.0], [1.0, 3.0]
    grid = pd.DataFrame([(a, b) for a in amps for b in betas],
                        columns=["dist.*.amplitude", "gain.roll.beta"]).assign(**{"sim.horizon": 2.0})
    res = quadsmc.run(grid)
    ds = quadsmc.to_xarray(res)
    assert dict(ds.sizes) == {"dist.roll.amplitude": 3, "gain.roll.beta": 2}   # * is one axis
    assert ds["rms_e_late_roll"].attrs["units"] == "rad"
    for a in amps:
        for b in betas:
            row = res[(res["dist.roll.amplitude"] == a) & (res["gain.roll.beta"] == b)].iloc[0]
            got = ds["max_abs_e_roll"].sel({"dist.roll.amplitude": a, "gain.roll.beta": b})
            assert float(got) == row["max_abs_e_roll"]
    with pytest.raises(UserError, match="not a full grid"):
        quadsmc.to_xarray(out)


def _log_frame(meta_dist):
    """400 synthetic samples: gain.*.L log-uniform over 0.3 .. 10, the roll
    amplitude uniform over 0.5 .. 8, success by hand; the sweep definition in
    the metadata says how gain.*.L was drawn (``meta_dist``), or nothing."""
    rng = np.random.default_rng(7)
    n = 400
    ell = np.exp(rng.uniform(np.log(0.3), np.log(10.0), n))
    df = pd.DataFrame({f"gain.{c}.L": ell for c in ("roll", "pitch", "yaw", "alt")})
    df["dist.roll.amplitude"] = rng.uniform(0.5, 8.0, n)
    df["success"] = ell > 1.0
    df["rms_e_late_roll"] = 1.0 / ell
    if meta_dist:
        vary = [{"name": "gain.*.L", "dist": meta_dist, "low": 0.3, "high": 10.0},
                {"name": "dist.roll.amplitude", "dist": "uniform", "low": 0.5, "high": 8.0}]
        df.attrs["quadsmc"] = {"kind": "sweep", "sweep": {"vary": vary},
                               "varied": [f"gain.{c}.L" for c in ("roll", "pitch", "yaw", "alt")]
                               + ["dist.roll.amplitude"]}
    return df


@pytest.mark.parametrize("meta_dist", ["loguniform", None])
def test_a_log_sampled_axis_gets_log_spaced_bins_on_a_log_axis(meta_dist):
    from quadsmc.figures import plots
    from quadsmc.results.summary import sampled_log
    df = _log_frame(meta_dist)
    assert sampled_log(df, "gain.pitch.L") and not sampled_log(df, "dist.roll.amplitude")
    fig = plots.success_map_figure(df, "gain.roll.L", "dist.roll.amplitude", 10)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    mesh = next(c for c in ax.collections if c.__class__.__name__ == "QuadMesh")
    xe = mesh.get_coordinates()[0, :, 0]
    ye = mesh.get_coordinates()[:, 0, 1]
    ell, amp = df["gain.roll.L"].to_numpy(), df["dist.roll.amplitude"].to_numpy()
    k = plots.map_bins(len(df), 10)                      # 400 samples: 6 per axis
    np.testing.assert_allclose(xe, np.geomspace(ell.min(), ell.max(), k + 1), rtol=1e-12)
    np.testing.assert_allclose(ye, np.linspace(amp.min(), amp.max(), k + 1), rtol=1e-12)
    # the counts written in the cells: numpy's 2-D histogram over the same edges
    want, _, _ = np.histogram2d(ell, amp, bins=[xe, ye])
    got = sorted(int(t.get_text()) for t in ax.texts)
    assert got == sorted(want.astype(int).ravel().tolist()) and sum(got) == len(df)
    fig = plots.metric_figure(df, "gain.roll.L", "rms_e_late_roll", 5)
    assert fig.axes[-1].get_xscale() == "log"


def test_the_sweep_definition_decides_the_bins_over_the_values():
    from quadsmc.figures import plots
    from quadsmc.results.summary import sampled_log
    df = _log_frame("uniform")        # recorded as uniform: linear bins, whatever the values
    assert not sampled_log(df, "gain.roll.L")
    fig = plots.success_map_figure(df, "gain.roll.L", "dist.roll.amplitude", 10)
    assert fig.axes[0].get_xscale() == "linear"
    plain = pd.DataFrame({"x": np.linspace(0.5, 8.0, 50), "y": np.geomspace(0.5, 8.0, 50),
                          "z": np.linspace(-1.0, 8.0, 50)})
    assert [sampled_log(plain, c) for c in "xyz"] == [False, True, False]


def test_every_png_is_saved_at_the_one_print_resolution(tmp_path, monkeypatch):
    # the saver passes PRINT_DPI to matplotlib for a PNG (nothing rendered here)
    from quadsmc.figures import plots
    assert plots.PRINT_DPI >= 150
    fig = plots.new_figure((6.0, 3.0))
    asked = []
    monkeypatch.setattr(fig, "savefig", lambda fh, **kw: (asked.append(kw), fh.write(b"x")))
    plots.save_figure(fig, tmp_path / "f", ("png", "svg"))
    assert [(k["format"], k["dpi"]) for k in asked] == [("png", plots.PRINT_DPI),
                                                        ("svg", plots.PRINT_DPI)]


@pytest.mark.slow
def test_a_saved_png_has_the_print_resolution_in_pixels_and_in_its_header(out, tmp_path):
    from PIL import Image

    from quadsmc.figures import plots
    fig = plots.metric_figure(out, "gain.roll.beta", "rms_e_late_roll", 4)
    w_in, h_in = fig.get_size_inches()
    (png,) = plots.save_figure(fig, tmp_path / "m")
    with Image.open(png) as im:
        assert im.size == (round(w_in * plots.PRINT_DPI), round(h_in * plots.PRINT_DPI))
        assert im.info["dpi"] == pytest.approx((plots.PRINT_DPI, plots.PRINT_DPI), abs=0.1)
