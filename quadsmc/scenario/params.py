"""Parameter tables: one float64 row per scenario, validated and resolved.

The names, defaults, units and rules of the columns are
:mod:`quadsmc.scenario.specs`.

Every scalar of a scenario has a stable dotted name (``dist.roll.amplitude``,
``gain.alt.L``, ``vehicle.mass``, ...) and a column in the parameter table; the
column order is fixed by :mod:`quadsmc.core.layout`. A scenario is one float64
row, N scenarios an ``(N, P)`` array; modes (switching law, derivative source)
are numbers in the row, so one compiled kernel serves every configuration.

Three columns are *derived* unless set: ``dist.<ch>.observer_frequency`` (the
observer's assumed frequency) follows ``dist.<ch>.frequency``; ``gain.<ch>.k1``
and ``gain.<ch>.k2`` follow from a double observer pole at
``-gain.<ch>.observer_pole`` (SPEC.md §3: k1 = 2λo, k2 = (λo² − ω²)/ω). They are
NaN in the raw table and filled, row by row, by :func:`resolve`.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from quadsmc.core import atmosphere as A
from quadsmc.core import layout as L
from quadsmc.errors import ParameterError
from quadsmc.scenario import vehicles
from quadsmc.scenario.specs import (
    _UNHONOURED,
    DRIVERS,
    MODE,
    N_PARAMS,
    NATURAL,
    NONNEG,
    ODD,
    PARAM_NAMES,
    POS,
    POS_INF,
    POSINT,
    REAL,
    SPECS,
    column,
    expand_name,
    format_value,
    parse_assignments,
    parse_value,
)

__all__ = [
    "default_row", "resolve", "validate_table", "make_table", "Scenario", "check_driver",
]

#: columns that vehicle.preset fills unless they are set (NaN in a raw row)
_PRESET_COLS = np.array([PARAM_NAMES.index(c) for c in vehicles.PRESET_COLUMNS])
_PRESET_TABLE = vehicles.preset_table()


def default_row() -> np.ndarray:
    """The paper scenario as one raw row (derived columns NaN, and the
    columns the vehicle preset fills)."""
    row = np.array([SPECS[n].default for n in PARAM_NAMES], dtype=np.float64)
    row[_PRESET_COLS] = np.nan
    return row


def _resolve_vehicle(table: np.ndarray) -> None:
    """The columns of vehicle.preset's vehicle that the row leaves unset."""
    code = table[:, column("vehicle.preset")]
    ok = (code >= 0) & (code < len(vehicles.PRESET_NAMES)) & (np.mod(code, 1.0) == 0)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise ParameterError("vehicle.preset", f"unknown preset {format_value(SPECS['vehicle.preset'], code[i])}"
                                               f"; one of {', '.join(vehicles.PRESET_NAMES)}")
    values = _PRESET_TABLE[code.astype(np.int64)]
    sub = table[:, _PRESET_COLS]
    np.copyto(sub, values, where=np.isnan(sub))
    table[:, _PRESET_COLS] = sub


def _resolve_wind(table: np.ndarray) -> None:
    """The wind's derived columns (SPEC §14): the altitude from ref.alt, the
    Dryden intensities and scales from the low-altitude forms (at the
    altitude clipped to their range; outside it turbulence is refused), V
    from the mean wind, the gust's duration from its length."""
    def col(name):
        return table[:, column(name)]

    def fill(name, values):
        c = col(name)
        np.copyto(c, values, where=np.isnan(c))

    fill("wind.altitude", col("ref.alt"))
    h = np.clip(col("wind.altitude"), A.LOW_ALT_MIN, A.LOW_ALT_MAX)
    su, sv, sw, lu, lv, lw = A.low_altitude(h, col("wind.w20"))
    for name, values in (("sigma_u", su), ("sigma_v", sv), ("sigma_w", sw),
                         ("length_u", lu), ("length_v", lv), ("length_w", lw)):
        fill("wind." + name, values)
    fill("wind.airspeed", col("wind.speed"))
    length, v = col("wind.gust.length"), col("wind.airspeed")
    with np.errstate(divide="ignore", invalid="ignore"):
        # a length with no airspeed is refused by _check_wind (1 s meanwhile)
        fill("wind.gust.duration", np.where((length > 0) & (v > 0), length / v, 1.0))


