"""The worker threads the sweep driver runs a phase's shares on.

``core/blocked.py`` cuts each phase of a sweep into shares of blocks and hands
them to ``blocked.run_shares``; the core itself stays free of threading (it
imports only numpy, numba and math), and importing :mod:`quadsmc.engine` installs
:func:`run_shares` here. The jitted kernels release the GIL (``nogil``), so
the shares run in parallel on plain Python threads. One pool per width, made
on first use and remade in a forked child (a fork copies the pool but not its
threads).
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

from quadsmc.core.blocked import _serial

_pools: dict[int, ThreadPoolExecutor] = {}
_lock = threading.Lock()


def _pool(width: int) -> ThreadPoolExecutor:
    with _lock:
        pool = _pools.get(width)
        if pool is None:
            pool = _pools[width] = ThreadPoolExecutor(width, thread_name_prefix="quadsmc-kernel")
        return pool


def run_shares(calls, width: int) -> None:
    """Call every one of ``calls`` (functions of no argument), up to ``width``
    at once, and return when all are done; the first exception is raised."""
    if width <= 1 or len(calls) <= 1:
        return _serial(calls, width)
    from concurrent.futures import FIRST_EXCEPTION, wait
    futures = [_pool(width).submit(call) for call in calls]
    done, rest = wait(futures, return_when=FIRST_EXCEPTION)
    if rest:                    # one failed: drop what has not started, let the rest end
        for f in rest:
            f.cancel()
        wait(rest)
    for f in futures:
        if not f.cancelled():
            f.result()


def _forget_pools() -> None:
    global _lock
    _pools.clear()
    _lock = threading.Lock()      # a fork may have copied it held


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pools)


def install() -> None:
    """Make the sweep driver run its shares here (called by ``import quadsmc``)."""
    from quadsmc.core import blocked
    blocked.run_shares = run_shares
