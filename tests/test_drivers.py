"""Every parameter is honoured, and both drivers agree on it bit for bit.

The registry below holds, for every entry of ``quadsmc.scenario.params.SPECS``, a valid
value away from its default (and the context it needs to matter: a PID gain
needs ``control.kind = pid``). A parameter added to SPECS without an entry here
fails :func:`test_every_parameter_has_an_entry` (python-control's
``kwargs_test.py`` idea); one that some driver ignores fails
:func:`test_moving_each_parameter_changes_the_run`; one on which the drivers
disagree fails :func:`test_trace_and_blocked_drivers_agree_bit_for_bit`.
"""
import numpy as np
import pytest

import quadsmc.scenario.specs as specs
from quadsmc import ParameterError, make_table, run_table
from quadsmc.core import layout as L

#: a state away from hover with every channel moving, so that every term of
#: the right-hand side and of the law is exercised within the short horizon
BUSY = {
    "sim.horizon": 0.3,
    "init.phi": 0.05, "init.phi_dot": 0.3, "init.theta": -0.04, "init.theta_dot": 0.4,
    "init.psi": 0.1, "init.psi_dot": 0.25, "init.z": 13.0, "init.z_dot": -0.5,
    "init.x": 0.3, "init.x_dot": 0.1, "init.y": -0.2, "init.y_dot": 0.05,
    "dist.*.phase": 0.7,
}

#: a mean wind for turbulence to ride on; a gust inside BUSY's 0.3 s
_WIND = {"plant.drag": "on", "wind.speed": 5.0}
_GUST = {"plant.drag": "on", "wind.gust.start": 0.05, "wind.gust.duration": 0.2}

