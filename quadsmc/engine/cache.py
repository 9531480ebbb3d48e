"""Keep numba's on-disk cache of the core's kernels honest (runs at import of
``quadsmc``, before any kernel module is imported)."""

import numba


def kernel_cache_dir():
    """The directory numba caches the core's kernels in.

    ``core/__pycache__`` by default; with ``NUMBA_CACHE_DIR`` set, numba's own
    sub-directory of it for the core's source directory (named by numba's
    ``UserProvidedCacheLocator``: the directory's name and a SHA-1 of its
    absolute path).
    """
    from pathlib import Path

    here = Path(__file__).resolve().parents[1] / "core"
    if not numba.config.CACHE_DIR:
        return here / "__pycache__"
    from numba.core.caching import UserProvidedCacheLocator
    sub = UserProvidedCacheLocator.get_suitable_cache_subpath(str(here / "blocked.py"))
    return Path(numba.config.CACHE_DIR) / sub


def drop_stale_kernel_cache():
    """Forget compiled kernels when any core source changed.

    numba's on-disk cache notices when a kernel's own file changes, but not when
    a module it takes constants from does (every index comes from layout.py,
    frozen into the machine code at compile time). So a digest of all core
    sources is kept beside the cache; when it differs, the core's cache files
    are removed and the kernels recompile once.
    """
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parents[1] / "core"
    sources = sorted(here.glob("*.py"))
    digest = hashlib.sha256(b"".join(p.name.encode() + p.read_bytes() for p in sources)).hexdigest()
    modules = {p.stem for p in sources}
    # the directory numba will use, even before it exists: a stamp written only
    # after the first compile would make the second run throw that compile away
    root = kernel_cache_dir()
    try:
        stamp = root / "quadsmc-core-sources.sha256"
        if stamp.exists() and stamp.read_text() == digest:
            return
        for f in list(root.glob("*.nbi")) + list(root.glob("*.nbc")):
            if f.name.split(".", 1)[0] in modules:
                f.unlink(missing_ok=True)
        root.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # a read-only install: numba then caches elsewhere or not at all
        pass
