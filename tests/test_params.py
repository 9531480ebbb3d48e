"""Parameter table: names, defaults, resolution and every rule of bad input."""
import math

import numpy as np
import pytest

from quadsmc import ParameterError, Scenario, make_table
from quadsmc.core import layout as L
from quadsmc.scenario.specs import PARAM_NAMES, SPECS, column, parse_assignment


def test_every_parameter_has_unit_rule_help_and_a_column():
    assert len(PARAM_NAMES) == L.N_PARAMS == len(set(PARAM_NAMES))
    for name, spec in SPECS.items():
        assert spec.unit and spec.rule and spec.help, name
        assert PARAM_NAMES[column(name)] == name


def test_table1_and_paper_defaults():
    s = Scenario()
    assert s["vehicle.mass"] == 0.468 and s["vehicle.ixx"] == 4.856e-3
    assert s["vehicle.thrust_coeff"] == 2.980e-6 and s["vehicle.rotor_inertia"] == 3.357e-5
    assert s["init.z"] == 15.0 and s["ref.alt"] == 10.0
    assert s["sim.dt"] == 1e-3 and s["sim.horizon"] == 20.0
    for ch in L.CHANNELS:
        assert s[f"gain.{ch}.p"] == 5 and s[f"gain.{ch}.q"] == 3
        assert s[f"gain.{ch}.k1"] == 10.0          # 2·λo, λo = 5
        assert s[f"gain.{ch}.k2"] == 24.0          # (λo² − ω²)/ω, ω = 1
        assert s[f"dist.{ch}.observer_frequency"] == s[f"dist.{ch}.frequency"]


def test_derived_columns_follow_their_sources_per_row():
    t = make_table(3, {"dist.roll.frequency": [1.0, 2.0, 4.0],
                       "gain.roll.observer_pole": [5.0, 6.0, 7.0]})
    w = t[:, column("dist.roll.observer_frequency")]
    np.testing.assert_array_equal(w, [1.0, 2.0, 4.0])
    np.testing.assert_array_equal(t[:, column("gain.roll.k1")], [10.0, 12.0, 14.0])
    np.testing.assert_allclose(t[:, column("gain.roll.k2")], [24.0, 16.0, 33.0 / 4.0])
    # explicit values win over derivation
    t = make_table(1, {"dist.pitch.observer_frequency": 1.5, "gain.pitch.k1": 3.0})
    assert t[0, column("dist.pitch.observer_frequency")] == 1.5
    assert t[0, column("gain.pitch.k1")] == 3.0
    assert t[0, column("gain.pitch.k2")] == pytest.approx((25 - 2.25) / 1.5)


def test_wildcard_and_mode_labels():
    names, value = parse_assignment("gain.*.L=3.5")
    assert names == [f"gain.{ch}.L" for ch in L.CHANNELS] and value == 3.5
    assert Scenario({"control.switching": "tanh"})["control.switching"] == L.SW_TANH
    assert Scenario({"control.derivative": "zero"})["control.derivative"] == L.DER_ZERO


@pytest.mark.parametrize("overrides, fragment", [
    ({"gain.roll.p": 4}, "gain.roll.p: must be a positive odd integer"),
    ({"gain.pitch.q": -3}, "gain.pitch.q: must be a positive odd integer"),
    ({"gain.yaw.p": 7, "gain.yaw.q": 3}, "gain.yaw.p: must be such that 1 < p/q < 2"),
    ({"gain.alt.p": 3, "gain.alt.q": 3}, "1 < p/q < 2"),
    ({"gain.roll.beta": 0}, "gain.roll.beta: must be > 0"),
    ({"gain.alt.L": -1}, "gain.alt.L: must be > 0"),
    ({"gain.roll.k1": -1.0}, "gain.roll.k1: must be > 0 for A - K C to be Hurwitz"),
    ({"gain.roll.k2": -2.0}, "gain.roll.k2: must be such that w_obs² + w_obs·k2 > 0"),
    ({"sim.dt": 0}, "sim.dt: must be > 0"),
    ({"sim.dt": -1e-3}, "sim.dt: must be > 0"),
    ({"sim.horizon": 1.0005}, "sim.horizon: must be a whole number of sim.dt steps"),
    ({"dist.roll.amplitude": -0.1}, "dist.roll.amplitude: must be >= 0"),
    ({"control.switching": 3}, "control.switching: must be one of sign (0), sat (1), tanh (2)"),
    ({"rotor.omega_min": 900, "rotor.omega_max": 800}, "rotor.omega_min: must be <= rotor.omega_max"),
    ({"init.phi": 2.0}, "init.phi: must be inside (-sim.max_angle, sim.max_angle)"),
    ({"dist.roll.observer_frequency": 0.0}, "dist.roll.observer_frequency: must be > 0"),
    ({"vehicle.mass": math.inf}, "vehicle.mass: must be > 0"),
])
def test_bad_values_name_the_parameter_and_rule(overrides, fragment):
    with pytest.raises(ParameterError) as err:
        Scenario(overrides)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_bad_row_in_a_table_is_located():
    with pytest.raises(ParameterError, match=r"gain.roll.L: must be > 0 and finite; got -1 in sample 2"):
        make_table(4, {"gain.roll.L": [1.0, 2.0, -1.0, 3.0]})


@pytest.mark.parametrize("text, fragment", [
    ("gain.rol.L=2", "did you mean gain.roll.L"),
    ("vehicle.mas=1", "did you mean vehicle.mass"),
    ("nonsense=1", "unknown parameter"),
    ("gain.roll.L=abc", "gain.roll.L: cannot read 'abc' as a number"),
    ("gain.roll.L", "expected NAME=VALUE"),
    ("control.switching=bang", "cannot read 'bang' as one of sign (0), sat (1), tanh (2)"),
    ("gain.roll.L=nan", "NaN is not a value"),
])
def test_unparseable_assignments(text, fragment):
    with pytest.raises(ParameterError) as err:
        Scenario.from_assignments([text])
    assert fragment in str(err.value)
