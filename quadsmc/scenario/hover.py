"""Can the vehicle hover? The rotor speed that holds its weight and the
thrust-to-weight ratio its rotor limit allows, checked before a run so that a
scenario which can only fall is said to be one (SPEC §2: U1 = k Σ Ω_i²)."""
from __future__ import annotations

import math
import warnings

import numpy as np

from quadsmc.scenario.specs import column

__all__ = ["HoverWarning", "hover_speed", "thrust_weight", "hover_problem", "warn_hover"]


class HoverWarning(UserWarning):
    """A scenario whose rotors cannot hold the vehicle's weight."""


def hover_speed(table: np.ndarray) -> np.ndarray:
    """Ω_h = √(m g / (4 k)) [rad/s] per row: the speed of each of the four
    rotors that holds the weight."""
    t = np.atleast_2d(table)
    m, g = t[:, column("vehicle.mass")], t[:, column("vehicle.gravity")]
    k = t[:, column("vehicle.thrust_coeff")]
    return np.sqrt(m * g / (4.0 * k))


def thrust_weight(table: np.ndarray) -> np.ndarray:
    """4 k Ω_max² / (m g) per row: the most thrust the rotor limit
    ``rotor.omega_max`` allows over the weight (inf without a limit)."""
    t = np.atleast_2d(table)
    m, g = t[:, column("vehicle.mass")], t[:, column("vehicle.gravity")]
    k, w = t[:, column("vehicle.thrust_coeff")], t[:, column("rotor.omega_max")]
    with np.errstate(over="ignore", invalid="ignore"):
        return np.where(np.isinf(w), np.inf, 4.0 * k * w * w / (m * g))


def hover_problem(table: np.ndarray) -> str | None:
    """One sentence when some row cannot hover (4 k Ω_max² < m g), else None."""
    t = np.atleast_2d(table)
    tw = thrust_weight(t)
    bad = np.flatnonzero(tw < 1.0)
    if not bad.size:
        return None
    i = int(bad[0])
    m, g = t[i, column("vehicle.mass")], t[i, column("vehicle.gravity")]
    k, w = t[i, column("vehicle.thrust_coeff")], t[i, column("rotor.omega_max")]
    which = "" if len(t) == 1 else (f"{bad.size} of {len(t)} samples (the first, sample {i}: ")
    close = "" if len(t) == 1 else ")"
    return (f"{which}rotor.omega_max = {w:g} rad/s gives at most 4·k·Ω_max² = "
            f"{4 * k * w * w:.3g} N of thrust, less than the weight m·g = {m * g:.3g} N "
            f"(vehicle.mass = {m:g} kg): thrust-to-weight {tw[i]:.2f} < 1, so the vehicle "
            f"cannot hover and will fall; hovering needs Ω = {math.sqrt(m * g / (4 * k)):.0f} rad/s"
            f"{close}. It runs anyway (a study of saturation may want it)")


def warn_hover(table: np.ndarray, stacklevel: int = 3) -> None:
    """Warn (:class:`HoverWarning`) when some row of ``table`` cannot hover."""
    why = hover_problem(table)
    if why:
        warnings.warn(why, HoverWarning, stacklevel=stacklevel)
