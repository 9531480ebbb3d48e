"""Where quadsmc writes, what it may replace, and the lock on an output being
written (docs/data-safety.md).

* An input must be a regular file or a directory: a FIFO or a device would
  block, or never end.
* An output is never the current directory or a parent of it, a symbolic
  link, a device, a FIFO or a socket.
* An existing output is replaced (with ``--overwrite``) only when quadsmc can
  prove it wrote it and nobody changed it since: a file whose write token
  still matches, or a directory whose manifest is quadsmc's and which holds
  nothing its records do not prove quadsmc's (:mod:`quadsmc.owned`). A copy a
  user made of a quadsmc file is the user's.
* While an output is written it is locked with an OS file lock (``filelock``
  on ``.<name>.quadsmc-lock`` beside it; ``X.parts`` shares ``X``'s lock); a
  second writer is refused with one line naming the process that holds it.
  The lock file records the holder and its live temporary files, so that the
  next holder removes what a killed one left, and nothing else.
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

from . import nesting, owned
from .errors import UserError

MARKER = owned.MANIFEST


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


def not_ours(path: Path, allow=None) -> str | None:
    """None if quadsmc can prove it wrote ``path`` (an existing regular file
    or directory) and nobody changed it since (:mod:`quadsmc.owned`);
    otherwise why not. ``allow(name)`` admits extra names inside a directory."""
    st = os.lstat(path)
    if stat.S_ISREG(st.st_mode):
        return owned.file_problem(path)
    if stat.S_ISDIR(st.st_mode):
        rec, why = owned.read_manifest(path)
        if rec is None:
            return why
        foreign = owned.foreign_entries(path, rec, allow)
        if foreign:
            more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
            return f"holds {foreign[0]!r}{more}, which quadsmc did not write or which changed since"
        return None
    return f"is a {_kind(st.st_mode)}"


def remove(path: Path) -> None:
    """Delete an output that :func:`not_ours` accepted: a file, or a
    directory's recorded entries (whatever else is there stays, and with it
    the directory)."""
    if os.path.isdir(path) and not os.path.islink(path):
        left = owned.remove_owned_dir(path)
        if left:
            raise UserError(f"{path}: holds {left[0]!r}, which quadsmc did not write; "
                            "it was left in place with the directory")
    else:
        os.unlink(path)


def lock_key(out: Path) -> Path:
    """The output a path belongs to, for locking: a sweep's ``X.parts``
    companion is locked with ``X`` itself."""
    out = Path(out)
    return out.with_name(out.name[: -len(".parts")]) if out.name.endswith(".parts") \
        and len(out.name) > len(".parts") else out


def lock_path(out: Path) -> Path:
    key = lock_key(out)
    return key.parent / f".{key.name}.quadsmc-lock"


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
    lock = lock_path(out)
    if os.path.lexists(lock) and lock_record(lock) is None:
        raise UserError(f"{option} {out}: {lock} exists and is not a quadsmc lock file; quadsmc "
                        "neither uses nor removes it (move it away)")
    existing = [p for p in paths if os.path.lexists(p)]
    for p in existing:
        # a resume continues a parts directory and replaces the file merged from it:
        # both must still be quadsmc's; what a user put inside is left alone
        if resume and p != out and os.path.isdir(p):
            _, why = owned.read_manifest(p)
        else:
            why = not_ours(p)
        if why:
            which = "" if p == out else f" {p}"
            raise UserError(f"{option} {out}:{which} exists and {why}; quadsmc replaces only "
                            f"what it can prove it wrote (choose another {option} or move it away)")
    if existing and not (overwrite or resume):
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


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


def lock_record(path: Path) -> dict | None:
    """The record in a quadsmc lock file (an empty dict for one being made),
    or None if ``path`` is not a quadsmc lock file."""
    try:
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode):
            return None
        if st.st_size == 0:
            return {}
        if st.st_size > 1 << 20:
            return None
        rec = nesting.json_loads(Path(path).read_bytes())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("quadsmc_lock") == 1 else None


def _holder_record() -> dict:
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    argv = " ".join(["quadsweep", *sys.argv[1:]]) if sys.argv else "python"
    return {"quadsmc_lock": 1, "pid": os.getpid(), "host": socket.gethostname(), "since": now,
            "command": argv[:300], "temps": []}


def _remove_temp(p: Path) -> None:
    """A temporary file or directory a lock record names (a killed writer's)."""
    if not owned.TEMP_PATTERN.fullmatch(p.name):
        return
    try:
        st = os.lstat(p)
    except OSError:
        return
    if stat.S_ISDIR(st.st_mode):
        shutil.rmtree(p, ignore_errors=True)
    elif stat.S_ISREG(st.st_mode):
        with contextlib.suppress(OSError):
            os.unlink(p)


def temp_dir(out: Path, lock: "OutputLock") -> Path:
    """A new, empty temporary directory beside ``out``, recorded in ``lock``."""
    tmp = owned.temp_name(Path(out))
    lock.register(tmp, True)
    os.mkdir(tmp)
    return tmp


def install_dir(tmp: Path, out: Path, lock: "OutputLock") -> None:
    """Put the finished directory ``tmp`` at ``out``: an existing ``out``
    (which the caller proved quadsmc's, under ``lock``) is set aside, the new
    one renamed into place, the old one's recorded entries removed."""
    old = owned.temp_name(Path(out))
    lock.register(old, True)
    if os.path.lexists(out):
        os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        if os.path.lexists(old):
            os.rename(old, out)       # put the previous result back
        raise
    lock.register(tmp, False)
    if os.path.isdir(old) and not os.path.islink(old):
        left = owned.remove_owned_dir(old)
        if left:                      # pragma: no cover - checked under the lock just before
            os.rename(old, Path(out).with_name(Path(out).name + ".previous"))
    elif os.path.lexists(old):        # a result file of quadsmc's, replaced by a directory
        os.unlink(old)
    lock.register(old, False)


class OutputLock:
    """An exclusive, non-blocking OS lock on everything one output's writer
    writes: the output, its ``.parts`` companion, its figures and its
    temporary files.

    ``with OutputLock(out) as lock:`` creates missing parent directories
    (removed again on exit if still empty), takes the lock on
    ``.<name>.quadsmc-lock`` beside ``out`` (``X.parts`` shares ``X``'s) or
    raises a one-line :class:`UserError` naming the holder, and removes the
    temporary files a killed holder's record names. ``lock.register(path,
    add)`` records a temporary file while it exists (:class:`owned.OwnedWrite`
    takes it). A file at the lock's path that is not a quadsmc lock record is
    refused, never truncated. On exit the lock file is deleted, then the lock
    released.
    """

    def __init__(self, out: Path, option: str = "--out"):
        self.out = Path(out)
        self.option = option
        self.path = lock_path(self.out)
        self.created: list[Path] = []
        self.lock = None
        self.record = _holder_record()
        self._fd = None
        self._stale: dict = {}
        self._moved = False
        self._token = None

    def _stamp(self, fd: int) -> None:
        self._fd = fd
        try:
            self._moved = os.fstat(fd).st_ino != os.lstat(self.path).st_ino
        except OSError:
            self._moved = True
        if self._moved:
            return
        with contextlib.suppress(OSError, ValueError):
            size = os.fstat(fd).st_size
            if size:
                old = json.loads(os.pread(fd, min(size, 1 << 20), 0))
                self._stale = old if isinstance(old, dict) else {}
        self._write_record()

    def _write_record(self) -> None:
        with contextlib.suppress(OSError):
            data = json.dumps(self.record).encode()
            os.pwrite(self._fd, data, 0)
            os.ftruncate(self._fd, len(data))

    def register(self, path: Path, add: bool) -> None:
        """Record (or forget) a temporary file of this writer's."""
        p = str(Path(path).absolute())
        temps = self.record["temps"]
        if add:
            temps.append(p)
        elif p in temps:
            temps.remove(p)
        if self._fd is not None:
            self._write_record()

    def holder(self) -> str:
        info = lock_record(self.path) or {}
        try:
            return (f"pid {info['pid']} on {info['host']}, since {info['since']}: "
                    f"{info['command']}")
        except KeyError:
            return "a process that did not say who it is"

    def _busy(self) -> UserError:
        return UserError(f"{self.option} {self.out}: another quadsmc process is writing it "
                         f"({self.holder()}); wait for it to finish or choose another "
                         f"{self.option}")

    def __enter__(self):
        import filelock
        if os.path.lexists(self.path) and lock_record(self.path) is None:
            raise UserError(f"{self.option} {self.out}: {self.path} exists and is not a quadsmc "
                            "lock file; quadsmc neither uses nor removes it (move it away)")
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
            raise self._busy() from None
        except OSError as exc:
            self._undo_dirs()
            raise UserError(f"{self.option} {self.out}: cannot write there "
                            f"({exc.strerror or exc})") from None
        if self._moved:      # the file was unlinked by its last holder as we took it
            self._release()
            raise self._busy()
        for t in self._stale.get("temps", []) if isinstance(self._stale.get("temps"), list) else ():
            if isinstance(t, str):
                _remove_temp(Path(t))
        self._token = owned.current_register.set(self.register)
        return self

    def _undo_dirs(self):
        for d in reversed(self.created):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.created = []

    def _release(self):
        if self.lock is not None:
            with contextlib.suppress(Exception):
                self.lock.release()
            self.lock = None
        self._undo_dirs()          # only directories that stayed empty go

    def __exit__(self, *exc):
        if getattr(self, "_token", None) is not None:
            owned.current_register.reset(self._token)
            self._token = None
        if not self._moved:
            with contextlib.suppress(OSError):
                os.unlink(self.path)   # written last; a peer that opened it sees it unlinked
        self._release()
        return False
