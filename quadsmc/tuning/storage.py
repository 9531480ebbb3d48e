"""Where a tuning's study lives: an Optuna RDB storage (default: SQLite
``study.db`` in the output directory), so a rerun of the same command
continues it and several processes, on one host (SQLite) or many
(PostgreSQL/MySQL), share it. Every process claims a trial under a lock on
the SQLite file; a trial left running by a process that died is failed."""
from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import stat
import time
import warnings
from pathlib import Path

import quadsmc.results.files as result_files
from quadsmc.errors import UserError
from quadsmc.tuning.definition import TuneDef


def import_optuna():
    """Optuna, quiet; a clear UserError (exit code 2) when it is not installed."""
    try:
        import optuna
    except ImportError:
        raise UserError("quadsweep tune needs Optuna: pip install 'quadsmc[tune]' "
                        "(or pip install optuna)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def _mask(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - only for printing
        return url


def sqlite_path(url: str) -> Path | None:
    m = re.match(r"sqlite:///(.+)$", url)
    return Path(m.group(1)) if m and m.group(1) != ":memory:" else None


def open_storage(url: str):
    """An Optuna RDB storage, or a UserError (exit 2) naming the URL."""
    optuna = import_optuna()
    path = sqlite_path(url)
    if url.startswith("sqlite") and path is not None and not path.parent.is_dir():
        raise UserError(f"--storage {_mask(url)}: cannot open (no directory {path.parent})")
    kw = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    before = _sqlite_files(url)
    for attempt in range(3):
        try:
            # under the SQLite lock: two processes creating the tables at once collide
            with _claim_lock(url):
                st = optuna.storages.RDBStorage(url, engine_kwargs=kw)
                if url.startswith("sqlite"):
                    _sqlite_wal(st)
                return st
        except Exception as exc:  # sqlalchemy and drivers raise many kinds
            if "IntegrityError" in type(exc).__name__ + str(exc) and attempt < 2:
                time.sleep(1.0)   # another host created the schema meanwhile: retry
                continue
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            _remove_new_files(url, before)      # refused: its lock and database go too
            raise UserError(f"--storage {_mask(url)}: cannot open ({msg[:160]})") from None


def _sqlite_files(url: str) -> set[Path]:
    """The files of a SQLite storage (database, journals, claim lock) that exist now."""
    path = sqlite_path(url)
    if path is None:
        return set()
    return {p for p in (path, *(Path(f"{path}{s}") for s in ("-wal", "-shm", "-journal", ".lock")))
            if os.path.lexists(p)}


def _remove_new_files(url: str, before: set[Path]) -> None:
    """Remove the SQLite files this run created (a refused run leaves none)."""
    for p in _sqlite_files(url) - before:
        with contextlib.suppress(OSError):
            p.unlink()


def storage_error(exc: BaseException, url: str) -> UserError:
    """A storage failure (SQLite full or read-only, a database gone away) as one
    line naming the database and the reason; the finished trials stay."""
    from quadsmc.errors import disk_reason
    path = sqlite_path(url)
    where = str(path) if path is not None else f"--storage {_mask(url)}"
    cause: BaseException = exc
    while cause.__cause__ is not None or getattr(cause, "orig", None) is not None:
        cause = getattr(cause, "orig", None) or cause.__cause__ or cause
    reason = disk_reason(cause) if isinstance(cause, OSError) else \
        " ".join(str(cause).split())[:160] or type(cause).__name__
    return UserError(f"{where}: the study storage failed ({reason}); the finished trials are "
                     "kept: fix that (free some space, make it writable) and run the same "
                     "command again")


@contextlib.contextmanager
def _storage_errors(url: str):
    """Optuna's and SQLAlchemy's errors as :func:`storage_error`."""
    optuna = import_optuna()
    import sqlite3

    from sqlalchemy.exc import SQLAlchemyError
    try:
        yield
    except (optuna.exceptions.StorageInternalError, SQLAlchemyError, sqlite3.Error) as exc:
        raise storage_error(exc, url) from None


def _sqlite_wal(storage) -> None:
    """Write-ahead log, synced at checkpoints: a trial's few small transactions then
    cost well under a millisecond each instead of an fsync each (still safe for
    several processes of one host; a power cut can lose the last trials only)."""
    from sqlalchemy import event, text

    def pragmas(conn, _record):
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()
    event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()          # reconnect with the pragmas
    with storage.engine.connect() as c:
        c.execute(text("SELECT 1"))


@contextlib.contextmanager
def _claim_lock(url: str):
    """Serialise claiming trials between the processes sharing one SQLite file
    (they are on one host: SQLite over a network file system is unsafe)."""
    path = sqlite_path(url)
    if path is None:
        yield
        return
    import fcntl
    lock = f"{path}.lock"
    try:       # never through a link, never blocking on a FIFO put at its name
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0)
                     | getattr(os, "O_NONBLOCK", 0), 0o666)
    except OSError as exc:
        raise UserError(f"{lock}: cannot open the study's claim lock ({exc.strerror})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise UserError(f"{lock}: is not a regular file; quadsmc uses it as the study's claim "
                        "lock (move it away)")
    with os.fdopen(fd, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_stale_trials(study, optuna, locked: bool = False) -> int:
    """Mark FAIL the running trials of dead processes of this host (a killed run).
    Under the SQLite claim lock, a running trial without its process was killed
    in the middle of being claimed (live claims finish before the lock is let go)."""
    host = socket.gethostname()
    n = 0
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        proc = t.user_attrs.get("process")
        dead = (proc is None and locked) or (
            proc is not None and proc.get("host") == host and not _pid_alive(int(proc.get("pid", -1))))
        if dead:
            study.tell(t.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
            n += 1
    return n


def load_study(tdef: TuneDef, storage, optuna):
    """Create the study, or load it and check it holds this very definition."""
    dirs = [optuna.study.StudyDirection.MAXIMIZE if d == "maximize" else
            optuna.study.StudyDirection.MINIMIZE for d in tdef.directions]
    study = optuna.create_study(storage=storage, study_name=tdef.name, directions=dirs,
                                load_if_exists=True)
    stored = study.user_attrs.get("quadsmc_digest")
    if stored is None:
        study.set_user_attr("quadsmc_digest", tdef.digest)
        study.set_user_attr("quadsmc_definition", json.loads(result_files.dumps(tdef.to_dict())))
        # the objectives' names, so that Optuna's own tools (optuna-dashboard,
        # study.trials_dataframe) label the values
        study.set_metric_names([o.label for o in tdef.objectives])
    elif stored != tdef.digest:
        raise UserError(f"study '{tdef.name}' in this storage holds a different tuning definition "
                        "(parameters, scenarios, objectives, sampler or seed differ); "
                        "pass another --out or --storage")
    if [d.name.lower() for d in study.directions] != tdef.directions:
        raise UserError(f"study '{tdef.name}' in this storage has other objective directions")
    return study


def _close_storage(storage_obj) -> None:
    engine = getattr(storage_obj, "engine", None)
    if engine is not None:
        engine.dispose()


#: files SQLite and the claim lock make beside a study database
_SQLITE_COMPANIONS = ("-wal", "-shm", "-journal", ".lock")
