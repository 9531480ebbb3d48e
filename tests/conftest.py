"""Shared fixtures. The kernel is compiled (or loaded from numba's cache) once
per session by the first test that runs it; nothing here re-jits per test."""
import numpy as np
import pytest

from quadsmc.core import layout as L


@pytest.fixture(scope="session")
def paper_run():
    """The paper scenario, traced at every step (one 20 s run for the session)."""
    from quadsmc import simulate
    return simulate(every=1)


def trace_col(name):
    return L.TRACE_NAMES.index(name)


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(20181031)
