"""Let LLVM use 512-bit vectors for the lane-blocked kernel where the CPU has them.

LLVM's tuning for recent Intel cores carries ``prefer-256-bit``, so numba's
vectorised loops use 4 doubles per instruction even on AVX-512 hardware. The
lane-blocked kernel runs about 20 % faster with 8 (benchmarks/blocked_notes.md).
numba only offers a process-wide switch, ``NUMBA_CPU_FEATURES``; this module sets
it to the host's own features plus ``-prefer-256-bit`` when

* the host has AVX-512F,
* the user has not set ``NUMBA_CPU_FEATURES`` already,
* numba has not been imported yet (afterwards the setting would not apply), and
* ``QUADSMC_WIDE_VECTORS`` is not ``0`` (the way to turn it off).

Vector width does not change results: every lane does the same IEEE operations
and fastmath is off (no reassociation, no contraction). numba's cache keys on
the CPU features, so a change of setting recompiles once.
"""
import os
import sys


def wide_vector_features() -> str | None:
    """The host's LLVM feature string with ``-prefer-256-bit``, or None."""
    try:
        import llvmlite.binding as llvm
        features = llvm.get_host_cpu_features().flatten()
    except Exception:  # no llvmlite, or a host it cannot describe: leave numba's default
        return None
    if "+avx512f" not in features.split(","):
        return None
    return features + ",-prefer-256-bit"


def prefer_wide_vectors() -> bool:
    """Set ``NUMBA_CPU_FEATURES`` as described above; True if it was set."""
    if (os.environ.get("QUADSMC_WIDE_VECTORS", "1") == "0" or "NUMBA_CPU_FEATURES" in os.environ
            or "numba" in sys.modules):
        return False
    features = wide_vector_features()
    if features is None:
        return False
    os.environ["NUMBA_CPU_FEATURES"] = features
    return True
