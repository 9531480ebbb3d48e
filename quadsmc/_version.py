"""The package version: one source, read by pyproject.toml and by every file quadsmc writes."""
__version__ = "0.1.0"
