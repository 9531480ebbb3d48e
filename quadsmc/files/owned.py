"""What quadsmc wrote, and how it proves it (docs/data-safety.md).

quadsmc deletes, replaces or writes into only what it can show it created.
Two records make that provable, and a copy reproduces neither:

* **A file's write token.** Every file quadsmc writes carries, inside it, the
  token ``quadsmc-written:<inode>:<mtime_ns>``: the inode number of the file
  as it was created, and the modification time quadsmc gave it when it
  finished writing (whole even seconds, so that coarse file-system clocks keep
  it). A file is quadsmc's while both still match what ``lstat`` says: a copy
  (``cp``, ``cp -p``, a program that reads and rewrites the file, a filtered
  copy through pyarrow) lives in another inode; a file edited in place has a
  new mtime. Moving it with ``mv`` keeps both, and keeps it quadsmc's. Where
  the token lives depends on the format: Parquet key-value metadata
  (``quadsmc_written``), PNG text, SVG metadata, an HTML ``<meta>``, a TOML
  comment.
* **A directory's manifest.** A directory quadsmc fills (a ``simulate`` or
  ``tune`` output, a sweep's ``.parts`` or dataset directory) holds
  ``_quadsmc.json``, written with a token of its own, recording the
  directory's inode and, per file quadsmc put there, its size and SHA-256
  (an SQLite database, which changes in place, by its inode). A sweep adds
  its parts to an append-only journal, ``_quadsmc.log``, one JSON line per
  part (the manifest records the journal's inode). A copied directory has a
  new inode; a file the user put there is in no record; a file that changed
  no longer matches its hash.

Deleting an owned directory removes only the entries recorded there whose
content still matches, then the records, then the directory if it is empty.

Temporary files are named ``.<name>.quadsmc-tmp-<pid>-<random>``, created
exclusively (``O_EXCL | O_NOFOLLOW``, never through a link), and renamed over
their target: nothing is ever written through a symbolic link. The process
that made one removes it; one left by a killed process is named in that
process's lock record (:mod:`quadsmc.files.targets`) and removed by the next holder
of the lock.
"""
from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import os
import re
import secrets
import stat
import time
from pathlib import Path

import quadsmc.files.nesting as nesting

META_KEY = b"quadsmc"               # Parquet key-value metadata: what the file holds
TOKEN_KEY = b"quadsmc_written"      # Parquet key-value metadata: the write token
MANIFEST = "_quadsmc.json"
JOURNAL = "_quadsmc.log"
_TOKEN = re.compile(rb"quadsmc-written:(\d+):(\d+);")
#: how far into a non-Parquet file the token is looked for (PNG text chunks,
#: SVG metadata and HTML heads come before the content)
_TOKEN_SPAN = 1 << 16

#: a sweep's part file, as a journal records it: samples [a, b) of the study
PART_NAME = re.compile(r"part-(\d{9})-(\d{9})\.parquet")


def is_part_name(name: str) -> bool:
    return PART_NAME.fullmatch(name) is not None


#: the innermost output lock's ``register`` (quadsmc.files.targets.OutputLock sets it):
#: a temporary file made without an explicit ``register`` is recorded there
current_register: contextvars.ContextVar = contextvars.ContextVar("quadsmc_register",
                                                                  default=None)


def token_text(ino: int, mtime_ns: int) -> str:
    return f"quadsmc-written:{ino}:{mtime_ns};"   # the ; ends it: bytes after it may be digits


def _finish_time() -> int:
    """The mtime quadsmc gives a file it writes: now, to the microsecond (so
    that a file system that keeps microseconds keeps it exactly)."""
    return time.time_ns() // 1000 * 1000


#: how long after its recorded mtime a file quadsmc wrote may have had its
#: status changed (``st_ctime``: the rename that put it in place). ``cp -p``
#: keeps a file's mtime, and after ``rm`` a restored copy may even get the
#: same inode, but its ctime is when the copy was made; ``mv``, ``ln`` and
#: ``chmod`` move ctime too, so a file they touched is no longer provably
#: quadsmc's (a refusal, never a loss).
CTIME_SLACK_NS = 300_000_000_000


def temp_name(target: Path) -> Path:
    """A temporary name beside ``target`` that no user file has by accident."""
    return target.with_name(f".{target.name}.quadsmc-tmp-{os.getpid()}-{secrets.token_hex(6)}")


TEMP_PATTERN = re.compile(r"\..+\.quadsmc-tmp-\d+-[0-9a-f]{12}")


