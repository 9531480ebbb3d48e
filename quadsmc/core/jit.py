"""The one place that spells the numba decorator options.

``QUADSMC_NO_JIT=1`` in the environment runs every kernel as plain Python, which
is slow but lets a debugger and ``print`` into the equations.
"""
import os

import numba

DISABLED = os.environ.get("QUADSMC_NO_JIT", "") not in ("", "0")

#: Options shared by every kernel. ``fastmath`` stays off: the kernel must agree
#: with the NumPy reference to 1e-12 and be bit-reproducible across thread counts.
OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(func):
    """Compile a scalar/array helper (inlined into its callers by LLVM)."""
    if DISABLED:
        return func
    return numba.njit(**OPTIONS)(func)


def ijit(func):
    """Compile a helper that numba inlines into its caller's IR (``inline='always'``).

    For the pieces of a lane loop (core/blocked.py): a loop body that calls an
    out-of-line function is not vectorised, and LLVM's own inliner gives up on
    large bodies.
    """
    if DISABLED:
        return func
    return numba.njit(inline="always", **OPTIONS)(func)
