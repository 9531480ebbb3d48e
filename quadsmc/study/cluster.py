"""Scale-out: run a sweep's chunks as Dask tasks (``quadsweep ... --backend dask``).

Each task receives the sweep definition (a small dict) and one sample range,
rebuilds that range's parameter table on the worker, runs the compiled kernel on
it and returns the metric block. The client writes one Parquet part per finished
chunk, so a chunk Dask reruns after a worker died is still written once, and
``--resume`` skips the parts already on disk. The numba kernel is compiled (or
loaded from numba's on-disk cache) once per worker process, on its first task;
the varied values are drawn once per worker and kept for its later tasks.

Needs the optional extra: ``pip install 'quadsmc[dask]'``.
"""
from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
import struct
import time
from collections import OrderedDict

from quadsmc.errors import UserError
from quadsmc.limits import MAX_WORKERS, SCHEDULER_TIMEOUT, whole_number

__all__ = ["DaskExecutor", "require_distributed"]

#: worker-side cache: sweep digest -> (definition, varied values, base row)
_WORKER_CACHE: OrderedDict[str, tuple] = OrderedDict()
_WORKER_CACHE_SIZE = 4


def require_distributed():
    """Import ``distributed`` or say how to install it."""
    try:
        import distributed
    except ImportError:
        raise UserError("--backend dask needs Dask's distributed scheduler; install it with "
                        "pip install 'quadsmc[dask]'") from None
    return distributed


def run_chunk_task(sweep: dict, digest: str, a: int, b: int, n_threads: int | None):
    """One Dask task: metrics of samples [a, b) of the sweep ``sweep``."""
    from quadsmc.study.definition import SweepDef
    from quadsmc.study.sweep import compute_chunk
    entry = _WORKER_CACHE.get(digest)
    if entry is None:
        defn = SweepDef.from_dict(sweep)
        if defn.digest != digest:  # pragma: no cover - would mean a version skew
            raise RuntimeError("sweep definition changed in transit")
        values, row = defn.varied_values(), defn.base_row()
        # the whole study's option loops, as run_sweep passes them locally:
        # every chunk on this worker runs one compiled specialisation
        entry = (defn, values, row, defn.paths(values, row))
        _WORKER_CACHE[digest] = entry
        while len(_WORKER_CACHE) > _WORKER_CACHE_SIZE:
            _WORKER_CACHE.popitem(last=False)
    defn, values, row, paths = entry
    return a, b, compute_chunk(defn, values, row, a, b, n_threads, paths)


_ADDRESS = re.compile(r"(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")


def check_address(address) -> str:
    """A scheduler address ``[tcp|tls://]HOST:PORT``, or a one-line UserError."""
    m = _ADDRESS.fullmatch(str(address).strip()) if isinstance(address, str) else None
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise UserError(f"--scheduler {address}: not a scheduler address; expected "
                        "tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786")
    return address.strip() if m.group(1) else "tcp://" + address.strip()


@contextlib.contextmanager
def _quiet_logs():
    """Dask's own log lines (several per failed connection) are not ours to print."""
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    old = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, lv in zip(loggers, old):
            lg.setLevel(lv)


#: seconds kept back from SCHEDULER_TIMEOUT for printing the refusal and the
#: interpreter's exit (up to about a second on a busy machine)
_REPORT_ALLOWANCE = 2.0
#: bounds of a Dask handshake (58 bytes in one frame with distributed 2026.11)
_HANDSHAKE_MAX_BYTES = 1 << 16
_HANDSHAKE_MAX_FRAMES = 64


class _NoScheduler(Exception):
    """The address accepts connections but answers something else than a Dask
    handshake (``silent``: nothing at all by the deadline)."""

    def __init__(self, reason: str, silent: bool = False):
        super().__init__(reason)
        self.silent = silent


def _recv_exactly(sock, n: int, deadline: float, host, port) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _NoScheduler(f"{host}:{port} accepted the connection but sent "
                               + ("nothing" if not buf else "only part of a Dask handshake"),
                               silent=True)
        sock.settimeout(left)
        try:
            got = sock.recv(n - len(buf))
        except TimeoutError:
            continue
        if not got:
            raise _NoScheduler(f"{host}:{port} accepted the connection and closed it "
                               "without a Dask handshake")
        buf += got
    return bytes(buf)