def resolve(table: np.ndarray) -> np.ndarray:
    """Fill the derived columns of ``table`` (N, P) in place, row by row."""
    _resolve_vehicle(table)
    _resolve_wind(table)
    for ch_i in range(L.N_CH):
        freq = table[:, L.ch_col(ch_i, L.F_FREQ)]
        ofreq = table[:, L.ch_col(ch_i, L.F_OBS_FREQ)]
        np.copyto(ofreq, freq, where=np.isnan(ofreq))
        pole = table[:, L.ch_col(ch_i, L.F_POLE)]
        k1 = table[:, L.ch_col(ch_i, L.F_K1)]
        k2 = table[:, L.ch_col(ch_i, L.F_K2)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.copyto(k1, 2.0 * pole, where=np.isnan(k1))
            np.copyto(k2, (pole * pole - ofreq * ofreq) / ofreq, where=np.isnan(k2))
    return table


def _fail(table_rows: int, name: str, bad: np.ndarray, values: np.ndarray, rule: str):
    idx = int(np.flatnonzero(bad)[0])
    where = f" in sample {idx}" if table_rows > 1 else ""
    raise ParameterError(name, f"must be {rule}; got {format_value(SPECS[name], values[idx])}{where}")


def _fail_derived(table: np.ndarray, name: str, bad: np.ndarray, values: np.ndarray) -> None:
    """A derived column (``= source``) that breaks its rule because it
    followed its source: refused under the source's name, which the user set."""
    spec = SPECS[name]
    source = spec.derived[2:] if spec.derived.startswith("= ") else ""
    if source not in SPECS:
        return
    same = bad & (values == table[:, column(source)])
    if same.any():
        idx = int(np.flatnonzero(same)[0])
        where = f" in sample {idx}" if table.shape[0] > 1 else ""
        got = format_value(SPECS[source], values[idx])
        raise ParameterError(source, f"must be {spec.rule} while {name} follows it (set {name} "
                                     f"to run it at {got}); got {got}{where}")


def _breaks_kind(spec, v: np.ndarray) -> np.ndarray:
    """Where the column ``v`` breaks the rule of its parameter's kind."""
    if spec.kind == POS_INF:
        return ~(v > 0)
    finite = np.isfinite(v)

    def whole():
        with np.errstate(invalid="ignore"):       # inf and NaN are refused as not finite
            return np.mod(v, 1.0) == 0
    ok = {REAL: lambda: finite,
          POS: lambda: finite & (v > 0),
          NONNEG: lambda: finite & (v >= 0),
          ODD: lambda: finite & (v > 0) & (np.mod(np.where(finite, v, 1.0), 2.0) == 1.0),
          POSINT: lambda: finite & (v >= 1) & whole(),
          NATURAL: lambda: finite & (v >= 0) & whole() & (v < 2.0 ** 53),
          MODE: lambda: finite & (v >= 0) & (v < len(spec.choices or ())) & whole(),
          }.get(spec.kind, lambda: finite & (v > 0) & (v <= math.pi / 2))     # ANGLE
    return ~ok()


def validate_table(table: np.ndarray, peak_warning: bool = True) -> None:
    """Check every rule on a resolved table; raise the first break found.
    Then warn of a wind whose peak the vehicle cannot hold against
    (:func:`wind_peak_warning`) unless ``peak_warning`` is off (a sweep
    checks its chunks and warns once for the whole study)."""
    if table.ndim != 2 or table.shape[1] != N_PARAMS:
        raise ValueError(f"parameter table must have shape (N, {N_PARAMS}); got {table.shape}")
    from quadsmc.limits import MAX_MAGNITUDE
    n = table.shape[0]
    for i, name in enumerate(PARAM_NAMES):
        spec = SPECS[name]
        v = table[:, i]
        bad = _breaks_kind(spec, v)
        if bad.any():
            _fail_derived(table, name, bad, v)
            _fail(n, name, bad, v, spec.rule)
        big = np.isfinite(v) & (np.abs(v) > MAX_MAGNITUDE)
        if big.any():
            _fail(n, name, big, v, f"at most {MAX_MAGNITUDE:g} in magnitude (the value budget)")
    # cross-parameter rules
    from quadsmc.limits import steps as checked_steps
    horizon = table[:, column("sim.horizon")]
    steps = checked_steps(table)          # finite, 1 .. budget.MAX_STEPS
    bad = np.abs(steps - np.round(steps)) > 1e-9 * np.maximum(1.0, steps)
    if bad.any():
        _fail(n, "sim.horizon", bad, horizon, "a whole number of sim.dt steps")
    every = table[:, column("control.every")]
    bad = every > np.rint(steps)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" in sample {i}" if n > 1 else ""
        raise ParameterError("control.every", f"must be at most sim.horizon / sim.dt = "
                                              f"{int(np.rint(steps[i]))} steps (the control would "
                                              f"never be updated); got {every[i]:g}{where}")
    wmin = table[:, column("rotor.omega_min")]
    wmax = table[:, column("rotor.omega_max")]
    if (wmin > wmax).any():
        _fail(n, "rotor.omega_min", wmin > wmax, wmin, "<= rotor.omega_max")
    max_angle = table[:, column("sim.max_angle")]
    for s in ("phi", "theta"):
        v = table[:, column("init." + s)]
        bad = np.abs(v) >= max_angle
        if bad.any():
            _fail(n, "init." + s, bad, v, "inside (-sim.max_angle, sim.max_angle)")
    _check_references(table, n, max_angle)
    _check_position(table, n, max_angle)
    _check_hover(table, n)
    _check_wind(table, n, max_angle)
    for ch_i, ch in enumerate(L.CHANNELS):
        p = table[:, L.ch_col(ch_i, L.F_P)]
        q = table[:, L.ch_col(ch_i, L.F_Q)]
        ratio = p / q
        bad = ~((ratio > 1.0) & (ratio < 2.0))
        if bad.any():
            _fail(n, f"gain.{ch}.p", bad, p, f"such that 1 < p/q < 2 (gain.{ch}.q = "
                  f"{format_value(SPECS[f'gain.{ch}.q'], q[np.flatnonzero(bad)[0]])})")
        w = table[:, L.ch_col(ch_i, L.F_OBS_FREQ)]
        k1 = table[:, L.ch_col(ch_i, L.F_K1)]
        k2 = table[:, L.ch_col(ch_i, L.F_K2)]
        bad = ~(k1 > 0)
        if bad.any():
            _fail(n, f"gain.{ch}.k1", bad, k1, "> 0 for A - K C to be Hurwitz")
        bad = ~(w * w + w * k2 > 0)
        if bad.any():
            _fail(n, f"gain.{ch}.k2", bad, k2,
                  "such that w_obs² + w_obs·k2 > 0 (A - K C Hurwitz)")
    if peak_warning:        # every rule holds: what remains is a warning
        text = wind_peak_warning(wind_peak(table), n)
        if text:
            import warnings
            warnings.warn(text, stacklevel=2)


def reference_bound(table: np.ndarray, ch_i: int) -> np.ndarray:
    """The largest |r(t)| of channel ``ch_i``'s reference over [0, horizon],
    per row (SPEC §11; the sine's bound |r0| + |A| is reached or approached)."""
    kind, r0, amp, rate, t0 = (table[:, L.ch_col(ch_i, f)]
                               for f in (L.F_RKIND, L.F_REF, L.F_RAMP, L.F_RRATE, L.F_RT0))
    horizon = table[:, column("sim.horizon")]
    moved = np.maximum(np.abs(r0), np.abs(r0 + amp))
    ramp_end = r0 + rate * np.maximum(horizon - t0, 0.0)
    return np.select(
        [kind == L.RK_STEP, kind == L.RK_RAMP, kind == L.RK_SINE, kind == L.RK_QUINTIC],
        [moved, np.maximum(np.abs(r0), np.abs(ramp_end)), np.abs(r0) + np.abs(amp), moved],
        np.abs(r0))


def _check_references(table: np.ndarray, n: int, max_angle: np.ndarray) -> None:
    """References the vehicle cannot follow by construction (SPEC §11)."""
    dt = table[:, column("sim.dt")]
    horizon = table[:, column("sim.horizon")]
    for ch_i, ch in enumerate(L.CHANNELS):
        kind = table[:, L.ch_col(ch_i, L.F_RKIND)]
        if ch in ("roll", "pitch"):
            bound = reference_bound(table, ch_i)
            bad = ~(bound < max_angle)
            if bad.any():
                _fail(n, f"ref.{ch}", bad, table[:, L.ch_col(ch_i, L.F_REF)],
                      f"such that |r(t)| stays below sim.max_angle over the run (the {ch} "
                      f"reference reaches {np.nanmax(bound[bad]):.6g} rad)")
        sine = kind == L.RK_SINE
        w = table[:, L.ch_col(ch_i, L.F_RFREQ)]
        bad = sine & ~(w * dt < math.pi)
        if bad.any():
            _fail(n, f"ref.{ch}.frequency", bad, w, "below the Nyquist rate pi/sim.dt")
        t0 = table[:, L.ch_col(ch_i, L.F_RT0)]
        bad = sine & ~(w * np.maximum(horizon - t0, t0) <= 1e6)
        if bad.any():
            _fail(n, f"ref.{ch}.frequency", bad, w, "such that |w·(t - start)| <= 1e6 rad over the run")


def _check_position(table: np.ndarray, n: int, max_angle: np.ndarray) -> None:
    """The position loop's rules (SPEC §12)."""
    on = table[:, column("control.position")] == 1.0
    path = table[:, column("ref.path")]
    bad = (path != L.PATH_HOVER) & ~on
    if bad.any():
        _fail(n, "ref.path", bad, path, "hover unless control.position = on (the position loop flies it)")
    tilt = table[:, column("control.max_tilt")]
    bad = on & ~(tilt < max_angle)
    if bad.any():
        _fail(n, "control.max_tilt", bad, tilt, "below sim.max_angle")
    wf = table[:, column("control.filter_bandwidth")]
    bad = on & ~(wf * table[:, column("sim.dt")] < math.pi)
    if bad.any():
        _fail(n, "control.filter_bandwidth", bad, wf, "below the Nyquist rate pi/sim.dt")
    period = table[:, column("ref.path.period")]
    horizon = table[:, column("sim.horizon")]
    bad = on & ~(2.0 * math.pi * horizon / period <= 1e6)
    if bad.any():
        _fail(n, "ref.path.period", bad, period, "such that 2 pi sim.horizon / period <= 1e6 rad")
    for ch in ("roll", "pitch"):   # their references are the loop's
        for name, default in ((f"ref.{ch}", 0.0), (f"ref.{ch}.kind", 0.0)):
            v = table[:, column(name)]
            bad = on & (v != default)
            if bad.any():
                _fail(n, name, bad, v, f"{format_value(SPECS[name], default)} when control.position = on "
                                       f"(the position loop sets the {ch} reference)")


def _plant(table: np.ndarray):
    """The true vehicle's mass, gravity and thrust coefficient (model error
    applied: the rotors lift the plant, not the controller's belief)."""
    m = table[:, column("vehicle.mass")] * table[:, column("plant.mass_scale")]
    k = table[:, column("vehicle.thrust_coeff")] * table[:, column("plant.thrust_scale")]
    return m, table[:, column("vehicle.gravity")], k


def _check_hover(table: np.ndarray, n: int) -> None:
    """A vehicle whose rotors at full speed cannot lift it (SPEC §15)."""
    speed, _, tw = vehicles.plant_headroom(table, column)
    bad = ~(tw > 1.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" in sample {i}" if n > 1 else ""
        raise ParameterError("rotor.omega_max", f"cannot hover: full thrust 4 k Ω_max² is {tw[i]:.4g} "
                                                f"times the weight (Ω_hover = {speed[i]:.5g} rad/s)"
                                                f"{where}")


def _check_wind(table: np.ndarray, n: int, max_angle: np.ndarray) -> None:
    """The wind's rules (SPEC §14)."""
    def col(name):
        return table[:, column(name)]

    def refuse(name, bad, text):
        i = int(np.flatnonzero(bad)[0])
        where = f" in sample {i}" if n > 1 else ""
        raise ParameterError(name, f"{text}; got {format_value(SPECS[name], col(name)[i])}{where}")

    turb = (col("wind.sigma_u") > 0) | (col("wind.sigma_v") > 0) | (col("wind.sigma_w") > 0)
    gust = (col("wind.gust.amplitude") != 0) | (col("wind.gust.vertical") != 0)
    mean = (col("wind.speed") != 0) | (col("wind.vertical") != 0)
    on = turb | gust | mean
    bad = on & (col("plant.drag") != 1.0)
    if bad.any():
        refuse("plant.drag", bad, "must be on for a wind to act (it acts through the drag on "
                                  "the air-relative velocity)")
    bad = turb & ~(col("wind.airspeed") > 0)
    if bad.any():
        refuse("wind.airspeed", bad, "must be > 0 while turbulence is on (the V of the Dryden "
                                     "spectra; it follows wind.speed unless set)")
    h = col("wind.altitude")
    bad = turb & ~((h >= A.LOW_ALT_MIN) & (h <= A.LOW_ALT_MAX))
    if bad.any():
        refuse("wind.altitude", bad, "must be within 3.048 .. 304.8 m (10 .. 1000 ft, the "
                                     "low-altitude turbulence forms) while turbulence is on; it "
                                     "follows ref.alt unless set")
    bad = gust & (col("wind.gust.length") > 0) & ~(col("wind.airspeed") > 0)
    if bad.any():
        refuse("wind.gust.length", bad, "needs wind.airspeed > 0 to become a duration "
                                        "(or give wind.gust.duration)")
    end = col("wind.gust.start") + col("wind.gust.duration")
    bad = gust & ~(end <= col("sim.horizon"))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        refuse("wind.gust.duration", bad, f"must end within the run: wind.gust.start + duration "
                                          f"= {end[i]:.6g} s, past sim.horizon = "
                                          f"{col('sim.horizon')[i]:.6g} s")
    # the steady wind the vehicle must hold against at rest (vehicles.holding_thrust)
    m, g, k = _plant(table)
    cd, sd = np.cos(col("wind.direction")), np.sin(col("wind.direction"))
    thrust, tilt = vehicles.holding_thrust(
        m, g, col("vehicle.drag_x"), col("vehicle.drag_y"), col("vehicle.drag_z"),
        col("wind.speed") * cd, col("wind.speed") * sd, col("wind.vertical"))
    wmax = col("rotor.omega_max")
    full = 4.0 * k * wmax * wmax
    bad = mean & ~(thrust < full)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        refuse("wind.speed", bad, f"the vehicle cannot hold against this wind: holding still "
                                  f"takes {thrust[i]:.4g} N, full thrust is {full[i]:.4g} N")
    bad = mean & ~(tilt < max_angle)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        refuse("wind.speed", bad, f"the vehicle cannot hold against this wind: holding still "
                                  f"takes a tilt of {tilt[i]:.4g} rad, at or past sim.max_angle")


#: the turbulence a wind's peak allows for: this many standard deviations
#: (Gaussian: exceeded by a component about 0.3 % of the time)
PEAK_SIGMAS = 3.0


def wind_peak(table: np.ndarray):
    """The samples whose wind at its peak the vehicle cannot hold against:
    ``(bad, thrust, full, tilt, horizontal, vertical)``, one entry per row.

    The peak, a bound on the air's velocity over the run: the mean wind plus
    the gust's horizontal vector at full amplitude, plus PEAK_SIGMAS times the
    larger horizontal turbulence intensity, horizontally; the vertical mean,
    the gust's vertical part if downward, and PEAK_SIGMAS σ_w downward,
    vertically (a downdraft is what takes thrust). Holding still against it
    takes ``thrust`` [N] and ``tilt`` [rad] (vehicles.holding_thrust, with the
    larger horizontal drag coefficient); ``bad`` where a turbulence or gust is
    on and that thrust is at or past full thrust 4 k Ω_max² (``full``), or
    that tilt at or past sim.max_angle."""
    def col(name):
        return table[:, column(name)]

    def sigma(name):
        return np.nan_to_num(np.maximum(col(name), 0.0))
    turb = (col("wind.sigma_u") > 0) | (col("wind.sigma_v") > 0) | (col("wind.sigma_w") > 0)
    gust = (col("wind.gust.amplitude") != 0) | (col("wind.gust.vertical") != 0)
    speed, amp = col("wind.speed"), col("wind.gust.amplitude")
    hx = speed * np.cos(col("wind.direction")) + amp * np.cos(col("wind.gust.direction"))
    hy = speed * np.sin(col("wind.direction")) + amp * np.sin(col("wind.gust.direction"))
    horizontal = np.hypot(hx, hy) + PEAK_SIGMAS * np.maximum(sigma("wind.sigma_u"),
                                                             sigma("wind.sigma_v"))
    vertical = (col("wind.vertical") + np.minimum(col("wind.gust.vertical"), 0.0)
                - PEAK_SIGMAS * sigma("wind.sigma_w"))
    m, g, k = _plant(table)
    drag = np.maximum(col("vehicle.drag_x"), col("vehicle.drag_y"))
    thrust, tilt = vehicles.holding_thrust(m, g, drag, drag, col("vehicle.drag_z"),
                                           horizontal, 0.0, vertical)
    wmax = col("rotor.omega_max")
    full = 4.0 * k * wmax * wmax
    bad = (turb | gust) & (~(thrust < full) | ~(tilt < col("sim.max_angle")))
    return bad, thrust, full, tilt, horizontal, vertical


def wind_peak_warning(peak, n_total: int) -> str | None:
    """The one-line warning for :func:`wind_peak`'s result ``peak`` over
    the ``n_total`` samples of a study (None: nothing to say)."""
    bad, thrust, full, tilt, horizontal, vertical = peak
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    what = (f"takes {thrust[i]:.4g} N of thrust, beyond full thrust {full[i]:.4g} N"
            if not thrust[i] < full[i] else
            f"takes a tilt of {tilt[i]:.4g} rad, at or past sim.max_angle")
    where = (f", in {int(bad.sum())} of {n_total} samples (first: sample {i})"
             if n_total > 1 else "")
    return (f"wind: at its peak (mean + gust + {PEAK_SIGMAS:g} sigma turbulence: "
            f"{horizontal[i]:.4g} m/s horizontal, {vertical[i]:.4g} m/s vertical) holding still "
            f"{what}{where}; the vehicle may drift, sink or diverge while it lasts (a warning, not "
            "a refusal: the peak lasts moments and the mean wind alone can be held)")


def check_driver(table: np.ndarray, driver: str) -> None:
    """Refuse a table in which some row moves a parameter that ``driver`` does
    not honour (its spec does not name it) away from its default: one
    :class:`ParameterError` naming the parameter, never a silently ignored
    value."""
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}; one of {DRIVERS}")
    for i in _UNHONOURED[driver]:
        name = PARAM_NAMES[i]
        spec = SPECS[name]
        col = table[:, i]
        if spec.derived:   # moved: not what its sources give
            ref = table.copy()
            ref[:, [j for j, nm in enumerate(PARAM_NAMES) if SPECS[nm].derived]] = np.nan
            moved = col != resolve(ref)[:, i]
        else:
            moved = col != spec.default
        if moved.any():
            idx = int(np.flatnonzero(moved)[0])
            where = f" (sample {idx})" if table.shape[0] > 1 else ""
            raise ParameterError(name, f"is not honoured by the {driver} driver; leave it at "
                                       f"its default{where}")


def make_table(n: int, overrides: Mapping[str, float | Iterable[float]] | None = None,
               base: np.ndarray | None = None) -> np.ndarray:
    """An (n, P) resolved and validated table.

    ``overrides`` maps a dotted name (or a ``*`` pattern) to a scalar or an
    array of length ``n``; ``base`` is a raw row to start from (default: the
    paper scenario).
    """
    if n <= 0:
        raise ParameterError("n", f"must be a positive whole number; got {n}")
    row = default_row() if base is None else np.asarray(base, dtype=np.float64)
    table = np.tile(row, (n, 1))
    for key, value in (overrides or {}).items():
        for name in expand_name(key):
            if isinstance(value, (str, int, float, np.number)):
                table[:, column(name)] = parse_value(name, value)
                continue
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ParameterError(name, "values must be numbers") from None
            if arr.ndim == 0 or arr.shape == (n,):
                table[:, column(name)] = arr
            else:
                raise ParameterError(name, f"needs a scalar or {n} values; got shape {arr.shape}")
    resolve(table)
    validate_table(table)
    return table


@dataclass(frozen=True)
class Scenario:
    """One scenario: the paper's defaults plus named overrides.

    Its row holds one float per named parameter (``N_PARAMS`` of them; the
    number is computed, never written down, so it cannot go stale):

    >>> s = Scenario({"dist.roll.amplitude": 2.0, "control.switching": "tanh"})
    >>> s.row.shape == (N_PARAMS,) == (len(SPECS),)
    True
    >>> s["control.switching"], s.overrides["dist.roll.amplitude"]
    (2.0, 2.0)
    """

    overrides: Mapping[str, float | str] = field(default_factory=dict)
    _row: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        parsed = {}
        for key, value in self.overrides.items():
            for name in expand_name(key):
                parsed[name] = parse_value(name, value)
        object.__setattr__(self, "overrides", parsed)
        object.__setattr__(self, "_row", make_table(1, parsed)[0])

    @classmethod
    def from_assignments(cls, assignments: Iterable[str]) -> Scenario:
        """From ``--set``-style strings ``"name=value"``."""
        return cls(parse_assignments(assignments))

    @property
    def row(self) -> np.ndarray:
        """The resolved, validated parameter row (a copy)."""
        return self._row.copy()

    @property
    def raw_row(self) -> np.ndarray:
        """The row before derived columns are filled (for building sweeps)."""
        row = default_row()
        for name, value in self.overrides.items():
            row[column(name)] = value
        return row

    def __getitem__(self, name: str) -> float:
        return float(self._row[column(name)])
