"""Finding a law: by name, by file path, by module, by entry point.

``resolve(spec)`` takes

* a :class:`~quadsmc.laws.declare.Law`;
* a registered name (the four built-ins, the shipped examples, or any law
  declared in this process);
* ``path/to/file.py:name`` — the file is imported (as its own module, not
  through ``sys.path``) and ``name`` must be a law it declares;
* ``package.module:name`` — imported through ``sys.path``;
* the name of an entry point of the group ``quadsmc.laws`` (a package that
  ships laws declares ``[project.entry-points."quadsmc.laws"]
  my_law = "mypkg.laws:my_law"``).

Every failure is one :class:`LawError` line: a missing file, a file or
module that raises on import (its exception's type and message), a name it
does not declare, a declaration that breaks a rule.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from .declare import REGISTRY, Law, LawError

ENTRY_POINT_GROUP = "quadsmc.laws"


def _import_file(path: Path):
    if not path.is_file():
        raise LawError(f"law file {path}: no such file")
    text = path.read_bytes()
    name = "quadsmc_user_law_" + hashlib.sha256(str(path.resolve()).encode() + text).hexdigest()[:16]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise LawError(f"law file {path}: not a Python file")
    mod = importlib.util.module_from_spec(spec)
    setattr(mod, "__quadsmc_origin__", f"file:{path.resolve()}")  # noqa: B010 - read by declare
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except LawError as e:
        sys.modules.pop(name, None)
        raise LawError(f"law file {path}: {e}") from None
    except BaseException as e:  # noqa: BLE001 - the user's file raised: one line
        sys.modules.pop(name, None)
        if isinstance(e, KeyboardInterrupt):
            raise
        raise LawError(f"law file {path}: raises on import: {type(e).__name__}: "
                       f"{' '.join(str(e).split())[:200]}") from None
    return mod


def _import_module(name: str):
    try:
        return importlib.import_module(name)
    except LawError as e:
        raise LawError(f"law module {name}: {e}") from None
    except ModuleNotFoundError as e:
        if e.name and name.startswith(e.name):
            raise LawError(f"law module {name}: no such module") from None
        raise LawError(f"law module {name}: raises on import: ModuleNotFoundError: {e}") from None
    except Exception as e:  # noqa: BLE001 - the user's module raised: one line
        raise LawError(f"law module {name}: raises on import: {type(e).__name__}: "
                       f"{' '.join(str(e).split())[:200]}") from None


def _from(mod, attr: str, where: str) -> Law:
    obj = getattr(mod, attr, None)
    if isinstance(obj, Law):
        return obj
    if obj is None:
        declared = sorted(k for k, v in vars(mod).items() if isinstance(v, Law))
        hint = f" (it declares {', '.join(declared)})" if declared else \
            " (it declares no law: decorate a function with @quadsmc.laws.law)"
        raise LawError(f"{where}: has no law {attr}{hint}")
    raise LawError(f"{where}: {attr} is not a declared law (decorate it with "
                   "@quadsmc.laws.law(name, params=..., state=...))")


def _entry_point(name: str) -> Law | None:
    from importlib.metadata import entry_points
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                obj = ep.load()
            except LawError:
                raise
            except Exception as e:  # noqa: BLE001 - the package raised: one line
                raise LawError(f"law {name} (entry point {ep.value}): raises on import: "
                               f"{type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
            if not isinstance(obj, Law):
                raise LawError(f"law {name} (entry point {ep.value}): not a declared law")
            return obj
    return None


def resolve(spec) -> Law:
    """The :class:`Law` that ``spec`` names (see the module docstring)."""
    if isinstance(spec, Law):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise LawError(f"law: expected a name or PATH.py:NAME or MODULE:NAME; got {spec!r}")
    spec = spec.strip()
    if ":" in spec:
        where, _, attr = spec.rpartition(":")
        if not attr or not where:
            raise LawError(f"law {spec}: expected PATH.py:NAME or MODULE:NAME")
        if where.endswith(".py") or "/" in where or "\\" in where:
            return _from(_import_file(Path(where).expanduser()), attr, f"law file {where}")
        return _from(_import_module(where), attr, f"law module {where}")
    if spec in REGISTRY:
        return REGISTRY[spec]
    found = _entry_point(spec)
    if found is not None:
        return found
    raise LawError(f"law {spec}: unknown; {known_laws_hint()}")


def known_laws_hint() -> str:
    """``known: ... (or give PATH.py:NAME, ...)``: what a law may be named."""
    return (f"known: {', '.join(sorted(REGISTRY))} (or give PATH.py:NAME, MODULE:NAME, "
            "or an entry point of the group quadsmc.laws)")


def one_law(law: str | None, other: str) -> str:
    """The law that ``--law`` (or a sweep's ``law``) and a ``control.kind``
    naming a law both name: they must be the same one (``law`` is kept, the
    more precise spelling)."""
    from quadsmc.errors import ParameterError
    try:
        b = resolve(other)
    except LawError as e:
        if ":" in other or other in REGISTRY:    # a law that is there but broken: its own reason
            raise
        raise ParameterError("control.kind", f"cannot read {other!r}: not a controller; "
                                             f"{known_laws_hint()}") from e
    if not law:
        return other
    a = resolve(law)
    if a.name != b.name:
        raise ParameterError("control.kind", f"names law {b.name} and --law (or the sweep's law) "
                                             f"names {a.name}; give one of them")
    return law
