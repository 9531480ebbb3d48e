"""Declaring a channel law: its name, parameters, state size (SPEC §13).

A law is a Python function of plain floats that numba compiles::

    from quadsmc.laws import law

    @law("super_twisting", state=1,
         params=[("k1", 1.5, "-", "pos", "gain of the |s|^(1/2) term"),
                 ("k2", 1.1, "1/s", "pos", "gain of the integral term")])
    def super_twisting(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
        ...
        return u, s, (v,)

Each parameter becomes the named parameter ``gain.<ch>.<name>`` of every
channel (``gain.*.<name>`` sets all four); ``p`` holds the channel's values in
the declared order and ``z`` its state. The decorator checks the declaration
(one :class:`LawError` line) and registers the law under its name; it
returns the :class:`Law`, whose ``py_func`` is the function as written.
"""
from __future__ import annotations

import hashlib
import inspect
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..core import layout as L
from ..errors import UserError

#: the arguments of a channel law, in order (SPEC §13)
SIGNATURE = ("ch", "t", "period", "x1", "x2", "r", "rd", "rdd", "dhat", "ddhat", "a", "b",
             "sat", "p", "z")
#: rules a law parameter may declare (quadsmc.params' kinds of the same names)
RULES = {"real": "any finite number", "pos": "> 0 and finite", "nonneg": ">= 0 and finite"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class LawError(UserError):
    """A law that cannot be declared, loaded or compiled; one line."""


@dataclass(frozen=True)
class Param:
    """One parameter of a law, per channel: ``gain.<ch>.<name>``.

    ``default`` is one number for every channel or a mapping channel → number
    (every channel named)."""

    name: str
    default: float | dict
    unit: str = "-"
    rule: str = "real"
    help: str = ""

    def default_of(self, ch: str) -> float:
        return float(self.default[ch] if isinstance(self.default, dict) else self.default)

    def names(self) -> list[str]:
        return [f"gain.{ch}.{self.name}" for ch in L.CHANNELS]

    def breaks(self, value: float) -> bool:
        """Whether ``value`` breaks the rule."""
        if not math.isfinite(value):
            return True
        return (self.rule == "pos" and not value > 0) or (self.rule == "nonneg" and not value >= 0)


@dataclass(frozen=True)
class Law:
    """A declared channel law.

    ``origin`` says where it came from (``builtin``, ``file:<path>``,
    ``module:<name>``, ``entry-point:<name>``), ``source_hash`` the SHA-256 of
    the source its drivers are compiled from (the law's whole file), so that a
    result can name exactly what ran. ``observer``: whether the law uses the
    disturbance observer's d̂ (the d − d̂ metrics and the trace report it; 0
    otherwise). ``kind``: for the four built-in laws, their ``control.kind``
    number (they run on the built-in drivers, which are compiled from the
    same equations)."""

    name: str
    py_func: object
    params: tuple[Param, ...]
    state: int
    observer: bool = True
    help: str = ""
    origin: str = ""
    source_hash: str = ""
    kind: int | None = None
    param_names: tuple[str, ...] = field(default=(), compare=False)

    @property
    def builtin(self) -> bool:
        return self.kind is not None

    def columns(self) -> list[str]:
        """The law's parameter columns, channel by channel (the order of the
        table columns after ``N_PARAMS``)."""
        return [f"gain.{ch}.{p.name}" for ch in L.CHANNELS for p in self.params]

    def defaults(self) -> list[float]:
        return [p.default_of(ch) for ch in L.CHANNELS for p in self.params]

    def spec(self, column: str) -> Param:
        return self.params[self.columns().index(column) % len(self.params)]

    def record(self) -> dict:
        """What a result file keeps of the law (name, origin, source hash)."""
        return {"name": self.name, "origin": self.origin, "source_sha256": self.source_hash,
                "params": [p.name for p in self.params], "state": self.state}


#: the origin of the laws shipped with quadsmc (quadsmc/laws/examples.py)
SHIPPED = "module:quadsmc.laws.examples"
#: every law declared in this process, by name (the built-in four first)
REGISTRY: dict[str, Law] = {}


def _source_of(func) -> tuple[str, str]:
    """(origin, SHA-256 of the law's file) of a function."""
    try:
        path = inspect.getsourcefile(func)
        text = Path(path).read_bytes() if path else None
    except (OSError, TypeError):
        path, text = None, None
    if text is None:
        try:
            text = inspect.getsource(func).encode()
        except (OSError, TypeError):
            raise LawError(f"law {func.__name__}: its source cannot be read (numba compiles "
                           "a law from its source file)") from None
    mod = sys.modules.get(getattr(func, "__module__", None) or "")
    origin = getattr(mod, "__quadsmc_origin__", None) or f"module:{func.__module__}"
    return origin, hashlib.sha256(text).hexdigest()


def _check_params(name: str, params) -> tuple[Param, ...]:
    from ..scenario.specs import SPECS
    out: list[Param] = []
    for p in params:
        if not isinstance(p, Param):
            try:
                p = Param(*p)
            except TypeError:
                raise LawError(f"law {name}: a parameter is (name, default, unit, rule, help); "
                               f"got {p!r}") from None
        if not isinstance(p.name, str) or not _NAME.match(p.name):
            raise LawError(f"law {name}: parameter name {p.name!r} is not an identifier")
        if p.rule not in RULES:
            raise LawError(f"law {name}: parameter {p.name}: rule {p.rule!r} is not one of "
                           f"{', '.join(RULES)}")
        for ch in L.CHANNELS:
            try:
                v = p.default_of(ch)
            except (KeyError, TypeError, ValueError):
                raise LawError(f"law {name}: parameter {p.name}: the default must be a number "
                               "or give one for every channel") from None
            if p.breaks(v):
                raise LawError(f"law {name}: parameter {p.name}: default {v!r} for {ch} "
                               f"breaks its rule ({RULES[p.rule]})")
        if any(o.name == p.name for o in out):
            raise LawError(f"law {name}: parameter {p.name} declared twice")
        clash = [n for n in p.names() if n in SPECS]
        if clash:
            raise LawError(f"law {name}: parameter {p.name} clashes with the built-in "
                           f"parameter {clash[0]}")
        out.append(p)
    if len(out) > L.MAX_LAW_PARAMS:
        raise LawError(f"law {name}: {len(out)} parameters; at most {L.MAX_LAW_PARAMS} per channel")
    return tuple(out)


def _check_signature(name: str, func) -> None:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        raise LawError(f"law {name}: not a Python function") from None
    got = tuple(sig.parameters)
    kinds = {q.kind for q in sig.parameters.values()}
    if len(got) != len(SIGNATURE) or kinds - {inspect.Parameter.POSITIONAL_OR_KEYWORD}:
        raise LawError(f"law {name}: wrong signature {func.__name__}({', '.join(got)}); a law "
                       f"takes the {len(SIGNATURE)} arguments ({', '.join(SIGNATURE)})")


def declare(name: str, func, *, params=(), state: int = 0, observer: bool = True,
            help: str = "", kind: int | None = None, register: bool = True) -> Law:
    """The checked :class:`Law` of ``func`` (see the module docstring);
    registered under ``name`` unless ``register`` is false."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise LawError(f"law name {name!r} is not an identifier")
    if kind is None and name in L.CONTROLLERS:
        raise LawError(f"law {name}: the name of a built-in law")
    if not callable(func):
        raise LawError(f"law {name}: not a function")
    _check_signature(name, func)
    if isinstance(state, bool) or not isinstance(state, int) \
            or not 0 <= state <= L.MAX_LAW_STATE:
        raise LawError(f"law {name}: state size {state!r} out of range (a whole number "
                       f"0..{L.MAX_LAW_STATE})")
    ps = _check_params(name, params) if kind is None else tuple(params)
    origin, digest = ("builtin", "") if kind is not None else _source_of(func)
    made = Law(name, func, ps, state, bool(observer), help or (func.__doc__ or "").strip(),
               origin, digest, kind)
    if register:
        old = REGISTRY.get(name)
        # a shipped law's name is taken; any other name is the latest
        # declaration's (a law file edited and loaded again in this process)
        if old is not None and old.origin == SHIPPED and made.origin != SHIPPED:
            raise LawError(f"law {name}: the name of a law shipped in {SHIPPED[7:]}")
        REGISTRY[name] = made
    return made


def law(name: str, *, params=(), state: int = 0, observer: bool = True, help: str = ""):
    """Decorator: declare and register the channel law below it."""
    def wrap(func):
        return declare(name, func, params=params, state=state, observer=observer, help=help)
    return wrap


def _builtin_stub(ch, t, period, x1, x2, r, rd, rdd, dhat, ddhat, a, b, sat, p, z):
    """The built-in laws run on the built-in drivers (core/blocked.py)."""
    raise NotImplementedError


def _declare_builtins() -> None:
    """The four built-in laws: their names, the existing parameters they
    read (``quadsweep params`` lists them under their own names) and state."""
    from ..scenario.specs import SPECS
    own = {
        "do_ntsmc": ("beta", "p", "q", "L"),
        "ntsmc_no_observer": ("beta", "p", "q", "L"),
        "linear_smc": ("lsmc_c", "L"),
        "pid": ("pid_kp", "pid_ki", "pid_kd", "pid_imax"),
    }
    text = SPECS["control.kind"].help
    for k, name in enumerate(L.CONTROLLERS):
        ps = tuple(Param(n, {ch: SPECS[f"gain.{ch}.{n}"].default for ch in L.CHANNELS},
                         SPECS[f"gain.roll.{n}"].unit, "real", SPECS[f"gain.roll.{n}"].help)
                   for n in own[name])
        declare(name, _builtin_stub, params=ps, state=1 if name == "pid" else 0,
                observer=name in ("do_ntsmc", "linear_smc"), help=text, kind=k)


_declare_builtins()
