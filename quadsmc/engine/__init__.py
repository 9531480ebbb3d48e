"""The engine that drives the core: the Python face of the kernels (validated
tables in, metrics and trajectories out), their worker threads, their compile
ahead of time and numba's cache of them.

This package is where numba is first imported, so its import sets numba up:
512-bit vectors where the CPU has them and a NUMBA_* value numba cannot parse
refused in one line (:mod:`quadsmc.settings`), the core's stale cache entries
dropped (:mod:`.cache`), and the sweep driver's worker threads installed
(:mod:`.threads`). ``import quadsmc`` alone does none of it, so that
``quadsweep --help`` does not wait for numba.
"""
from quadsmc import settings as _settings

_settings.prefer_wide_vectors()   # before numba is imported
_settings.import_numba()          # a NUMBA_* value numba cannot parse: one line, not a warning

from quadsmc.engine.cache import drop_stale_kernel_cache as _drop_stale_kernel_cache  # noqa: E402

if not _settings.no_jit():
    _drop_stale_kernel_cache()

from quadsmc.engine.threads import install as _install_threads  # noqa: E402

_install_threads()   # the sweep driver's worker threads (the core imports no threading)


def max_threads() -> int:
    """The most kernel threads numba may run (NUMBA_NUM_THREADS, or the cores)."""
    import numba
    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
