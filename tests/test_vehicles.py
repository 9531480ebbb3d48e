"""Vehicle presets, the headroom they leave, and the refusals of scenarios
that cannot fly (SPEC §14, §15).

Hand numbers: hover Ω = √(m g / (4 k)), throttle Ω_hover/Ω_max, thrust-to-
weight 4 k Ω_max² / (m g); the paper's hover speed ≈ 620.6 rad/s (SPEC §1).
"""
import math

import numpy as np
import pytest
from conftest import one_line_refusal
from typer.testing import CliRunner

from quadsmc import ParameterError
from quadsmc.cli import app
from quadsmc.core import layout as L
from quadsmc.scenario import vehicles
from quadsmc.scenario.params import make_table
from quadsmc.scenario.specs import column, parse_value

runner = CliRunner()


def _get(table, name):
    return table[:, column(name)]


def test_each_preset_sets_its_columns_together():
    t = make_table(3, {"vehicle.preset": [0, 1, 2]})
    for i, name in enumerate(vehicles.PRESET_NAMES):
        for col in vehicles.PRESET_COLUMNS:
            assert _get(t, col)[i] == vehicles.PRESETS[name][col], (name, col)
    assert _get(t, "vehicle.mass").tolist() == [0.468, 0.027, 0.68]
    assert _get(t, "rotor.omega_max").tolist() == [math.inf, 2618.0, 838.0]


def test_a_set_value_overrides_the_preset():
    t = make_table(2, {"vehicle.preset": "hummingbird", "vehicle.mass": [0.75, 0.468]})
    assert _get(t, "vehicle.mass").tolist() == [0.75, 0.468]    # set, even to the paper's value
    assert (_get(t, "vehicle.ixx") == 0.007).all()              # the rest from the preset
    assert (_get(t, "rotor.time_constant") == 0.0125).all()
    # the Crazyflie's rotors cannot lift the paper's vehicle: refused, naming why
    with pytest.raises(ParameterError, match="rotor.omega_max: cannot hover"):
        make_table(1, {"vehicle.preset": "crazyflie2", "vehicle.mass": 0.468})


def test_preset_values_from_their_sources():
    cf, hb = vehicles.PRESETS["crazyflie2"], vehicles.PRESETS["hummingbird"]
    assert cf["vehicle.drag_coeff"] == pytest.approx(5.964552e-3 * 1.28192e-8, rel=1e-15)
    assert hb["vehicle.drag_coeff"] == pytest.approx(0.016 * 8.54858e-6, rel=1e-15)
    # drag linearised at hover: k_d · 4 Ω_hover
    w_cf = math.sqrt(0.027 * 9.81 / (4 * 1.28192e-8))
    assert cf["vehicle.drag_x"] == pytest.approx(10.2506e-7 * 4 * w_cf, rel=1e-14)
    assert hb["vehicle.rotor_inertia"] == pytest.approx(0.009 * 0.2 ** 2 / 12, rel=1e-14)


def test_headroom_figures():
    t = make_table(3, {"vehicle.preset": [0, 1, 2]})
    m, k, wmax = _get(t, "vehicle.mass"), _get(t, "vehicle.thrust_coeff"), _get(t, "rotor.omega_max")
    hover = vehicles.hover_speed(m, 9.81, k)
    assert hover[0] == pytest.approx(620.6, abs=0.05)            # SPEC §1
    assert np.allclose(k * 4 * hover ** 2, m * 9.81, rtol=1e-14)
    throttle = vehicles.hover_throttle(m, 9.81, k, wmax)
    assert throttle[0] == 0.0 and throttle[1] == pytest.approx(2272.77 / 2618, rel=1e-5)
    tw = vehicles.thrust_to_weight(m, 9.81, k, wmax)
    assert tw[0] == math.inf
    assert np.allclose(tw[1:], 1.0 / throttle[1:] ** 2, rtol=1e-14)   # T/W = 1/throttle²
    f, tilt = vehicles.holding_thrust(0.468, 9.81, 0.25, 0.25, 0.25, 3.0, 4.0, 0.0)
    assert f == pytest.approx(math.hypot(0.25 * 5.0, 0.468 * 9.81), rel=1e-14)
    assert tilt == pytest.approx(math.atan2(1.25, 0.468 * 9.81), rel=1e-14)


