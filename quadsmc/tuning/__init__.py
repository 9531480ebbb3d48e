"""Robust gain tuning: the gains that hold over a whole Monte-Carlo set of
scenarios (``quadsweep tune``). The definition (:mod:`.definition`) names the
tuned parameters (:mod:`.space`), the scenario set and the objectives and
constraints (:mod:`.goals`); each candidate is scored on the whole set
(:mod:`.scoring`); Optuna searches (:mod:`.search`) in a shared storage
(:mod:`.storage`); the best trial or Pareto set (:mod:`.pareto`) is checked on
held-out scenarios (:mod:`.validation`); :mod:`.run` is the command."""
