"""Sampling plans through scipy.stats.qmc, held to the properties that define
them (not to captured numbers): a Latin hypercube has exactly one point per
stratum in every dimension, the first 2^m points of a scrambled Sobol'
sequence are a (0, m, 2)-net in its first two dimensions, a scrambled Halton
sequence stratifies each dimension in its base; the same seed gives the same
points, and the random-draw studies keep their draws."""
import warnings

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import UserError
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.study.builtin import amplitude
from quadsmc.study.definition import SweepDef
from quadsmc.study.sampling import Halton, LatinHypercube, Sobol, Uniform, parse_distribution

AMPS = [f"dist.{ch}.amplitude" for ch in L.CHANNELS]


def planned(dist, n, seed=0, bounds=((0.0, 2.0), (0.0, 5.0), (1.0, 3.0)), extra=()):
    names = AMPS[: len(bounds)]
    return SweepDef(name="p", n=n, seed=seed,
                    vary=tuple((nm, dist(lo, hi)) for nm, (lo, hi) in zip(names, bounds)) + extra)


def strata(x, lo, hi, n):
    return np.floor((np.asarray(x) - lo) / (hi - lo) * n).astype(int)


def test_latin_hypercube_has_one_point_per_stratum_in_every_dimension():
    bounds = ((0.0, 2.0), (0.0, 5.0), (1.0, 3.0))
    for n in (1, 7, 50, 64):
        v = planned(LatinHypercube, n, bounds=bounds).varied_values()
        for nm, (lo, hi) in zip(AMPS, bounds):
            assert sorted(strata(v[nm], lo, hi, n)) == list(range(n)), (n, nm)
    # one draw alone is a one-dimensional Latin hypercube too
    x = LatinHypercube(0.0, 1.0).draw(np.random.default_rng(1), 50)
    assert sorted(strata(x, 0, 1, 50)) == list(range(50))


def test_latin_hypercube_dimensions_are_not_the_same_permutation():
    v = planned(LatinHypercube, 200).varied_values()
    r = np.corrcoef(v[AMPS[0]], v[AMPS[1]])[0, 1]
    assert abs(r) < 0.25   # independent permutations: |r| ~ 1/sqrt(n)


def test_sobol_is_a_net_and_balanced_for_a_power_of_two():
    n = 64
    bounds = ((0.0, 1.0), (0.0, 1.0), (2.0, 6.0))
    v = planned(Sobol, n, seed=5, bounds=bounds).varied_values()
    for nm, (lo, hi) in zip(AMPS, bounds):
        assert sorted(strata(v[nm], lo, hi, n)) == list(range(n)), nm
    cells = {(a, b) for a, b in zip(strata(v[AMPS[0]], 0, 1, 8), strata(v[AMPS[1]], 0, 1, 8))}
    assert len(cells) == 64        # (0, 6, 2)-net: one point in each of the 8 x 8 boxes
    assert abs(v[AMPS[2]].mean() - 4.0) < 0.05


def test_sobol_warns_when_n_is_not_a_power_of_two():
    with pytest.warns(UserWarning, match="power of 2"):
        planned(Sobol, 10).varied_values()


def test_halton_stratifies_each_dimension_in_its_base():
    bounds = ((0.0, 1.0), (0.0, 1.0))
    v = planned(Halton, 64, bounds=bounds).varied_values()
    assert sorted(strata(v[AMPS[0]], 0, 1, 64)) == list(range(64))   # base 2
    v = planned(Halton, 81, bounds=bounds).varied_values()
    assert sorted(strata(v[AMPS[1]], 0, 1, 81)) == list(range(81))   # base 3


@pytest.mark.parametrize("dist", [LatinHypercube, Sobol, Halton])
def test_same_seed_same_points_other_seed_other_points(dist):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = planned(dist, 32, seed=4).varied_values()
        b = planned(dist, 32, seed=4).varied_values()
        c = planned(dist, 32, seed=5).varied_values()
    for nm in a:
        np.testing.assert_array_equal(a[nm], b[nm])
        assert not np.array_equal(a[nm], c[nm])
        assert a[nm].min() >= 0.0


