"""The one place that spells the numba decorator options (STYLE.md habit 2).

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


def pjit(func):
    """Compile a driver whose outer loop is a ``numba.prange`` over samples."""
    if DISABLED:
        return func
    return numba.njit(parallel=True, **OPTIONS)(func)


if DISABLED:  # pragma: no cover - debugging aid
    prange = range
else:
    prange = numba.prange


def _drop_stale_cache():
    """Forget compiled kernels when any core source changed.

    numba's on-disk cache notices when a kernel's own file changes, but not when
    a module it takes constants from does (every index comes from layout.py,
    frozen into the machine code at compile time). So a digest of all core
    sources is kept beside the cache; when it differs, the core's cache files
    are removed and the kernels recompile once.
    """
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    sources = sorted(here.glob("*.py"))
    digest = hashlib.sha256(b"".join(p.name.encode() + p.read_bytes() for p in sources)).hexdigest()
    modules = {p.stem for p in sources}
    if numba.config.CACHE_DIR:
        roots = [p for p in Path(numba.config.CACHE_DIR).rglob("*") if p.is_dir() and "quadsmc" in str(p)]
    else:
        roots = [here / "__pycache__"]
    try:
        for root in roots:
            stamp = root / "quadsmc-core-sources.sha256"
            if stamp.exists() and stamp.read_text() == digest:
                continue
            for f in list(root.glob("*.nbi")) + list(root.glob("*.nbc")):
                if f.name.split(".", 1)[0] in modules:
                    f.unlink(missing_ok=True)
            root.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
    except OSError:  # a read-only install: numba then caches elsewhere or not at all
        pass


if not DISABLED:
    _drop_stale_cache()
