"""Where quadsmc writes, what it may replace, and the lock on an output being
written (docs/data-safety.md).

* An input must be a regular file or a directory: a FIFO or a device would
  block, or never end.
* An output is never the current directory or a parent of it, a symbolic
  link, a device, a FIFO or a socket.
* An existing output is replaced (with ``--overwrite``) only when quadsmc wrote
  it: a Parquet file carrying quadsmc's metadata, or a directory carrying its
  marker ``_quadsmc.json`` and nothing but the files quadsmc puts there.
* While an output is written it is locked with an OS file lock (``filelock``
  on ``.<name>.lock`` beside it); a second writer is refused with one line
  naming the process that holds it. Under the lock, temporary files that an
  earlier, killed writer of the same output left behind are removed.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import shutil
import socket
import stat
import sys
from pathlib import Path

from . import nesting
from .errors import UserError

MARKER = "_quadsmc.json"
#: files quadsmc itself puts in a sweep's parts or dataset directory
_OWN_IN_DIR = re.compile(r"(part-\d{9}-\d{9}\.parquet|\.part-\d{9}-\d{9}\.parquet\.tmp-\d+"
                         r"|\._quadsmc\.json\.tmp)")


def _kind(mode: int) -> str | None:
    """What a non-regular, non-directory file is (None for those two)."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    if stat.S_ISLNK(mode):
        return "symbolic link"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device"
    if stat.S_ISFIFO(mode):
        return "FIFO"
    if stat.S_ISSOCK(mode):
        return "socket"
    return "special file"


def check_input(path, what: str = "") -> Path:
    """An input path that exists and is a regular file or a directory
    (links are followed); anything else is one line."""
    path = Path(path)
    label = f"{what} {path}".strip()
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise UserError(f"{label}: cannot read (no such file)") from None
    except OSError as exc:
        raise UserError(f"{label}: cannot read ({exc.strerror})") from None
    kind = _kind(st.st_mode)
    if kind is not None:
        raise UserError(f"{label}: is a {kind}, not a regular file or directory")
    return path


def read_toml(path, what: str = "") -> dict:
    """The table of a TOML definition file (a sweep file, a tuning file, a
    ``--params`` file): a regular file of at most budget.MAX_SWEEP_FILE_BYTES of
    UTF-8 TOML, or one line saying what it is instead (a FIFO or a device is
    refused before it is opened, so it cannot hang the read)."""
    import tomllib

    from .budget import MAX_SWEEP_FILE_BYTES
    path = check_input(path, what)
    label = f"{what} {path}".strip()
    if path.is_dir():
        raise UserError(f"{label}: is a directory, not a file")
    size = path.stat().st_size
    if size > MAX_SWEEP_FILE_BYTES:
        raise UserError(f"{label}: {size} bytes; a definition file is at most "
                        f"{MAX_SWEEP_FILE_BYTES} bytes")
    try:
        text = path.read_text(encoding="utf-8")    # whatever the locale says
    except OSError as exc:
        raise UserError(f"{label}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise UserError(f"{label}: not a text file (not valid UTF-8)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{label}: not valid TOML ({exc})") from None
    except RecursionError:           # tomllib reads arrays and inline tables recursively
        data = None
    _check_nesting(label, data)
    return data


def _check_nesting(label: str, data) -> None:
    why = nesting.message() if data is None else nesting.problem(data)
    if why:
        raise UserError(f"{label}: {why}")


def _protected(path: Path) -> bool:
    """The current directory, a parent of it (or the root)."""
    try:
        real = path.resolve()
        cwd = Path.cwd().resolve()
    except OSError:
        return False
    return real == cwd or real in cwd.parents


def not_ours(path: Path) -> str | None:
    """None if quadsmc wrote ``path`` (an existing regular file or directory);
    otherwise why it is not recognised as quadsmc's."""
    st = os.lstat(path)
    if stat.S_ISREG(st.st_mode):
        try:
            import pyarrow.parquet as pq
            raw = (pq.read_schema(path).metadata or {}).get(b"quadsmc")
            if raw is not None and nesting.json_loads(raw).get("package") == "quadsmc":
                return None
        except Exception:
            pass
        return "is not a quadsmc result (no quadsmc metadata in it)"
    if stat.S_ISDIR(st.st_mode):
        try:
            info = nesting.json_loads((path / MARKER).read_text())
            listed = set(info.get("files", [])) if isinstance(info, dict) else None
        except (OSError, ValueError):
            listed = None
        if listed is None:
            return f"has no quadsmc marker ({MARKER})"
        with os.scandir(path) as entries:
            for e in entries:
                if e.name == MARKER or e.name in listed or _OWN_IN_DIR.fullmatch(e.name):
                    if e.is_file(follow_symlinks=False):
                        continue
                return f"holds {e.name!r}, which quadsmc did not write"
        return None
    return f"is a {_kind(st.st_mode)}"


def remove(path: Path) -> None:
    """Delete an output that :func:`not_ours` accepted."""
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)
    else:
        os.unlink(path)


