"""The engine that drives the core: the Python face of the kernels (validated tables in, metrics and trajectories out), their worker threads, their compile ahead of time and numba's cache of them.

Its ``__init__`` imports nothing: ``quadsmc`` imports :mod:`.cpu` before numba."""