#: name -> (moved value, context). Context keys are set in both rows.
GLOBAL = {
    "sim.dt": (5e-4, {}),
    "sim.horizon": (0.2, {}),
    "sim.max_angle": (0.06, {}),
    "sim.max_alt_error": (1.0, {}),
    "vehicle.gravity": (9.7, {}),
    "vehicle.mass": (0.5, {}),
    "vehicle.arm_length": (0.2, {}),
    "vehicle.thrust_coeff": (3.1e-6, {}),
    "vehicle.drag_coeff": (1.2e-7, {}),
    "vehicle.rotor_inertia": (4e-4, {}),
    "vehicle.ixx": (5e-3, {}),
    "vehicle.iyy": (5e-3, {}),
    "vehicle.izz": (9e-3, {}),
    "vehicle.drag_x": (0.5, {"plant.drag": "on"}),
    "vehicle.drag_y": (0.5, {"plant.drag": "on"}),
    "vehicle.drag_z": (0.5, {"plant.drag": "on"}),
    "rotor.omega_min": (600.0, {}),
    "rotor.omega_max": (622.0, {}),
    "control.switching": ("sat", {}),
    "control.derivative": ("model", {}),
    "init.phi": (0.02, {}), "init.phi_dot": (0.1, {}), "init.theta": (0.01, {}),
    "init.theta_dot": (0.1, {}), "init.psi": (0.3, {}), "init.psi_dot": (0.0, {}),
    "init.z": (12.0, {}), "init.z_dot": (0.1, {}), "init.x": (1.0, {}),
    "init.x_dot": (0.5, {}), "init.y": (1.0, {}), "init.y_dot": (0.5, {}),
    "control.kind": ("pid", {}),
    "control.every": (3, {}),
    "control.delay": ("on", {}),
    "rotor.time_constant": (0.02, {}),
    "plant.drag": ("on", {}),
    "plant.mass_scale": (1.1, {}),
    "plant.ixx_scale": (0.9, {}),
    "plant.iyy_scale": (1.1, {}),
    "plant.izz_scale": (0.9, {}),
    "plant.thrust_scale": (1.05, {}),
    "plant.torque_scale": (0.9, {}),
    "noise.seed": (7, {"noise.angle_std": 1e-4}),
    "noise.angle_std": (1e-4, {}),
    "noise.rate_std": (1e-3, {}),
    "noise.alt_std": (1e-3, {}),
    "noise.vz_std": (1e-3, {}),
    "metric.thrust_weight_limit": (0.5, {}),
    "control.position": ("on", {"ref.x": 0.5}),
    "control.position_kp": (2.0, {"control.position": "on", "ref.x": 0.5}),
    "control.position_kd": (3.0, {"control.position": "on", "ref.x": 0.5}),
    "control.max_tilt": (0.01, {"control.position": "on", "ref.x": 0.5}),
    "control.filter_bandwidth": (12.0, {"control.position": "on", "ref.x": 0.5}),
    "ref.x": (0.5, {"control.position": "on"}),
    "ref.y": (0.5, {"control.position": "on"}),
    "ref.path": ("figure8", {"control.position": "on", "ref.path.period": 1.0}),
    "ref.path.radius": (2.0, {"control.position": "on", "ref.path": "circle", "ref.path.period": 1.0}),
    "ref.path.period": (1.5, {"control.position": "on", "ref.path": "waypoints"}),
    "ref.path.climb_rate": (0.5, {"control.position": "on", "ref.path": "helix"}),
    # vehicle presets and wind (SPEC §14, §15)
    "vehicle.preset": ("hummingbird", {}),
    "wind.speed": (3.0, {"plant.drag": "on"}),
    "wind.direction": (1.0, {"plant.drag": "on", "wind.speed": 3.0}),
    "wind.vertical": (-1.0, {"plant.drag": "on"}),
    "wind.w20": (15.0, {**_WIND}),
    "wind.altitude": (30.0, {**_WIND, "wind.w20": 15.0}),
    "wind.sigma_u": (2.0, {**_WIND}),
    "wind.sigma_v": (2.0, {**_WIND}),
    "wind.sigma_w": (2.0, {**_WIND}),
    "wind.length_u": (2.0, {**_WIND, "wind.sigma_u": 2.0}),
    "wind.length_v": (2.0, {**_WIND, "wind.sigma_v": 2.0}),
    "wind.length_w": (2.0, {**_WIND, "wind.sigma_w": 2.0}),
    "wind.airspeed": (20.0, {**_WIND, "wind.w20": 15.0}),
    "wind.gust.amplitude": (3.0, {**_GUST}),
    "wind.gust.direction": (1.0, {**_GUST, "wind.gust.amplitude": 3.0}),
    "wind.gust.vertical": (2.0, {**_GUST}),
    "wind.gust.start": (0.08, {**_GUST, "wind.gust.amplitude": 3.0}),
    "wind.gust.duration": (0.15, {**_GUST, "wind.gust.amplitude": 3.0}),
    "wind.gust.length": (1.0, {"plant.drag": "on", "wind.gust.start": 0.05, "wind.gust.length": 2.0,
                               "wind.gust.amplitude": 3.0, "wind.airspeed": 10.0}),
}
CHANNEL = {
    "dist.{ch}.amplitude": (0.9, {}),
    "dist.{ch}.frequency": (2.0, {}),
    "dist.{ch}.phase": (0.2, {}),
    "dist.{ch}.observer_frequency": (1.4, {}),
    "dist.{ch}.matched_amplitude": (0.3, {}),
    "dist.{ch}.matched_frequency": (2.0, {"dist.{ch}.matched_amplitude": 0.3}),
    "dist.{ch}.matched_phase": (0.5, {"dist.{ch}.matched_amplitude": 0.3}),
    "gain.{ch}.beta": (2.5, {}),
    "gain.{ch}.p": (9, {"gain.{ch}.p": 7, "gain.{ch}.q": 5}),
    "gain.{ch}.q": (7, {"gain.{ch}.p": 9, "gain.{ch}.q": 5}),
    "gain.{ch}.L": (3.0, {}),
    "gain.{ch}.observer_pole": (6.0, {}),
    "gain.{ch}.k1": (12.0, {}),
    "gain.{ch}.k2": (20.0, {}),
    "gain.{ch}.lambda0": (7.0, {}),
    "gain.{ch}.lambda1": (9.0, {}),
    "gain.{ch}.boundary_layer": (0.1, {"control.switching": "tanh"}),
    "ref.{ch}": (0.05, {}),
    "metric.{ch}.band": (5.0, {}),
    "dist.{ch}.amplitude2": (0.3, {}),
    "dist.{ch}.frequency2": (4.0, {"dist.{ch}.amplitude2": 0.3}),
    "dist.{ch}.phase2": (1.0, {"dist.{ch}.amplitude2": 0.3}),
    "dist.{ch}.step": (0.3, {"dist.{ch}.step_time": 0.1}),
    "dist.{ch}.step_time": (0.15, {"dist.{ch}.step": 0.3}),
    "dist.{ch}.noise_std": (0.2, {}),
    "dist.{ch}.noise_bandwidth": (8.0, {"dist.{ch}.noise_std": 0.2}),
    "gain.{ch}.lsmc_c": (3.0, {"control.kind": "linear_smc"}),
    "gain.{ch}.pid_kp": (30.0, {"control.kind": "pid"}),
    "gain.{ch}.pid_ki": (20.0, {"control.kind": "pid"}),
    "gain.{ch}.pid_kd": (8.0, {"control.kind": "pid"}),
    "gain.{ch}.pid_imax": (1e-4, {"control.kind": "pid"}),
    "ref.{ch}.kind": ("sine", {"ref.{ch}.amplitude": 0.02}),
    "ref.{ch}.amplitude": (0.02, {"ref.{ch}.kind": "quintic", "ref.{ch}.duration": 0.2}),
    "ref.{ch}.rate": (0.1, {"ref.{ch}.kind": "ramp"}),
    "ref.{ch}.frequency": (3.0, {"ref.{ch}.kind": "sine", "ref.{ch}.amplitude": 0.02}),
    "ref.{ch}.start": (0.1, {"ref.{ch}.kind": "step", "ref.{ch}.amplitude": 0.02}),
    "ref.{ch}.duration": (0.2, {"ref.{ch}.kind": "quintic", "ref.{ch}.amplitude": 0.02}),
}