def _no_replace(target: Path, why) -> None:
    from quadsmc.errors import UserError
    raise UserError(f"{target}: {why} while quadsmc was writing it; it was left as it is and "
                    "the new file not written (move it away and run again)")


def install(tmp: Path, target: Path, may_replace=None) -> None:
    """Give the finished file ``tmp`` the name ``target``: without replacing
    anything if ``target`` is absent (a hard link, then ``tmp`` is unlinked
    by the caller), else only if ``may_replace(target)`` (default: its write
    record still matches) says nothing against it. A link at ``target`` is
    replaced, never followed."""
    may_replace = may_replace if may_replace is not None else file_problem
    if not os.path.lexists(target):
        try:
            os.link(tmp, target)          # fails if a file appeared meanwhile
            os.unlink(tmp)
            return
        except FileExistsError:
            _no_replace(target, "appeared")
        except OSError:                   # no hard links here: rename
            pass
    elif not os.path.islink(target):
        why = may_replace(target)
        if why:
            _no_replace(target, f"changed ({why})")
    os.replace(tmp, target)


class OwnedWrite:
    """Write one file atomically with its write token.

    ``with OwnedWrite(target) as w:`` creates a temporary file beside
    ``target`` exclusively (never through a link), and gives ``w.fh``
    (binary, open for writing) and ``w.token`` (the text to embed;
    ``w.retoken()`` gives a fresh one for a token written last, as a Parquet
    footer is). On a clean exit the file gets the mtime its token names and
    takes its name: without replacing anything if ``target`` is absent (a
    hard link, so a file that appeared meanwhile is never replaced), else
    only if ``may_replace(target)`` (default: its own write record still
    matches) says nothing against it; a link at ``target`` is replaced, never
    followed. On an exception it is removed. ``on_finished(tmp)`` runs on the
    finished temporary file before it takes its name. ``register(path, add)``
    records the temporary name while it exists (the output lock's record, so
    that a killed writer's leftovers can be removed by the next one); by
    default, the innermost output lock's.
    """

    def __init__(self, target, register=None, on_finished=None, may_replace=None):
        self.target = Path(target)
        self.register = register if register is not None else current_register.get()
        self.on_finished = on_finished
        self.may_replace = may_replace if may_replace is not None else file_problem
        self.tmp = temp_name(self.target)
        self.fh = None

    def __enter__(self):
        if self.register is not None:
            self.register(self.tmp, True)

        def opener(path, flags):          # "x": O_CREAT | O_EXCL; never through a link
            return os.open(path, flags | getattr(os, "O_NOFOLLOW", 0), 0o666)
        try:
            self.fh = open(self.tmp, "xb", opener=opener)
        except BaseException:
            if self.register is not None:
                self.register(self.tmp, False)
            raise
        self.ino = os.fstat(self.fh.fileno()).st_ino
        self.retoken()
        return self

    def retoken(self) -> str:
        """A token naming now as the file's mtime (for a token written last)."""
        self.mtime_ns = _finish_time()
        self.token = token_text(self.ino, self.mtime_ns)
        return self.token

    def _install(self) -> None:
        install(self.tmp, self.target, self.may_replace)

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self.fh.flush()
                os.utime(self.fh.fileno(), ns=(self.mtime_ns, self.mtime_ns))
                self.fh.close()
                if self.on_finished is not None:
                    self.on_finished(self.tmp)
                self._install()
        finally:
            if not self.fh.closed:
                with contextlib.suppress(OSError):
                    self.fh.close()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.tmp)
            if self.register is not None:
                self.register(self.tmp, False)
        return False


def write_bytes(target, data: bytes, register=None, may_replace=None) -> Path:
    """``data`` (which carries no token) written atomically to ``target``: a
    file inside an owned directory, whose manifest records it, or one whose
    caller proves it otherwise (``may_replace``, see :class:`OwnedWrite`)."""
    with OwnedWrite(target, register, may_replace=may_replace) as w:
        w.fh.write(data)
    return Path(target)


def write_text_with_token(target, make_text, register=None, may_replace=None) -> Path:
    """``make_text(token)`` written atomically to ``target`` as UTF-8."""
    with OwnedWrite(target, register, may_replace=may_replace) as w:
        w.fh.write(make_text(w.token).encode("utf-8"))
    return Path(target)