def test_plans_and_random_draws_do_not_move_each_other():
    alone = planned(LatinHypercube, 20, seed=2).varied_values()
    with_uniform = planned(LatinHypercube, 20, seed=2,
                           extra=(("gain.*.L", Uniform(1.0, 3.0)),)).varied_values()
    for nm in alone:
        np.testing.assert_array_equal(alone[nm], with_uniform[nm])
    rng = np.random.default_rng(2)
    np.testing.assert_array_equal(with_uniform["gain.roll.L"], rng.uniform(1.0, 3.0, 20))


def test_the_amplitude_study_keeps_its_uniform_draws():
    """The default study (uniform draws, no plan) is what numpy's generator gives
    for its seed, one channel after the other: moving LHS to scipy left it alone."""
    study = amplitude()
    assert all(type(d) is Uniform for _, d in study.vary)
    v = study.varied_values()
    rng = np.random.default_rng(0)
    for nm in AMPS:
        np.testing.assert_array_equal(v[nm], rng.uniform(0.0, 10.0, 5000))


def test_plan_changes_the_digest_so_old_lhs_parts_are_not_resumed():
    import hashlib

    d = planned(LatinHypercube, 8)
    old = d.to_dict()
    old.pop("description")
    assert d.digest != hashlib.sha256(result_files.dumps(old).encode()).hexdigest()[:16]
    u = planned(Uniform, 8)
    plain = u.to_dict()
    plain.pop("description")
    assert u.digest == hashlib.sha256(result_files.dumps(plain).encode()).hexdigest()[:16]


def test_plan_keys_are_checked_like_the_others():
    assert parse_distribution("dist.roll.amplitude", {"dist": "halton", "low": 0, "high": 1}) \
        == Halton(0.0, 1.0)
    with pytest.raises(UserError, match=r"unknown key\(s\) mean for dist = 'sobol'"):
        parse_distribution("dist.roll.amplitude", {"dist": "sobol", "low": 0, "high": 1, "mean": 0})
    with pytest.raises(UserError, match="needs high"):
        parse_distribution("dist.roll.amplitude", {"dist": "lhs", "low": 0})


def test_a_sobol_sweep_file_runs(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "s"\nn = 4\n[base]\n"sim.horizon" = 0.2\n'
                 '[vary."dist.*.amplitude"]\ndist = "sobol"\nlow = 0.0\nhigh = 4.0\n')
    out = tmp_path / "s.parquet"
    r = CliRunner().invoke(app, ["run", str(f), "--out", str(out)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    x = pd.read_parquet(out)["dist.roll.amplitude"]
    assert sorted(strata(x, 0, 4, 4)) == [0, 1, 2, 3]


def _sobol_file(tmp_path, n, high):
    f = tmp_path / "s.toml"
    f.write_text(f'name = "s"\nn = {n}\n[base]\n"sim.horizon" = 0.01\n'
                 f'[vary."dist.roll.amplitude"]\ndist = "sobol"\nlow = 0.0\nhigh = {high}\n')
    return f


def test_refused_sobol_sweep_is_one_line_without_the_power_of_two_warning(tmp_path):
    """A Sobol' plan with n = 3 warns while it is drawn; when a drawn value is
    then refused (past the value budget), the refusal is the one line, not the
    warning and then the error (found by tests/test_properties.py)."""
    out = tmp_path / "o.parquet"
    r = CliRunner().invoke(app, ["run", str(_sobol_file(tmp_path, 3, 1e300)), "--out", str(out), "-q"])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: dist.roll.amplitude:"), lines
    assert not out.exists()


def test_an_accepted_sobol_sweep_still_says_the_warning_once(tmp_path):
    out = tmp_path / "o.parquet"
    r = CliRunner().invoke(app, ["run", str(_sobol_file(tmp_path, 3, 1.0)), "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warned) == 1 and "not a power of 2" in warned[0], r.stderr
