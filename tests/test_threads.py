"""The sweep driver's worker threads (quadsmc/engine/threads.py): every share runs
once, up to ``width`` at a time, errors come back, and a forked child gets a
pool of its own."""
import os
import threading

import pytest

from quadsmc.core import blocked
from quadsmc.engine import threads as _threads


def test_import_quadsmc_installs_the_pool_in_the_core():
    assert blocked.run_shares is _threads.run_shares


def test_every_call_runs_once():
    seen = []
    lock = threading.Lock()

    def call(i):
        def run():
            with lock:
                seen.append(i)
        return run
    _threads.run_shares([call(i) for i in range(37)], 2)
    assert sorted(seen) == list(range(37))


def test_width_two_runs_two_calls_at_once():
    """Each call waits for the other at a barrier: only a pool that runs two
    at once gets past it (a serial one times out)."""
    barrier = threading.Barrier(2, timeout=10)
    _threads.run_shares([barrier.wait, barrier.wait], 2)
    serial = threading.Barrier(2, timeout=0.2)
    with pytest.raises(threading.BrokenBarrierError):
        _threads.run_shares([serial.wait, serial.wait], 1)


def test_an_exception_in_a_share_is_raised():
    def bad():
        raise ZeroDivisionError("share 3")
    with pytest.raises(ZeroDivisionError, match="share 3"):
        _threads.run_shares([lambda: None, bad, lambda: None], 2)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork on this platform")
def test_a_forked_child_makes_its_own_pool():
    barrier = threading.Barrier(2, timeout=10)
    _threads.run_shares([barrier.wait, barrier.wait], 2)      # the parent's pool exists
    assert 2 in _threads._pools
    pid = os.fork()
    if pid == 0:    # the child: the copied pool has no threads; a new one must be made
        import signal
        signal.alarm(30)        # a child that hangs dies (and fails the test) instead
        code = 1
        try:
            code = 3 if _threads._pools else 0
            b = threading.Barrier(2, timeout=10)
            _threads.run_shares([b.wait, b.wait], 2)
        except BaseException:
            code = 2
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_shares_of_several_blocks_give_the_bits_of_one_thread():
    """150 rows: 10 blocks cut into 8 uneven shares on 2 threads, lanes dying
    at different times; every metric the same bits as on 1 thread."""
    import numpy as np

    from quadsmc import make_table, run_table
    from quadsmc.core import layout as L
    table = make_table(150, {"sim.horizon": 1.5, "dist.*.amplitude": np.linspace(0.0, 12.0, 150)})
    one = run_table(table, n_threads=1).metrics
    two = run_table(table, n_threads=2).metrics
    died = one[:, L.M_DIVERGED]
    assert 0 < died.sum() < len(died)
    np.testing.assert_array_equal(one, two)
