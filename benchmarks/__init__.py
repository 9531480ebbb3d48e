"""Reproducible speed measurements of the quadsmc kernel against baselines.

Run ``python -m benchmarks.run --help`` from the repository root.
"""
