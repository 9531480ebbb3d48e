"""The built-in studies behind ``quadsweep amplitude`` and ``quadsweep gains``.

``sweeps/amplitude.toml`` and ``sweeps/gains.toml`` spell the same
definitions as files a user can copy (a test keeps them equal).
"""
from __future__ import annotations

from collections.abc import Mapping

from quadsmc.core import layout as L
from quadsmc.study.definition import SweepDef
from quadsmc.study.sampling import Grid, LogUniform, Uniform

#: Default upper bound of the amplitude study [rad/s for the angles, m/s for
#: altitude]. One channel alone holds up to about 13 (angles: beyond it the
#: Levant differentiator with λ1 = 8 stops tracking d̂'s curvature) or 9.5
#: (altitude: the thrust cannot go below zero). Drawn together, the body rates
#: that cancel the rate disturbances (ẋ1 = x2 + d, so x2 → −d) couple the axes
#: through the gyroscopic terms and clip the rotors from about 6 on; at 10
#: about half of the samples hold, so the default study shows both sides.
AMPLITUDE_MAX = 10.0

#: Ranges of the tuning study, each gain tied across the four channels.
GAIN_RANGES = {
    "gain.*.beta": LogUniform(0.5, 8.0),
    "gain.*.L": LogUniform(0.3, 10.0),
    "gain.*.observer_pole": LogUniform(1.0, 20.0),
    "gain.*.lambda0": Uniform(2.0, 15.0),
    "gain.*.lambda1": Uniform(2.0, 30.0),
    "gain.*.boundary_layer": LogUniform(0.005, 0.5),
}


def amplitude(n: int = 5000, seed: int = 0, amax: float = AMPLITUDE_MAX,
              base: Mapping[str, float] | None = None, law: str = "") -> SweepDef:
    """Disturbance amplitudes of the four channels, independent, uniform on
    [0, amax]; under ``law`` (quadsmc.laws) if given."""
    return SweepDef(
        name="amplitude", n=n, seed=seed, base=dict(base or {}),
        vary=tuple((f"dist.{ch}.amplitude", Uniform(0.0, amax)) for ch in L.CHANNELS),
        description="disturbance amplitude of each channel, uniform on [0, max], paper scenario otherwise",
        law=law)


def gains(n: int = 2000, seed: int = 0, base: Mapping[str, float] | None = None) -> SweepDef:
    """Controller gains (β, L, observer pole, λ0, λ1, boundary layer), tied across channels."""
    return SweepDef(
        name="gains", n=n, seed=seed, base=dict(base or {}), vary=tuple(GAIN_RANGES.items()),
        description="controller gains sampled in documented ranges, the same value on every channel")


#: Default amplitude bound of the comparison: the DO-based law holds over most
#: of [0, 6] (tied amplitudes), the others fail well inside it.
COMPARE_MAX = 6.0


def compare(n: int = 500, seed: int = 0, amax: float = COMPARE_MAX,
            controllers: tuple[str, ...] = L.CONTROLLERS,
            base: Mapping[str, float] | None = None) -> SweepDef:
    """The same n sampled scenarios under each controller: one amplitude for
    all four channels, uniform on [0, amax], crossed with a grid over
    ``control.kind`` (common random numbers: sample i of every controller sees
    the same disturbance). A controller is a built-in law's label or any law
    of quadsmc.laws (a name, ``PATH.py:NAME``, ``MODULE:NAME``)."""
    user = tuple(dict.fromkeys(c for c in controllers if c not in L.CONTROLLERS))
    kinds = tuple(float(L.CONTROLLERS.index(c)) if c in L.CONTROLLERS
                  else float(len(L.CONTROLLERS) + user.index(c)) for c in controllers)
    return SweepDef(
        name="compare", n=n, seed=seed, base=dict(base or {}),
        vary=(("control.kind", Grid(kinds)), ("dist.*.amplitude", Uniform(0.0, amax))),
        description="the same disturbance amplitudes (tied across channels) under each controller",
        kind_laws=user)