@pytest.mark.parametrize("over, fragment", [
    ({"rotor.omega_max": 600.0}, "rotor.omega_max: cannot hover: full thrust"),
    ({"vehicle.preset": "hummingbird", "plant.mass_scale": 3.7}, "cannot hover"),
    ({"plant.drag": "on", "wind.speed": 20.0, "rotor.omega_max": 700.0},
     "wind.speed: the vehicle cannot hold against this wind: holding still takes"),
    ({"plant.drag": "on", "wind.speed": 10.0, "sim.max_angle": 0.3}, "takes a tilt of"),
    ({"plant.drag": "on", "wind.gust.amplitude": 2.0, "wind.gust.start": 15.0,
      "wind.gust.duration": 6.0}, "wind.gust.duration: must end within the run"),
    ({"plant.drag": "on", "wind.gust.amplitude": 2.0, "wind.gust.length": 50.0},
     "wind.gust.length: needs wind.airspeed > 0"),
    ({"plant.drag": "on", "wind.sigma_u": -1.0}, "wind.sigma_u: must be >= 0"),
    ({"plant.drag": "on", "wind.w20": -3.0}, "wind.w20: must be >= 0"),
    ({"plant.drag": "on", "wind.length_v": -5.0}, "wind.length_v: must be > 0"),
    ({"plant.drag": "on", "wind.length_w": 0.0}, "wind.length_w: must be > 0"),
    ({"wind.speed": 3.0}, "plant.drag: must be on for a wind to act"),
    ({"plant.drag": "on", "wind.w20": 7.7}, "wind.airspeed: must be > 0 while turbulence is on"),
    ({"plant.drag": "on", "wind.w20": 7.7, "wind.speed": 3.0, "ref.alt": 500.0, "init.z": 500.0},
     "wind.altitude: must be within 3.048 .. 304.8 m"),
    ({"vehicle.preset": 5}, "vehicle.preset: unknown preset 5; one of paper, crazyflie2, hummingbird"),
])
def test_scenarios_that_cannot_fly_are_refused_in_one_line(over, fragment):
    with pytest.raises(ParameterError) as e:
        make_table(1, over)
    assert fragment in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_wind_within_reach_runs():
    """The same wind as the refusal above, against full rotors: held."""
    make_table(1, {"plant.drag": "on", "wind.speed": 14.0, "rotor.omega_max": 700.0})


def test_an_unknown_preset_names_the_allowed_ones(tmp_path):
    with pytest.raises(ParameterError, match="paper.*crazyflie2.*hummingbird"):
        parse_value("vehicle.preset", "bebop")
    r = runner.invoke(app, ["simulate", "--set", "vehicle.preset=bebop", "--out", str(tmp_path / "o")])
    one_line_refusal(r, "vehicle.preset")
    assert "hummingbird" in r.stderr and not (tmp_path / "o").exists()


def test_simulate_says_the_headroom(tmp_path):
    import json
    r = runner.invoke(app, ["simulate", "--set", "sim.horizon=0.05", "--set", "vehicle.preset=hummingbird",
                            "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    w = math.sqrt(0.68 * 9.81 / (4 * 8.54858e-6))
    assert (f"vehicle hummingbird: hover at {w:.1f} rad/s per rotor; hover throttle "
            f"{w / 838:.3f} of rotor.omega_max, thrust-to-weight {(838 / w) ** 2:.3g}") in r.output
    r = runner.invoke(app, ["simulate", "--set", "sim.horizon=0.05", "--json", "--out", str(tmp_path / "b")])
    fig = json.loads(r.stdout)["headroom"]
    assert fig["preset"] == "paper" and fig["thrust_to_weight"] is None     # unbounded rotors
    assert fig["hover_speed"] == pytest.approx(620.61, abs=0.01)


def test_a_sweep_records_each_samples_headroom():
    from quadsmc.study.sweep import result_frame
    t = make_table(3, {"vehicle.preset": [0, 1, 2], "plant.mass_scale": [1.0, 1.0, 1.2]})
    df = result_frame(None, 0, t, np.zeros((3, L.N_METRICS)))
    assert df["thrust_to_weight"].iloc[0] == math.inf and df["hover_throttle"].iloc[0] == 0.0
    w = math.sqrt(1.2 * 0.68 * 9.81 / (4 * 8.54858e-6))       # the plant's mass
    assert df["hover_throttle"].iloc[2] == pytest.approx(w / 838, rel=1e-14)
    assert df["thrust_to_weight"].iloc[1] == pytest.approx(1.32686711, rel=1e-8)