def check_target(out: Path, *, overwrite: bool, resume: bool = False,
                 companions: tuple[Path, ...] = (), option: str = "--out") -> None:
    """May quadsmc write ``out`` (and its companions, e.g. ``out.parts``)?
    Checks only; creates nothing. Run before anything runs and again under
    the lock."""
    out = Path(out)
    paths = (out, *companions)
    for p in paths:
        if str(p) in ("", ".") or _protected(p):
            raise UserError(f"{option} {str(out) or repr('')}: is the current directory or a parent "
                            "of it; quadsmc never writes over those (name a new file or directory)")
        if os.path.lexists(p):
            kind = _kind(os.lstat(p).st_mode)
            if kind == "symbolic link":
                raise UserError(f"{option} {out}: {p} is a symbolic link; quadsmc neither writes "
                                "through nor replaces links (give the real path)")
            if kind is not None:
                raise UserError(f"{option} {out}: {p} is a {kind}, not a regular file or directory; "
                                "quadsmc writes only files and directories")
    existing = [p for p in paths if os.path.lexists(p)]
    if not resume:
        for p in existing:
            why = not_ours(p)
            if why:
                which = "" if p == out else f" {p}"
                raise UserError(f"{option} {out}:{which} exists and {why}; quadsmc replaces only "
                                f"what it wrote itself (choose another {option} or move it away)")
        if existing and not overwrite:
            parts = any(p != out for p in existing)
            raise UserError(f"{option} {out}: exists; pass --overwrite to replace it"
                            + (" or --resume to continue it" if parts else ""))
    anc = out.parent
    while not os.path.lexists(anc) and anc != anc.parent:
        anc = anc.parent
    if os.path.lexists(anc) and not os.path.isdir(anc):
        raise UserError(f"{option} {out}: cannot create {out.parent} ({anc} is not a directory)")
    if os.path.isdir(anc) and not os.access(anc, os.W_OK | os.X_OK):
        raise UserError(f"{option} {out}: cannot write in {anc} (permission denied)")


def _stale_temps(out: Path) -> list[Path]:
    """Temporary files and directories an earlier writer of ``out`` left behind."""
    found = [p for p in out.parent.glob(f".{glob_escape(out.name)}.tmp-*")
             if ".tmp-old-" not in p.name]   # a previous result set aside: kept to recover
    for d in (out, out.with_name(out.name + ".parts")):
        if d.is_dir() and not d.is_symlink() and (d / MARKER).exists():
            found += [p for p in d.glob(".*.tmp*") if _OWN_IN_DIR.fullmatch(p.name)]
    return found


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


def _holder_text() -> str:
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    argv = " ".join(["quadsweep", *sys.argv[1:]]) if sys.argv else "python"
    return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": now,
                       "command": argv[:300]})


class OutputLock:
    """An exclusive, non-blocking OS lock on an output while it is written.

    ``with OutputLock(out):`` creates missing parent directories (removed
    again on exit if still empty), takes the lock on ``.<name>.lock`` beside
    ``out`` or raises a one-line :class:`UserError` naming the holder, and
    removes stale temporary files of ``out``. On exit the lock file is
    deleted, then the lock released.
    """

    def __init__(self, out: Path, option: str = "--out"):
        self.out = Path(out)
        self.option = option
        self.path = self.out.parent / f".{self.out.name}.lock"
        self.created: list[Path] = []
        self.lock = None

    def _stamp(self, fd: int) -> None:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, _holder_text().encode(), 0)

    def holder(self) -> str:
        try:
            info = nesting.json_loads(self.path.read_text())
            return (f"pid {info['pid']} on {info['host']}, since {info['since']}: "
                    f"{info['command']}")
        except (OSError, ValueError, KeyError, TypeError):
            return "a process that did not say who it is"

    def __enter__(self):
        import filelock
        parent = self.out.parent
        todo = []
        p = parent
        while not os.path.lexists(p) and p != p.parent:
            todo.append(p)
            p = p.parent
        try:
            for d in reversed(todo):
                try:
                    d.mkdir()
                    self.created.append(d)
                except FileExistsError:   # made by a concurrent run: fine if a directory
                    if not d.is_dir():
                        raise
            self.lock = filelock.FileLock(str(self.path), timeout=0, on_acquired=self._stamp)
            self.lock.acquire()
        except filelock.Timeout:
            self._undo_dirs()
            raise UserError(f"{self.option} {self.out}: another quadsmc process is writing it "
                            f"({self.holder()}); wait for it to finish or choose another "
                            f"{self.option}") from None
        except OSError as exc:
            self._undo_dirs()
            raise UserError(f"{self.option} {self.out}: cannot write there "
                            f"({exc.strerror or exc})") from None
        for t in _stale_temps(self.out):
            with contextlib.suppress(OSError):
                remove(t)
        return self

    def _undo_dirs(self):
        for d in reversed(self.created):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.created = []

    def __exit__(self, *exc):
        with contextlib.suppress(OSError):
            os.unlink(self.path)   # written last; a peer that opened it sees it unlinked
        if self.lock is not None:
            with contextlib.suppress(Exception):
                self.lock.release()
        self._undo_dirs()          # only directories that stayed empty go
        return False
