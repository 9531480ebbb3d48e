"""The shipped sweep files, installed as the package data ``quadsmc.sweeps``
(pyproject.toml maps this folder onto it); see :mod:`quadsmc.study.catalog`."""
