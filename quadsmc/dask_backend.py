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

import os
from collections import OrderedDict

from .errors import UserError

__all__ = ["DaskExecutor", "require_distributed"]

#: worker-side cache: sweep digest -> (definition, varied values, base row)
_WORKER_CACHE: "OrderedDict[str, tuple]" = OrderedDict()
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
    from .sweep import SweepDef, compute_chunk
    entry = _WORKER_CACHE.get(digest)
    if entry is None:
        defn = SweepDef.from_dict(sweep)
        if defn.digest != digest:  # pragma: no cover - would mean a version skew
            raise RuntimeError("sweep definition changed in transit")
        entry = (defn, defn.varied_values(), defn.base_row())
        _WORKER_CACHE[digest] = entry
        while len(_WORKER_CACHE) > _WORKER_CACHE_SIZE:
            _WORKER_CACHE.popitem(last=False)
    defn, values, row = entry
    return a, b, compute_chunk(defn, values, row, a, b, n_threads)


def _worker_pid():
    return os.getpid()


class DaskExecutor:
    """An executor for :func:`quadsmc.sweep.run_sweep` on a Dask cluster.

    Parameters
    ----------
    defn : the sweep (its dict form is what tasks receive).
    scheduler : address of an existing scheduler (``tcp://host:8786``), or
        None for a ``distributed.LocalCluster`` of ``workers`` processes.
    workers : number of local worker processes (one thread each).
    retries : reruns of a chunk whose task raised (a dead worker's tasks are
        rescheduled by Dask itself).
    n_threads : numba threads inside each task (default 1: one per worker).
    """

    def __init__(self, defn, scheduler: str | None = None, workers: int | None = None,
                 retries: int = 3, n_threads: int | None = 1):
        self.distributed = require_distributed()
        if scheduler is not None and workers is not None:
            raise UserError("--scheduler and --workers: give one (an existing cluster, "
                            "or the size of a local one)")
        if workers is not None and workers < 1:
            raise UserError(f"--workers: must be a positive whole number; got {workers}")
        self.defn = defn
        self.scheduler = scheduler
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self.retries = retries
        self.n_threads = n_threads
        self.client = None
        self.cluster = None

    def _connect(self):
        d = self.distributed
        if self.scheduler is not None:
            try:
                self.client = d.Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise UserError(f"--scheduler {self.scheduler}: cannot connect ({exc})") from None
        else:
            self.cluster = d.LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                          processes=True, dashboard_address=None,
                                          silence_logs=40)
            self.client = d.Client(self.cluster)

    def worker_pids(self) -> dict:
        """Worker address -> process id (for tests and diagnostics)."""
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
        self._connect()
        try:
            sweep, digest = self.defn.to_dict(), self.defn.digest
            futures = [self.client.submit(run_chunk_task, sweep, digest, a, b, self.n_threads,
                                          key=f"quadsmc-{digest}-{a}-{b}", retries=self.retries,
                                          pure=False)
                       for a, b in todo]
            for fut in self.distributed.as_completed(futures):
                yield fut.result()
        finally:
            self.close()