def _parquet_token(path: Path) -> bytes | None:
    """The token in a Parquet file's key-value metadata (the footer's, which
    also holds what was added after the schema, as a merge's token is)."""
    import pyarrow.parquet as pq
    try:
        return (pq.ParquetFile(path).metadata.metadata or {}).get(TOKEN_KEY)
    except Exception:  # pyarrow raises several types for a file that is not Parquet
        return None


def read_token(path) -> tuple[int, int] | None:
    """The (inode, mtime_ns) a file's write token names, or None."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(_TOKEN_SPAN)
    except OSError:
        return None
    raw = _parquet_token(path) if head[:4] == b"PAR1" else head
    m = _TOKEN.search(raw or b"")
    return (int(m.group(1)), int(m.group(2))) if m else None


def file_problem(path) -> str | None:
    """None if ``path`` is a regular file quadsmc wrote and nobody changed
    since; otherwise why it is not provably quadsmc's."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if st.st_nlink != 1:
        return "has another hard link to it (a file quadsmc wrote has one name)"
    tok = read_token(path)
    if tok is None:
        return "carries no quadsmc write record"
    if tok != (st.st_ino, st.st_mtime_ns):
        return ("is a copy of a quadsmc file, or was changed after quadsmc wrote it "
                "(its write record no longer matches)")
    if not -2_000_000_000 <= st.st_ctime_ns - tok[1] <= CTIME_SLACK_NS:
        return ("was moved, linked, restored from a copy or changed after quadsmc wrote it "
                "(its status changed after its write record)")
    return None


def sha256_of(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_entry(path) -> dict:
    """A manifest's record of one file: its size and SHA-256 (a directory
    with a manifest of its own: ``{"dir": true}``)."""
    st = os.lstat(path)
    if stat.S_ISDIR(st.st_mode):
        return {"dir": True}
    return {"size": st.st_size, "sha256": sha256_of(path)}


def inode_entry(path) -> dict:
    """A manifest's record of a file that changes in place (a database)."""
    return {"ino": os.lstat(path).st_ino}


def entry_matches(path, entry) -> bool:
    """Is ``path`` (a regular file, not a link) the one ``entry`` records?"""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    if not isinstance(entry, dict):
        return False
    if entry.get("dir"):                   # a directory with a manifest of its own
        if not stat.S_ISDIR(st.st_mode):
            return False
        rec, _ = read_manifest(path)
        return rec is not None and not foreign_entries(path, rec)
    if not stat.S_ISREG(st.st_mode):
        return False
    if "ino" in entry:                     # a database: changes in place
        return st.st_ino == entry["ino"]
    return st.st_size == entry.get("size") and sha256_of(path) == entry.get("sha256")


# ---------------------------------------------------------------------------
# directories
# ---------------------------------------------------------------------------
def write_manifest(directory, body: dict, files: dict | None = None, register=None,
                   journal: bool = False) -> None:
    """(Re)write ``directory``'s manifest: ``body`` plus the records quadsmc
    keeps (the directory's inode, the journal's, the files)."""
    directory = Path(directory)
    rec = dict(body)
    rec["files"] = dict(files or {})
    rec["directory_ino"] = os.lstat(directory).st_ino
    if journal:
        jpath = directory / JOURNAL
        if not os.path.lexists(jpath):
            fd = os.open(jpath, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                         0o666)
            os.close(fd)
        rec["journal_ino"] = os.lstat(jpath).st_ino

    def text(token):
        return json.dumps({**rec, "written": token}, indent=1, default=_json_default) + "\n"
    write_text_with_token(directory / MANIFEST, text, register)


def _json_default(x):
    import numpy as np
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x).__name__)