def _check_handshake(host, port: int, deadline: float, tcp: bool = True) -> None:
    """Connect to ``host:port`` and, for plain TCP, read the handshake a Dask
    server sends unasked, before ``deadline`` (``time.monotonic()``).

    Dask's TCP framing (``distributed.comm.tcp``): an 8-byte length, then that
    many bytes holding an 8-byte frame count and one 8-byte length per frame.
    A handshake is a few small frames; what is not (an HTTP reply, random
    bytes) is refused here, before Dask's reader would allocate whatever length
    the garbage names. OSError: the connection itself failed."""
    left = max(deadline - time.monotonic(), 0.1)
    with socket.create_connection((host, port), timeout=left) as sock:
        if not tcp:
            return
        garbage = _NoScheduler(f"{host}:{port} answered, but not in Dask's protocol")
        (total,) = struct.unpack("Q", _recv_exactly(sock, 8, deadline, host, port))
        if not 16 <= total <= _HANDSHAKE_MAX_BYTES:
            raise garbage
        body = _recv_exactly(sock, total, deadline, host, port)
        (frames,) = struct.unpack_from("Q", body)
        header = 8 * (1 + frames)
        if not 1 <= frames <= _HANDSHAKE_MAX_FRAMES or header > total:
            raise garbage
        # a frame too large for the first read follows it on the wire (its length
        # is listed, its bytes are not among these)
        if sum(struct.unpack_from(f"{frames}Q", body, 8)) < total - header:
            raise garbage


def _worker_pid():
    return os.getpid()


