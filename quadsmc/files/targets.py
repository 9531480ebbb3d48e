"""Where quadsmc writes, what it may replace, and the lock on an output being
written (docs/data-safety.md).

* An input must be a regular file or a directory: a FIFO or a device would
  block, or never end.
* An output is never the current directory or a parent of it, a symbolic
  link, a device, a FIFO or a socket.
* An existing output is replaced (with ``--overwrite``) only when quadsmc can
  prove it wrote it and nobody changed it since: a file whose write token
  still matches, or a directory whose manifest is quadsmc's and which holds
  nothing its records do not prove quadsmc's (:mod:`quadsmc.files.owned`). A copy a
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

import quadsmc.files.nesting as nesting
import quadsmc.files.owned as owned
from quadsmc.errors import UserError

#: the longest output name: a file system's 255 bytes less what quadsmc adds
#: for its lock, its parts directory and its temporary files
MAX_NAME_BYTES = 200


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

    from quadsmc.limits import MAX_SWEEP_FILE_BYTES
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
    assert data is not None     # _check_nesting refused a file tomllib could not recurse into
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
    or directory) and nobody changed it since (:mod:`quadsmc.files.owned`);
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
    for p in paths:
        if len(p.name.encode(errors="surrogateescape")) > MAX_NAME_BYTES:
            raise UserError(f"{option} {out}: the name {p.name[:40]}... is "
                            f"{len(p.name.encode(errors='surrogateescape'))} bytes; at most "
                            f"{MAX_NAME_BYTES} (room for the names quadsmc derives from it)")
    lock = lock_path(out)
    if os.path.lexists(lock) and _held_by_someone(lock):
        raise OutputLock(out, option)._busy()      # say who, before what their run holds
    if os.path.lexists(lock) and lock_record(lock) is None:
        raise UserError(f"{option} {out}: {lock} exists and is not a quadsmc lock file; quadsmc "
                        "neither uses nor removes it (move it away)")
    existing = [p for p in paths if os.path.lexists(p)]
    for p in existing:
        # a resume continues a parts directory and replaces the file merged from it:
        # both must still be quadsmc's; what a user put inside is left alone
        if resume and p != out and os.path.isdir(p):
            _, why = owned.read_manifest(p)
        else:      # a killed writer's temporary files go under the lock, by its record
            why = not_ours(p, allow=owned.TEMP_PATTERN.fullmatch)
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


#: what :func:`lock_record` returns for an empty file at a lock's path
EMPTY = {"empty": True}


def lock_record(path: Path) -> dict | None:
    """The record in a quadsmc lock file (:data:`EMPTY` for an empty file,
    which may be one another process is just making), or None if ``path`` is
    not a quadsmc lock file: not a regular file, more than one link to it, or
    a record that names another file (a copy of a lock file is not a lock)."""
    try:
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            return None
        if st.st_size == 0:
            return EMPTY
        if st.st_size > 1 << 20:
            return None
        rec = nesting.json_loads(Path(path).read_bytes())
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("quadsmc_lock") != 1 or rec.get("ino") != st.st_ino:
        return None
    return rec


#: the lock files this process holds (its own lock is no other writer's)
_HELD: set = set()


def _held_by_someone(path: Path) -> bool:
    """Does another process hold an OS lock on the regular file at ``path``?"""
    import fcntl
    if os.path.abspath(path) in _HELD or not os.path.isfile(path) or os.path.islink(path):
        return False
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def _holder_record() -> dict:
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    argv = " ".join(["quadsweep", *sys.argv[1:]]) if sys.argv else "python"
    return {"quadsmc_lock": 1, "pid": os.getpid(), "host": socket.gethostname(), "since": now,
            "command": argv[:300], "temps": []}


def _remove_temp(lock: Path, rel) -> None:
    """A temporary file or directory a killed writer's lock record names:
    only one of quadsmc's temporary names, beside the lock or in the output's
    own directory (``X`` or ``X.parts``), never anywhere else."""
    if not isinstance(rel, str) or os.path.isabs(rel):
        return
    parts = Path(rel).parts
    key = lock.name[1:-len(".quadsmc-lock")]
    if not (len(parts) == 1 or (len(parts) == 2 and parts[0] in (key, key + ".parts"))):
        return
    p = lock.parent.joinpath(*parts)
    if not owned.TEMP_PATTERN.fullmatch(p.name) or os.path.islink(p.parent):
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


def temp_dir(out: Path, lock: OutputLock | None = None) -> Path:
    """A new, empty temporary directory beside ``out``, recorded in ``lock``
    (default: the innermost output lock)."""
    tmp = owned.temp_name(Path(out))
    register = lock.register if lock is not None else owned.current_register.get()
    if register is not None:
        register(tmp, True)
    os.mkdir(tmp)
    return tmp


def publish(drawn: list[Path], dest: Path, overwrite: bool = True) -> list[Path]:
    """Move files drawn in a temporary directory to ``dest``, each under its
    own name: every target is checked first (a file there must be one quadsmc
    can prove it wrote, never a link or a user's, and is replaced only with
    ``overwrite``), so that a refusal writes nothing; then each is put in
    place. Returns the new paths."""
    targets = [Path(dest) / Path(p).name for p in drawn]
    for t in targets:
        if os.path.islink(t):
            raise UserError(f"{t}: is a symbolic link; quadsmc neither writes through nor "
                            "replaces links (move it away)")
        if os.path.lexists(t):
            why = owned.file_problem(t)
            if why:
                raise UserError(f"{t}: exists and {why}; quadsmc replaces only what it can "
                                "prove it wrote (move it away)")
    present = [t for t in targets if os.path.lexists(t)]   # all quadsmc's, checked above
    if present and not overwrite:
        raise UserError(f"{present[0]}: exists; pass --overwrite to replace it")
    for p, t in zip(drawn, targets):
        owned.install(Path(p), t)
    return targets


def install_dir(tmp: Path, out: Path, lock: OutputLock) -> None:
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
        if left:      # a file put there since the check, just before: kept, under a new name
            keep = Path(out).with_name(f"{Path(out).name}.kept-{os.getpid()}")
            if not os.path.lexists(keep):
                os.rename(old, keep)
                import warnings
                warnings.warn(f"{keep}: the previous {out}, kept because it holds "
                              f"{', '.join(left[:3])}, which quadsmc did not write", stacklevel=2)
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
        self._fd: int | None = None
        self._stale: dict = {}
        self._moved = False
        self._token: str | None = None

    def _stamp(self, fd: int) -> None:
        self._fd = fd
        try:
            fst = os.fstat(fd)
            self._moved = fst.st_ino != os.lstat(self.path).st_ino or fst.st_nlink != 1
        except OSError:
            self._moved = True
        if self._moved:
            return
        self.record["ino"] = fst.st_ino
        old = lock_record(self.path)      # a killed holder's, if any
        self._stale = old if old is not None and old is not EMPTY else {}
        self._write_record()

    def _write_record(self) -> None:
        if self._fd is None:          # not stamped yet: nothing to write into
            return
        with contextlib.suppress(OSError):
            data = json.dumps(self.record).encode()
            os.pwrite(self._fd, data, 0)
            os.ftruncate(self._fd, len(data))

    def register(self, path: Path, add: bool) -> None:
        """Record (or forget) a temporary file of this writer's (by its path
        from the lock's directory)."""
        p = os.path.relpath(Path(path).absolute(), self.path.parent.absolute())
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
        if os.path.lexists(self.path):
            rec = lock_record(self.path)
            if rec is EMPTY and _held_by_someone(self.path):
                raise self._busy()
            if rec is None or rec is EMPTY:
                raise UserError(f"{self.option} {self.out}: {self.path} exists and is not a "
                                "quadsmc lock file; quadsmc neither uses nor removes it "
                                "(move it away)")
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
        temps = self._stale.get("temps")
        for t in temps if isinstance(temps, list) else ():
            _remove_temp(self.path, t)
        self._token = owned.current_register.set(self.register)
        _HELD.add(os.path.abspath(self.path))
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
        _HELD.discard(os.path.abspath(self.path))
        if getattr(self, "_token", None) is not None:
            owned.current_register.reset(self._token)
            self._token = None
        if not self._moved and self._fd is not None:
            with contextlib.suppress(OSError):
                # only the file this process locked, never one put at its name since
                if os.lstat(self.path).st_ino == os.fstat(self._fd).st_ino:
                    os.unlink(self.path)   # a peer that opened it sees it unlinked
        self._release()
        return False
