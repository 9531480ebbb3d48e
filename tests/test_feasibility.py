"""The actuator-demand metrics (SPEC §7): the largest commanded rotor speed,
the largest applied thrust-to-weight and the `feasible` flag, held to the
independent NumPy reference's applied inputs, inverted through the rotor map
of SPEC §1 (a plain linear solve, not the kernel's allocation)."""
import numpy as np
import pytest

from quadsmc import make_table, run_table
from quadsmc import oracle as reference
from quadsmc.core import layout as L

M, G, K, B = 0.468, 9.81, 2.980e-6, 1.140e-7
#: SPEC §1: U = A w, w the squared rotor speeds
A = np.array([[K, K, K, K], [0, -K, 0, K], [-K, 0, K, 0], [-B, B, -B, B]])

SCENARIOS = {
    "paper, busy start": {"init.phi": 0.2, "init.z_dot": -1.0, "sim.horizon": 0.5},
    "large altitude disturbance": {"dist.alt.amplitude": 8.0, "init.z": 5.0, "sim.horizon": 0.5},
    "rotor ceiling": {"rotor.omega_max": 650.0, "init.z": 9.0, "sim.horizon": 0.5},
}


def _rows(table):
    return [dict(zip(L.METRIC_NAMES, row)) for row in run_table(table).metrics]


def _metrics(over):
    return _rows(make_table(1, over))[0]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_demand_matches_the_reference_inputs(name):
    over = SCENARIOS[name]
    m = _metrics(over)
    ref = reference.simulate(make_table(1, over))
    U = ref["U"][0]                     # applied U1..U4 of each step, (R, 4)
    w = np.linalg.solve(A, U.T).T       # squared speeds of the command in force
    np.testing.assert_allclose(m["max_rotor_speed"], np.sqrt(w.max()), rtol=1e-9)
    np.testing.assert_allclose(m["max_thrust_weight"], U[:, 0].max() / (M * G), rtol=1e-12)
    assert m["feasible"] == float(m["max_thrust_weight"] <= 4.0)


def test_rotor_ceiling_bounds_the_demand():
    m = _metrics(SCENARIOS["rotor ceiling"])
    assert m["sat_fraction"] > 0          # the ceiling was reached ...
    assert m["max_rotor_speed"] <= 650.0 * (1 + 1e-12)   # ... and never exceeded
    np.testing.assert_allclose(m["max_rotor_speed"], 650.0, rtol=1e-12)


def test_hover_needs_its_weight():
    """At hover without disturbance U1 = m g at every step: T/W = 1 and every
    rotor turns at sqrt(m g / 4k) (closed form)."""
    m = _metrics({f"dist.{ch}.amplitude": 0.0 for ch in L.CHANNELS}
                 | {"init.z": 10.0, "sim.horizon": 0.2})
    np.testing.assert_allclose(m["max_thrust_weight"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(m["max_rotor_speed"], np.sqrt(M * G / (4 * K)), rtol=1e-9)
    assert m["feasible"] == 1.0


def test_limit_decides_feasible():
    over = {"dist.alt.amplitude": 8.0, "init.z": 5.0, "sim.horizon": 0.5}
    tw = _metrics(over)["max_thrust_weight"]
    assert tw > 1.0
    table = make_table(2, over | {"metric.thrust_weight_limit": [tw * 0.999, tw]})
    below, above = (m["feasible"] for m in _rows(table))
    assert (below, above) == (0.0, 1.0)