class DaskExecutor:
    """An executor for :func:`quadsmc.study.sweep.run_sweep` on a Dask cluster.

    Parameters
    ----------
    defn : the sweep (its dict form is what tasks receive).
    scheduler : address of an existing scheduler (``tcp://host:8786``), or
        None for a ``distributed.LocalCluster`` of ``workers`` processes.
    workers : number of local worker processes (one thread each).
    retries : reruns of a chunk whose task raised (a dead worker's tasks are
        rescheduled by Dask itself).
    n_threads : numba threads inside each task (default 1: one per worker).
    started : ``time.monotonic()`` from which ``SCHEDULER_TIMEOUT`` counts
        (default: when :meth:`start` connects); the CLI passes its own start,
        so that a refused ``--scheduler`` takes at most that long in all.
    """

    def __init__(self, defn, scheduler: str | None = None, workers: int | None = None,
                 retries: int = 3, n_threads: int | None = 1, started: float | None = None):
        self.distributed = require_distributed()
        if scheduler is not None and workers is not None:
            raise UserError("--scheduler and --workers: give one (an existing cluster, "
                            "or the size of a local one)")
        if workers is not None:
            workers = whole_number("--workers", workers, 1, MAX_WORKERS)
        self.defn = defn
        self.scheduler = check_address(scheduler) if scheduler is not None else None
        self.address = scheduler
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self.retries = retries
        self.n_threads = n_threads
        self.started = started
        self.client = None
        self.cluster = None

    def start(self):
        """Connect (or start the local cluster) before the sweep writes anything;
        a scheduler that does not answer within ``SCHEDULER_TIMEOUT`` s is one line."""
        if self.client is not None:
            return
        d = self.distributed
        if self.scheduler is not None:
            self.client = self._client_within_timeout()
            try:
                self._check_workers()
            except BaseException:
                self.close()
                raise
        else:
            self.cluster = d.LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                          processes=True, dashboard_address=None,
                                          silence_logs=40)
            # not the process's default client: a library call must not change
            # what a user's own dask.compute() talks to
            self.client = d.Client(self.cluster, set_as_default=False)

    _connect = start

    def _client_within_timeout(self):
        """A Client of ``self.scheduler``, or a one-line UserError at most
        ``SCHEDULER_TIMEOUT`` s after ``self.started`` (less the time the caller
        needs to print it and exit, ``_REPORT_ALLOWANCE``).

        A plain socket checks first that a Dask server is there, before Dask's
        client touches the address: Dask's connect timeout does not bound a
        server that answers garbage, and a Client whose construction failed
        prints a traceback from ``Client.__del__`` at interpreter exit. A Dask
        server speaks first (its handshake, :func:`_check_handshake`): a
        closed port, or a server that answers something else, is refused at
        once, and one that says nothing (an HTTP server waits for a request)
        at the deadline, in each case without a Client being made."""
        import threading
        m = _ADDRESS.fullmatch(self.scheduler)
        scheme, host, port = m.group(1), m.group(2).strip("[]"), int(m.group(3))
        where = f"--scheduler {self.address}"
        limit = f"{SCHEDULER_TIMEOUT:g} s"
        t0 = self.started if self.started is not None else time.monotonic()
        deadline = t0 + SCHEDULER_TIMEOUT - _REPORT_ALLOWANCE
        try:
            # a TLS server waits for the client's hello: only the port is checked
            _check_handshake(host, port, deadline, tcp=scheme != "tls")
        except _NoScheduler as exc:
            what = f"no Dask scheduler answered within {limit}" if exc.silent else "not a Dask scheduler"
            raise UserError(f"{where}: {what} ({exc})") from None
        except OSError as exc:
            raise UserError(f"{where}: cannot connect ({exc.strerror or exc})") from None
        box = {}

        def connect(timeout):
            try:
                with _quiet_logs():
                    box["client"] = self.distributed.Client(
                        self.scheduler, timeout=f"{timeout:.3f}s", set_as_default=False)
            except BaseException as exc:  # OSError, TimeoutError, CommClosedError, ...
                box["error"] = exc
        left = max(deadline - time.monotonic(), 0.1)
        t = threading.Thread(target=connect, args=(left,), name="quadsmc-connect", daemon=True)
        t.start()
        t.join(left)
        if "client" in box:
            return box["client"]
        err = box.get("error")
        reason = (" ".join(str(err).split())[:160] or type(err).__name__) if err is not None \
            else f"{host}:{port} accepted the connection but the Dask handshake did not finish"
        raise UserError(f"{where}: no Dask scheduler answered within {limit} ({reason})")

    def _check_workers(self):
        """Every worker already connected imports this version of quadsmc, or a
        one-line UserError. A worker that cannot unpickle a chunk's task dies
        (the task arrives in the scheduler's stream), so without this a sweep
        would wait for ever on a cluster of such workers; another version
        could compute other numbers. Workers that join later are not checked."""
        from quadsmc._version import __version__
        # the function sent must unpickle without quadsmc, and what it returns
        # must pickle: a builtin evaluating the import, not a function of ours
        with _quiet_logs():
            found = self.client.run(eval, "__import__('quadsmc').__version__", on_error="return")
        for worker, got in sorted(found.items()):
            if isinstance(got, BaseException):
                why = " ".join(f"{type(got).__name__}: {got}".split())[:160]
                raise UserError(f"--scheduler {self.address}: worker {worker} cannot import "
                                f"quadsmc ({why}); every worker needs quadsmc {__version__} "
                                "installed in its Python environment (docs/cluster.md)")
            if got != __version__:
                raise UserError(f"--scheduler {self.address}: worker {worker} runs quadsmc "
                                f"{got}, this is {__version__}; every worker needs the same "
                                "version (docs/cluster.md)")

    def worker_pids(self) -> dict:
        """Worker address -> process id (for tests and diagnostics)."""
        assert self.client is not None, "start() first"
        return self.client.run(_worker_pid)

    def close(self):
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def __call__(self, todo, compute):
        """Submit every chunk; yield ``(a, b, metrics)`` as they finish."""
        self.start()
        try:
            sweep, digest = self.defn.to_dict(), self.defn.digest
            futures = [self.client.submit(run_chunk_task, sweep, digest, a, b, self.n_threads,
                                          key=f"quadsmc-{digest}-{a}-{b}", retries=self.retries,
                                          pure=False)
                       for a, b in todo]
            # this client's loop: as_completed would otherwise look for the
            # process's default client, and this one is not (see start)
            with _client_warnings_held():
                for fut in self.distributed.as_completed(futures, loop=self.client.loop):
                    yield fut.result()
        finally:
            self.close()


@contextlib.contextmanager
def _client_warnings_held():
    """While the chunks run, Dask's client says what it does about a lost
    worker ("Couldn't gather 1 keys, rescheduling") at WARNING on stderr: it
    recovers by itself (the chunk reruns, the result is the same), and a
    chunk that cannot be recovered reaches the sweep as an error, said in one
    line. Its errors still print."""
    lg = logging.getLogger("distributed.client")
    old = lg.level
    lg.setLevel(max(old, logging.ERROR))
    try:
        yield
    finally:
        lg.setLevel(old)
