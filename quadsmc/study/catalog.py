"""The sweep files that ship with the package.

The repository's top-level ``sweeps/`` folder is installed as the package
data ``quadsmc.sweeps`` (pyproject.toml maps the one onto the other), so the
same files are found, through :mod:`importlib.resources`, in a checkout, an
editable install and a wheel. A shipped file is named by its stem:
``quadsweep run amplitude``, ``sweep("amplitude")``; ``quadsweep init
amplitude`` copies it to edit.

A sweep argument is read as a path when it looks like one (it holds a ``/``
or ends in ``.toml``) and as a shipped name otherwise; a bare word that is
both a shipped name and an existing file here is refused as ambiguous.
"""
from __future__ import annotations

import contextlib
import difflib
import errno
import os
import tomllib
from importlib import resources
from pathlib import Path

from quadsmc.errors import UserError
from quadsmc.files.owned import temp_name

__all__ = ["names", "sweep_names", "text", "read", "describe", "kind_of", "is_path_like",
           "resolve", "copy_template"]

PACKAGE = "quadsmc.sweeps"


def _root():
    return resources.files(PACKAGE)


def names() -> list[str]:
    """Every shipped definition file by name (sweeps and the tuning file), sorted."""
    return sorted(p.name.removesuffix(".toml") for p in _root().iterdir()
                  if p.name.endswith(".toml") and p.is_file())


def text(name: str) -> str:
    """The text of the shipped file ``name`` (comments included)."""
    _check_name(name)
    return (_root() / f"{name}.toml").read_text(encoding="utf-8")


def read(name: str) -> dict:
    """The table of the shipped file ``name``."""
    return tomllib.loads(text(name))


def kind_of(data: dict) -> str:
    """``"sweep"`` (a [vary] table) or ``"tune"`` (a [params] table)."""
    return "tune" if "params" in data and "vary" not in data else "sweep"


def sweep_names() -> list[str]:
    """The shipped sweeps (what ``quadsweep run NAME`` takes)."""
    return [n for n in names() if kind_of(read(n)) == "sweep"]


def describe() -> list[tuple[str, str, str]]:
    """``(name, kind, description)`` of every shipped file."""
    out = []
    for n in names():
        data = read(n)
        out.append((n, kind_of(data), str(data.get("description", ""))))
    return out


def _listing(choices: list[str]) -> str:
    return ", ".join(choices)


def _check_name(name: str, choices: list[str] | None = None, what: str = "sweep") -> None:
    choices = names() if choices is None else choices
    if name not in choices:
        close = difflib.get_close_matches(name, choices, n=1)
        hint = f"did you mean {close[0]}? " if close else ""
        raise UserError(f"{name}: not a shipped {what} name nor a file; {hint}"
                        f"shipped: {_listing(choices)} ('quadsweep sweeps' describes them)")


def is_path_like(arg: str | os.PathLike) -> bool:
    """True for an argument that is meant as a path: it holds a directory
    separator or ends in ``.toml``."""
    s = os.fspath(arg)
    return os.sep in s or (os.altsep or "/") in s or s.endswith(".toml")


def resolve(arg: str | os.PathLike, kind: str = "sweep") -> Path | str:
    """A path (``Path``) for a path-like argument or an existing file, a shipped
    name (``str``) for a shipped name; otherwise one line listing the shipped
    names. ``kind`` ("sweep" or "tune") says what the caller runs."""
    s = os.fspath(arg)
    if is_path_like(s):
        return Path(s)
    choices = [n for n in names() if kind_of(read(n)) == kind]
    if s in choices:
        if os.path.lexists(s):
            raise UserError(f"{s}: ambiguous: both a shipped {kind} and a file here; write "
                            f"./{s} for the file (shipped: {_listing(choices)})")
        return s
    if os.path.lexists(s):
        return Path(s)
    if s in names():   # a shipped file of the other kind
        other = "quadsweep tune" if kind == "sweep" else "quadsweep run"
        raise UserError(f"{s}: a shipped {'tuning' if kind == 'sweep' else 'sweep'} "
                        f"definition, not a {kind}; run it with '{other} {s}' "
                        f"(shipped {kind}s: {_listing(choices)})")
    _check_name(s, choices, kind)
    raise AssertionError("unreachable")  # pragma: no cover


def copy_template(name: str, dest: str | os.PathLike | None = None) -> Path:
    """Copy the shipped file ``name`` to ``dest`` (default ``./NAME.toml``; a
    directory gets ``NAME.toml`` inside it) and return the path written.

    An existing file is never replaced: the copy is written to a temporary
    file beside the target and linked into place, which fails if the target
    appeared meanwhile; nothing is left behind on failure."""
    _check_name(name)
    target = Path(dest) if dest is not None else Path(f"{name}.toml")
    if target.is_dir():
        target = target / f"{name}.toml"
    if os.path.lexists(target):
        raise UserError(f"{target}: exists; refusing to overwrite it (choose another PATH)")
    if not target.parent.is_dir():
        raise UserError(f"{target}: the folder {target.parent} does not exist")
    body = text(name)
    tmp = temp_name(target)            # created exclusively, never through a link
    try:
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                         0o666)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(body)
            os.link(tmp, target)
        except FileExistsError:
            raise UserError(f"{target}: exists; refusing to overwrite it (choose another PATH)") \
                from None
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                raise UserError(f"{target}: cannot write there ({exc.strerror or exc})") from None
            _write_exclusive(target, body)     # no hard links here: exclusive create
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return target


def _write_exclusive(target: Path, body: str) -> None:
    try:
        with open(target, "x", encoding="utf-8") as fh:
            try:
                fh.write(body)
            except BaseException:
                fh.close()
                target.unlink()
                raise
    except FileExistsError:
        raise UserError(f"{target}: exists; refusing to overwrite it (choose another PATH)") from None
    except OSError as exc:
        raise UserError(f"{target}: cannot write there ({exc.strerror or exc})") from None