def load_records(directory) -> tuple[dict | None, str | None]:
    """(manifest, None), or (None, why not), read for what it says: whoever
    owns the directory. Reading a result needs its records' hashes, not its
    ownership (a copied parts directory reads like the original)."""
    mpath = Path(directory) / MANIFEST
    try:
        st = os.lstat(mpath)
        if not stat.S_ISREG(st.st_mode):
            return None, f"its {MANIFEST} is not a regular file"
        if st.st_size > 64 << 20:
            return None, f"its {MANIFEST} is too large to be a quadsmc manifest"
        rec = nesting.json_loads(mpath.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, f"has no quadsmc manifest ({MANIFEST})"
    except (OSError, ValueError, RecursionError) as exc:
        return None, f"its {MANIFEST} is unreadable ({type(exc).__name__})"
    if not isinstance(rec, dict) or not isinstance(rec.get("files"), dict):
        return None, f"its {MANIFEST} is not a quadsmc manifest"
    return rec, None


def read_manifest(directory) -> tuple[dict | None, str | None]:
    """(manifest, None) if ``directory`` is one quadsmc made and its manifest
    is quadsmc's, unchanged; else (None, why not)."""
    directory = Path(directory)
    mpath = directory / MANIFEST
    if not os.path.lexists(mpath):
        return None, f"has no quadsmc manifest ({MANIFEST})"
    why = file_problem(mpath)
    if why:
        return None, f"its {MANIFEST} {why}"
    rec, why = load_records(directory)
    if rec is None:
        return None, why
    try:
        if os.lstat(directory).st_ino != rec.get("directory_ino"):
            return None, "is a copy of a quadsmc directory (its manifest names another directory)"
        if "journal_ino" in rec:
            jst = os.lstat(directory / JOURNAL)
            if not stat.S_ISREG(jst.st_mode) or jst.st_ino != rec["journal_ino"]:
                return None, f"its {JOURNAL} is not the one quadsmc made"
    except OSError:
        return None, f"its {JOURNAL} is missing"
    return rec, None


def journal_append(directory, record: dict) -> None:
    """One JSON line appended to the directory's journal (made by write_manifest)."""
    line = (json.dumps(record, separators=(",", ":"), default=_json_default) + "\n").encode()
    fd = os.open(Path(directory) / JOURNAL, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0))
    try:
        view = memoryview(line)
        while view:                    # a short write (a full disk) must not tear the line
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def journal_entries(directory) -> dict[str, dict]:
    """{file name: its newest record} from the journal ("file" lines); a torn
    last line (a writer killed mid-append) is ignored."""
    out: dict[str, dict] = {}
    path = Path(directory) / JOURNAL
    try:
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode) or st.st_size > 256 << 20:
            return out                 # not a journal quadsmc could have written
        data = path.read_bytes()
    except OSError:
        return out
    for raw in data.splitlines():
        try:
            rec = nesting.json_loads(raw)
        except ValueError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("file"), str):
            if rec.get("removed"):
                out.pop(rec["file"], None)
            else:
                out[rec["file"]] = rec
    return out


def _plain_name(name) -> bool:
    """A file name inside the directory itself: no path, no '.' or '..'."""
    return isinstance(name, str) and name not in ("", ".", "..") and "/" not in name \
        and "\0" not in name and (os.altsep is None or os.altsep not in name)


def recorded_files(directory, rec: dict) -> dict[str, dict]:
    """Every file the directory's records name: the manifest's and the
    journal's (parts only there). A record is honoured only for a plain name
    inside the directory, and one by inode alone only for a study database."""
    files = dict(rec.get("files", {}))
    if "journal_ino" in rec:
        files.update({n: e for n, e in journal_entries(directory).items() if is_part_name(n)})
    return {n: e for n, e in files.items() if _plain_name(n) and isinstance(e, dict)
            and ("ino" not in e or n.endswith(".db"))}


def foreign_entries(directory, rec: dict, allow=None) -> list[str]:
    """Names in ``directory`` that no record proves quadsmc's (``allow(name)``
    admits names the caller vouches for, e.g. its own live temporary files)."""
    files = recorded_files(directory, rec)
    own = {MANIFEST, JOURNAL} if "journal_ino" in rec else {MANIFEST}
    bad = []
    with os.scandir(directory) as it:
        for e in it:
            if e.name in own or (allow is not None and allow(e.name)):
                continue
            if e.name not in files or not entry_matches(Path(directory) / e.name, files[e.name]):
                bad.append(e.name)
    return sorted(bad)


def remove_owned_dir(directory, rec: dict | None = None) -> list[str]:
    """Remove what the records prove quadsmc's, then the records, then the
    directory if nothing else is left. Returns the names left behind."""
    directory = Path(directory)
    if rec is None:
        rec, why = read_manifest(directory)
        if rec is None:
            return sorted(os.listdir(directory))
    files = recorded_files(directory, rec)
    for name, entry in files.items():
        p = directory / name
        if entry_matches(p, entry):
            if isinstance(entry, dict) and entry.get("dir"):
                remove_owned_dir(p)
            else:
                os.unlink(p)
    left = [n for n in os.listdir(directory) if n not in (MANIFEST, JOURNAL)]
    for n in (JOURNAL, MANIFEST):      # quadsmc's records go too; what is left is not its
        with contextlib.suppress(FileNotFoundError):
            os.unlink(directory / n)
    if not left:
        with contextlib.suppress(OSError):
            os.rmdir(directory)
    return sorted(left)
