"""The one interrupt path: SIGTERM raises in the main thread as Ctrl-C does.

Ctrl-C gives :class:`KeyboardInterrupt`; SIGTERM, while
:func:`sigterm_raises` is in force, gives :class:`Terminated` (a subclass of
KeyboardInterrupt), so the same ``except``/``finally`` clean-up runs for both:
a sweep keeps its finished chunks, a tuning its finished trials. A sweep and a
tuning raise their own subclasses (``SweepInterrupted``, ``TuneInterrupted``)
so that a caller can tell what was stopped; :func:`exit_code` maps any of them
to the command line's 143, and Ctrl-C to 130.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt."""


@contextlib.contextmanager
def sigterm_raises(exc_type: type[Terminated] = Terminated) -> Iterator[None]:
    """Within the block, SIGTERM raises ``exc_type``; the previous handler is
    restored after. Outside the main thread (where Python cannot install a
    handler) it does nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGTERM"):
        yield
        return

    def _raise(signum, frame):
        raise exc_type()

    old = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def exit_code(exc: BaseException) -> int:
    """143 for SIGTERM (a :class:`Terminated`, however raised), 130 for Ctrl-C."""
    return EXIT_SIGTERM if isinstance(exc, Terminated) else EXIT_SIGINT
