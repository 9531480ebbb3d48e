"""The search itself: the seeded sampler (TPE for one objective, NSGA-II for
several; CMA-ES or random search on request) and the optimisation loop, which
claims each trial (count, ``ask``, sample) under the storage's lock so that
the study ends with exactly the requested number of complete trials."""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import quadsmc.results.files as result_files
from quadsmc.errors import UserError
from quadsmc.interrupts import Terminated
from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.goals import PENALTY
from quadsmc.tuning.scoring import Scorer
from quadsmc.tuning.storage import _claim_lock


# ---------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------
class TuneInterrupted(Terminated):
    """SIGTERM during a tuning (SIGINT gives KeyboardInterrupt; quadsmc.interrupts)."""


class _Deferred:
    """Hold SIGINT/SIGTERM during a storage transaction (claiming or finishing a
    trial), then raise: a trial is never left half-claimed, without its process."""

    def __enter__(self):
        self.got, self.old = None, {}
        for sig in (signal.SIGINT, getattr(signal, "SIGTERM", None)):
            if sig is None:
                continue
            with contextlib.suppress(ValueError):    # not the main thread: nothing to defer
                self.old[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, signum, frame):
        self.got = signum

    def __exit__(self, exc_type, *exc):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        if self.got is not None and exc_type is None:
            handler = self.old.get(self.got)
            if callable(handler) and self.got == signal.SIGINT:
                handler(self.got, None)     # the handler held back decides (the CLI's counts)
                return False
            raise TuneInterrupted() if self.got != signal.SIGINT else KeyboardInterrupt()
        return False


def _native_constraints(optuna) -> bool:
    return hasattr(optuna.trial.Trial, "set_constraint")


def make_sampler(tdef: TuneDef, seed: int, optuna):
    kind = tdef.sampler_kind

    def constraints(trial):
        return trial.user_attrs.get("score", {}).get("constraints",
                                                     [PENALTY] * len(tdef.constraints))
    # Optuna >= 5 reads the constraints a trial sets (Trial.set_constraint) itself
    cf = constraints if tdef.constraints and not _native_constraints(optuna) else None
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constraints_func=cf,
                                          n_startup_trials=10)
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=tdef.population,
                                             constraints_func=cf)
    if kind == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise UserError("sampler cmaes needs the cmaes package: pip install 'quadsmc[tune]'") from None
        return optuna.samplers.CmaEsSampler(
            seed=seed, warn_independent_sampling=False,
            independent_sampler=optuna.samplers.RandomSampler(seed=seed))
    return optuna.samplers.RandomSampler(seed=seed)


@dataclass
class Timing:
    """Where this process's time went. ``search``: the trial loop; ``wall``: the
    whole run (set at the end; validation and figures included)."""

    trials: int = 0
    kernel: float = 0.0       # run_table of the trials
    optuna: float = 0.0       # counting, ask (sampling), tell, attributes: storage included
    evaluate: float = 0.0     # table building, aggregates (outside the kernel)
    io: float = 0.0           # trials.parquet, figures, best.toml, validation.csv
    wall: float = 0.0
    search: float = 0.0

    def line(self) -> str:
        w = self.wall or 1e-12
        s = self.search or w
        other = max(0.0, w - self.kernel - self.optuna - self.evaluate - self.io)
        return (f"time: {self.trials} trials here, search {s:.1f} s (kernel {self.kernel / s:.1%}, "
                f"Optuna {self.optuna / s:.1%}, scoring {self.evaluate / s:.1%}); whole run "
                f"{w:.1f} s: kernel {self.kernel / w:.1%}, Optuna {self.optuna / w:.1%}, "
                f"I/O {self.io / w:.1%}, other (validation, setup) {other / w:.1%}")


def optimize(tdef: TuneDef, study, scorer: Scorer, url: str, n_trials: int, optuna,
             progress: Callable[[str], None] | None = None, timing: Timing | None = None) -> Timing:
    """Run trials until the study holds ``n_trials`` complete ones (counting those
    of other processes). Ctrl-C / SIGTERM: the running trial is marked FAIL and
    the interrupt propagates; finished trials stay in the storage."""
    TS = optuna.trial.TrialState
    timing = timing or Timing()
    dists = {p.name: p.distribution(optuna) for p in tdef.params}
    host, pid = socket.gethostname(), os.getpid()
    t_start = time.perf_counter()
    trial = None
    try:
        while True:
            t0 = time.perf_counter()
            with _Deferred(), _claim_lock(url):
                trials = study.get_trials(deepcopy=False)
                busy = sum(t.state in (TS.COMPLETE, TS.RUNNING) for t in trials)
                if busy >= n_trials:
                    break
                # reseeded per trial number: the same seed and definition repeat the
                # trials, and a resumed or parallel study continues the sequence
                study.sampler = make_sampler(tdef, tdef.seed * 1_000_003 + len(trials), optuna)
                trial = study.ask(dists)
                trial.set_user_attr("process", {"host": host, "pid": pid})
            t1 = time.perf_counter()
            columns = {}
            for p in tdef.params:
                columns.update(p.columns(trial.params[p.name]))
            s = scorer.score(columns)
            t2 = time.perf_counter()
            with _Deferred(), _claim_lock(url):
                # one attribute write: each is a storage transaction
                trial.set_user_attr("score", {
                    "aggregates": json.loads(result_files.dumps(s.raw)), "constraints": s.violations,
                    "kernel_seconds": s.kernel_seconds, "score_seconds": t2 - t1,
                    "invalid": s.invalid})
                if _native_constraints(optuna):
                    for c, v in zip(tdef.constraints, s.violations):
                        trial.set_constraint(c.label, v)
                values = s.values
                if tdef.constraints and not s.feasible and tdef.sampler_kind in ("cmaes", "random"):
                    values = [-PENALTY if o.direction == "maximize" else PENALTY
                              for o in tdef.objectives]
                study.tell(trial, values)
                done_number = trial.number
                trial = None
            t3 = time.perf_counter()
            timing.trials += 1
            timing.kernel += s.kernel_seconds
            timing.evaluate += (t2 - t1) - s.kernel_seconds
            timing.optuna += (t1 - t0) + (t3 - t2)
            if progress:
                progress(f"trial {done_number}: " + ", ".join(
                    f"{o.label} = {_fmt(s.raw.get(o.label, math.nan))}" for o in tdef.objectives)
                    + ("" if s.feasible else " (infeasible)"))
    except KeyboardInterrupt:
        if trial is not None:
            with contextlib.suppress(Exception):
                study.tell(trial, state=TS.FAIL, skip_if_finished=True)
        raise
    finally:
        timing.wall += time.perf_counter() - t_start
    return timing


def _fmt(x) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "—"
    if isinstance(x, float) and abs(x) >= PENALTY:
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"
