"""The low-altitude turbulence forms of MIL-F-8785C §3.7 (SPEC.md §14):
intensities and scale lengths from the height above ground and the wind at
20 ft. Plain arithmetic on floats or NumPy arrays alike, with no numba, so
that the parameter tables can fill their derived columns without loading the
kernels; :mod:`.wind` advances the turbulence they describe.
"""

#: a foot in metres: the handbook's low-altitude forms are in feet
FOOT = 0.3048
#: the low-altitude forms hold from 10 ft to 1000 ft above ground [m]
LOW_ALT_MIN = 10.0 * FOOT
LOW_ALT_MAX = 1000.0 * FOOT


def low_altitude(h, w20):
    """(σ_u, σ_v, σ_w, L_u, L_v, L_w) at height ``h`` [m] above ground in a
    wind of ``w20`` [m/s] at 20 ft: L_w = h, L_u = L_v = h/(0.177 + 0.000823 h)^1.2,
    σ_w = 0.1 W20, σ_u = σ_v = σ_w/(0.177 + 0.000823 h)^0.4 (h in feet in the
    formulas; the lengths come back in metres, the intensities in w20's unit)."""
    hf = h / FOOT
    base = 0.177 + 0.000823 * hf
    sw = 0.1 * w20
    su = sw / base ** 0.4
    lu = hf / base ** 1.2 * FOOT
    return su, su, sw, lu, lu, h
