"""Numerical core: numba kernels only (floats and arrays in, floats and arrays out).

Imports nothing but numpy, numba and math (checked by tests/test_architecture.py).
"""