def registry():
    out = dict(GLOBAL)
    for ch in L.CHANNELS:
        for tmpl, (value, ctx) in CHANNEL.items():
            moved = value
            if tmpl == "ref.{ch}" and ch == "alt":
                moved = 11.0
            if tmpl == "gain.{ch}.boundary_layer" and ch == "alt":
                moved = 20.0    # the altitude's s (metres) saturates tanh(s/0.1)
            out[tmpl.format(ch=ch)] = (moved, {k.format(ch=ch): v for k, v in ctx.items()})
    return out


REGISTRY = registry()
NAMES = sorted(REGISTRY)


def test_every_parameter_has_an_entry():
    assert set(REGISTRY) == set(specs.SPECS), (
        "parameters without a registry entry: "
        f"{sorted(set(specs.SPECS) - set(REGISTRY))}; unknown entries: "
        f"{sorted(set(REGISTRY) - set(specs.SPECS))}")


def _rows():
    """(context row, moved row) for every registry entry, as one table."""
    rows = []
    for name in NAMES:
        value, ctx = REGISTRY[name]
        base = {**BUSY, **ctx}
        rows.append(make_table(1, base)[0])
        rows.append(make_table(1, {**base, name: value})[0])
    return np.array(rows)


@pytest.fixture(scope="module")
def both_drivers():
    table = _rows()
    blocked = run_table(table).metrics
    traced = run_table(table, trace_rows=range(table.shape[0]))
    return table, blocked, traced


def test_trace_and_blocked_drivers_agree_bit_for_bit(both_drivers):
    _, blocked, traced = both_drivers
    bad = [NAMES[i // 2] for i in range(blocked.shape[0])
           if not np.array_equal(blocked[i], traced.metrics[i], equal_nan=True)]
    assert not bad, f"the drivers disagree on rows moving {bad}"


def test_moving_each_parameter_changes_the_run(both_drivers):
    _, blocked, traced = both_drivers
    same = []
    for k, name in enumerate(NAMES):
        a, b = 2 * k, 2 * k + 1
        ta, tb = traced.traces[a], traced.traces[b]
        trace_same = ta.shape == tb.shape and np.array_equal(ta, tb, equal_nan=True)
        if trace_same and np.array_equal(blocked[a], blocked[b], equal_nan=True):
            same.append(name)
    assert not same, f"moving these parameters changed nothing: {same}"


def test_a_parameter_no_driver_honours_is_refused(monkeypatch):
    name = "gain.roll.L"
    spec = specs.SPECS[name]
    from dataclasses import replace
    monkeypatch.setitem(specs.SPECS, name, replace(spec, drivers=("trace",)))
    monkeypatch.setitem(specs._UNHONOURED, "blocked", (specs.column(name),))
    table = make_table(3, {"sim.horizon": 0.01, name: [2.0, 2.0, 3.0]})
    with pytest.raises(ParameterError, match=r"gain\.roll\.L.*not honoured by the blocked driver.*sample 2"):
        run_table(table)
    # rows at its default run; the trace driver, which honours it, runs the moved one
    assert run_table(table[:2]).metrics.shape == (2, L.N_METRICS)
    assert run_table(table[2:], trace_rows=[0]).traces[0].shape[0] == 11
