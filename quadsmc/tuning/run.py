"""``quadsweep tune``, the whole command: search, select, validate, and write
the output directory (``best.toml``, the trials table, the Pareto set, the
figures), which only quadsmc may have made (docs/tuning in docs/cli.md)."""
from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import quadsmc.files.owned as owned
import quadsmc.files.targets as outputs
import quadsmc.results.files as result_files
from quadsmc.errors import UserError
from quadsmc.figures.tuning import history_figure, pareto_figure
from quadsmc.study.definition import SweepDef
from quadsmc.tuning.definition import TuneDef
from quadsmc.tuning.pareto import (
    best_trials,
    candidate_columns,
    candidate_report,
    default_report,
    trials_frame,
)
from quadsmc.tuning.scoring import Score, Scorer
from quadsmc.tuning.search import Timing, _fmt, optimize
from quadsmc.tuning.storage import (
    _SQLITE_COMPANIONS,
    _claim_lock,
    _close_storage,
    _mask,
    _remove_new_files,
    _sqlite_files,
    _storage_errors,
    fail_stale_trials,
    import_optuna,
    load_study,
    open_storage,
    sqlite_path,
)
from quadsmc.tuning.validation import validate_candidates

__all__ = ["run_tune", "TuneResult"]


# ---------------------------------------------------------------------------
# the whole command
# ---------------------------------------------------------------------------
@dataclass
class TuneResult:
    out: Path
    trials: object          # DataFrame
    best: list[int]
    feasible: bool
    validation: object | None
    timing: Timing
    files: list[Path] = field(default_factory=list)
    #: the trial written to best.toml (with several Pareto-optimal trials and
    #: the validation on: the one :func:`choose_by_validation` picks)
    chosen: int | None = None


def _scenario_toml(defn: SweepDef, path: Path) -> Path:
    """The scenario set as a sweep file (``quadsweep run`` reproduces the rows)."""
    d = defn.to_dict()

    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        v = float(v)
        if not math.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    lines = ["# the scenario set this tuning scored every trial on, as a sweep file:",
             f"#   quadsweep run {path.name} --params best.toml",
             f"name = {json.dumps(d['name'])}", f"n = {d['n']}", f"seed = {d['seed']}",
             *([f"law = {json.dumps(d['law'])}"] if d.get("law") else []), "", "[base]"]
    lines += [f"{json.dumps(k)} = {val(v)}" for k, v in d["base"].items()]
    for e in d["vary"]:
        lines += ["", f"[vary.{json.dumps(e['name'])}]"]
        lines += [f"{k} = {val(v)}" for k, v in e.items() if k != "name"]
    from quadsmc.files.owned import write_text_with_token
    return write_text_with_token(path, lambda token: "\n".join([*lines, "", f"# {token}"]) + "\n")


def run_tune(tdef: TuneDef, out: Path, *, storage: str | None = None, trials: int | None = None,
             n_threads: int | None = None, validate: bool = True, svg: bool = False,
             echo: Callable[[str], None] = print, progress: Callable[[str], None] | None = None,
             ) -> TuneResult:
    """Search, then write the trials table, figures, best.toml and the validation.

    Bad input raises before anything is written; a KeyboardInterrupt (Ctrl-C,
    SIGTERM) keeps the finished trials in the storage and propagates.
    """
    t_run = time.perf_counter()
    optuna = import_optuna()
    out = Path(out)
    n_trials = tdef.trials if trials is None else trials
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 0:
        raise UserError(f"--trials: must be a whole number >= 0; got {n_trials!r}")
    scorer = Scorer(tdef, n_threads=n_threads)      # validates the scenario set
    scorer.check_ranges()
    vdef = tdef.validation_def() if validate else None
    _tune_dir_records(out)                       # before anything is written
    url = storage or f"sqlite:///{out / 'study.db'}"
    if storage is not None:
        storage_obj = open_storage(url)          # before anything is written
    with outputs.OutputLock(out) as lock:
        prior = _tune_dir_records(out)           # again, under the lock
        tdir = _TuneDir(out, prior, tdef)
        before = _sqlite_files(url)
        try:
            if prior is None:
                try:
                    out.mkdir()
                except OSError as exc:
                    raise UserError(f"--out {out}: cannot create ({exc.strerror})") from None
                tdir.record()                    # the directory is quadsmc's from now on
            if storage is None:
                storage_obj = open_storage(url)
                tdir.record()                    # the database is recorded by its inode
            with _claim_lock(url), _storage_errors(url):
                study = load_study(tdef, storage_obj, optuna)
                stale = fail_stale_trials(study, optuna, locked=sqlite_path(url) is not None)
        except UserError:                        # bad input: leave nothing behind
            with contextlib.suppress(OSError):
                _close_storage(locals().get("storage_obj"))
            _remove_new_files(url, before)
            if prior is None and out.is_dir():
                owned.remove_owned_dir(out)
            raise
        try:
            return _tune_locked(tdef, out, study, scorer, url, n_trials, optuna, stale, vdef,
                                n_threads, svg, echo, progress, t_run, tdir)
        finally:
            tdir.record()


def _tune_dir_records(out: Path) -> dict | None:
    """None if ``out`` does not exist yet; the manifest of a tuning directory
    quadsmc made there; else a one-line UserError. ``tune --out`` follows the
    rule of every command: quadsmc writes only into what it can prove it made,
    and only while nothing there is someone else's."""
    out = Path(out)
    if str(out) in ("", ".") or outputs._protected(out):
        raise UserError(f"--out {out}: is the current directory or a parent of it; quadsmc "
                        "never writes into those (name a new directory)")
    if len(out.name.encode(errors="surrogateescape")) > outputs.MAX_NAME_BYTES:
        raise UserError(f"--out {out}: the name is longer than {outputs.MAX_NAME_BYTES} bytes "
                        "(room for the names quadsmc derives from it)")
    if not os.path.lexists(out):
        return None
    if os.path.islink(out):
        raise UserError(f"--out {out}: is a symbolic link; quadsmc neither writes through nor "
                        "replaces links (give the real path)")
    if not os.path.isdir(out):
        raise UserError(f"--out {out}: exists and is not a directory")
    rec, why = owned.read_manifest(out)
    if rec is None:
        raise UserError(f"--out {out}: exists and {why}; quadsmc writes only into a directory "
                        "it made (name a new directory, or the --out of an earlier tune run)")
    if rec.get("kind") != "tune":
        raise UserError(f"--out {out}: is a quadsmc {rec.get('kind', 'output')} directory, not a "
                        "tuning one (name a new directory)")
    foreign = owned.foreign_entries(out, rec, allow=_companion_of(rec))
    if foreign:
        raise UserError(f"--out {out}: holds {foreign[0]!r}, which quadsmc did not write or which "
                        "changed since; quadsmc writes only where nothing is someone else's "
                        "(move it away or name a new directory)")
    return rec


def _companion_of(rec: dict):
    """Names SQLite makes beside a recorded database (its journal, WAL, lock)."""
    dbs = [n for n, e in rec.get("files", {}).items() if isinstance(e, dict) and "ino" in e]
    return lambda name: any(name == db + c for db in dbs for c in _SQLITE_COMPANIONS)


class _TuneDir:
    """The records of a tuning directory: what this and earlier runs wrote."""

    def __init__(self, out: Path, prior: dict | None, tdef):
        self.out, self.tdef = Path(out), tdef
        self.files = dict(prior.get("files", {})) if prior else {}
        self.written: set[str] = set()

    def wrote(self, *paths) -> None:
        for p in paths:
            p = Path(p)
            if p.parent == self.out:
                self.written.add(p.name)

    def unchanged(self, path) -> str | None:
        """None if ``path`` is the file this directory's records name, unchanged."""
        entry = self.files.get(Path(path).name)
        return None if entry is not None and owned.entry_matches(path, entry) else \
            "it is not the file quadsmc recorded there"

    def record(self) -> None:
        """(Re)write the manifest: the files this run wrote, the study
        database by its inode, and what earlier runs wrote that is unchanged."""
        if not self.out.is_dir():
            return
        files = {n: e for n, e in self.files.items() if owned.entry_matches(self.out / n, e)}
        for name in sorted(self.written):
            if os.path.lexists(self.out / name):
                files[name] = owned.file_entry(self.out / name)
        if os.path.isfile(self.out / "study.db") and not os.path.islink(self.out / "study.db"):
            files["study.db"] = owned.inode_entry(self.out / "study.db")
        self.files = files
        owned.write_manifest(self.out, {"kind": "tune", "name": self.tdef.name,
                                        "tune_digest": self.tdef.digest}, files=files)


def _tune_locked(tdef, out, study, scorer, url, n_trials, optuna, stale, vdef, n_threads, svg,
                 echo, progress, t_run, tdir) -> TuneResult:
    if stale:
        echo(f"marked {stale} trial(s) of a killed run as FAIL")
    n_before = sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))
    echo(f"tune '{tdef.name}': {tdef.sampler_kind} over {len(tdef.params)} parameter(s), "
         f"{len(tdef.objectives)} objective(s), {scorer.defn.n_total} scenarios "
         f"(seed {tdef.scenarios.seed}); storage {_mask(url)}; "
         f"{n_before} of {n_trials} trials already complete")
    timing = Timing()
    try:
        with _storage_errors(url):
            optimize(tdef, study, scorer, url, n_trials, optuna, progress=progress, timing=timing)
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            df = trials_frame(tdef, study, optuna)
            tdir.wrote(_write_trials(tdef, df, out, url))
        raise
    t_io = time.perf_counter()
    with _storage_errors(url):
        df = trials_frame(tdef, study, optuna)
    files = [_write_trials(tdef, df, out, url)]
    files.append(_scenario_toml(tdef.scenarios, out / "scenarios.toml"))
    tdir.wrote(*files)
    timing.io += time.perf_counter() - t_io
    best, feasible = best_trials(tdef, df)
    res = TuneResult(out, df, best, feasible, None, timing, files)
    n_done = int((df["state"] == "COMPLETE").sum()) if len(df) else 0
    echo(f"{n_done} complete trials ({len(df)} in all) -> {files[0]}")
    if not best:
        echo("no complete trial yet: nothing to report")
        return res
    if not feasible and tdef.constraints:
        echo("warning: no trial meets the constraints; reporting the least infeasible")
    # the default gains on the tuning set: a reference in the figures and the table
    base_score = scorer.score({})
    defaults = {o.label: base_score.raw.get(o.label, math.nan) for o in tdef.objectives}
    byn = df.set_index("number")
    t_io = time.perf_counter()
    fmt = ("png", "svg") if svg else ("png",)
    files += history_figure(tdef, df, defaults, out / "history", fmt)
    if len(tdef.objectives) > 1:
        files += pareto_figure(tdef, df, best, defaults, out / "pareto", fmt)
    from quadsmc.scenario.paramfile import write_params_file
    timing.io += time.perf_counter() - t_io         # the figures; validation is not I/O
    vt = None
    if vdef is not None:
        cands = best if len(best) <= tdef.max_candidates else \
            [best[int(round(i))] for i in np.linspace(0, len(best) - 1, tdef.max_candidates)]
        listing: list[tuple[str, int | None, dict]] = [("defaults", None, {})] + [
            ("best" if len(best) == 1 else f"pareto-{k}", k, candidate_columns(tdef, byn.loc[k]))
            for k in cands]
        tuning_scores = {"defaults": base_score}
        for label, k, _cols in listing[1:]:
            tuning_scores[label] = _stored_score(tdef, byn.loc[k], scorer)
        vt = validate_candidates(tdef, listing, tuning_scores, vdef, n_threads=n_threads)
    t_io = time.perf_counter()
    chosen, rule = best[0], ("the best trial on the tuning set" if len(best) == 1 else
                             f"the Pareto-optimal trial best on {tdef.objectives[0].label} "
                             "on the tuning set (no validation)")
    if vt is not None and len(best) > 1:
        chosen, rule = choose_by_validation(tdef, vt)
    res.chosen = chosen
    head = byn.loc[chosen]
    summary = ", ".join(f"{o.label} = {_fmt(float(head[o.label]))}" for o in tdef.objectives
                        if o.label in head)
    files.append(write_params_file(out / "best.toml", candidate_report(tdef, head), [
        f"quadsmc parameter file: the best gains of tuning '{tdef.name}' (trial {chosen}),",
        f"chosen as {rule}",
        f"on its tuning set ({scorer.defn.n_total} scenarios, seed {tdef.scenarios.seed}): {summary}",
        "use: quadsweep amplitude "
        + (f"--law {tdef.scenarios.law} " if tdef.scenarios.law else "")
        + "--params best.toml   (--set still overrides a value)"]))
    if len(best) > 1:
        _write_pareto_dir(out / "pareto", tdef, best, byn)
        tdir.wrote(out / "pareto")
    tdir.wrote(*files)
    timing.io += time.perf_counter() - t_io
    echo(("best trial " if len(best) == 1 else f"{len(best)} Pareto-optimal trials; best.toml: trial ")
         + f"{chosen} ({rule}): "
         + ", ".join(f"{k} = {v}" for k, v in candidate_report(tdef, head).items())
         + f" -> {out / 'best.toml'}")
    if vt is not None:
        t_io = time.perf_counter()
        vpath = owned.write_bytes(out / "validation.csv", vt.to_csv(index=False).encode(),
                                  may_replace=tdir.unchanged)
        files.append(vpath)
        tdir.wrote(vpath)
        timing.io += time.perf_counter() - t_io
        res.validation = vt
        _print_validation(tdef, vt, vdef, scorer.defn, echo)
    timing.search = timing.wall
    timing.wall = time.perf_counter() - t_run
    echo(timing.line())
    res.files = files
    return res


def _write_pareto_dir(pdir: Path, tdef, best, byn) -> None:
    """``pareto/``: one parameter file per Pareto-optimal trial, a directory
    with a manifest of its own (the previous run's set is replaced: it was
    checked quadsmc's and unchanged before this run began)."""
    from quadsmc.scenario.paramfile import write_params_file
    if os.path.lexists(pdir):
        owned.remove_owned_dir(pdir)
    pdir.mkdir()
    names = []
    for k in best:
        names.append(write_params_file(pdir / f"trial-{k}.toml", candidate_report(tdef, byn.loc[k]),
                                       [f"Pareto-optimal gains of tuning '{tdef.name}', trial {k}"]).name)
    owned.write_manifest(pdir, {"kind": "tune-pareto"},
                         files={n: owned.file_entry(pdir / n) for n in names})


def _stored_score(tdef: TuneDef, row, scorer: Scorer) -> Score:
    """A trial's tuning-set score from the table (success count from its rate)."""
    n = scorer.defn.n_total
    raw = {o.label: float(row[o.label]) for o in tdef.objectives if o.label in row}
    k = int(round(float(row["success.rate"]) * n)) if "success.rate" in row else 0
    return Score([], raw, [], n=n, successes=k)


def _write_trials(tdef: TuneDef, df, out: Path, url: str) -> Path:
    meta = result_files.provenance(kind="tune", tune=tdef.to_dict(), tune_digest=tdef.digest,
                              storage=_mask(url), study_name=tdef.name,
                              objectives=[o.label for o in tdef.objectives])
    try:
        return result_files.write_parquet(df, out / "trials.parquet", meta)
    except OSError as exc:                  # Arrow's error names no file: say which
        from quadsmc.errors import disk_reason
        raise UserError(f"{out / 'trials.parquet'}: cannot write ({disk_reason(exc)}); the "
                        "trials are kept in the study") from None


def choose_by_validation(tdef: TuneDef, vt) -> tuple[int, str]:
    """The validated candidate best.toml holds, and the rule in words: among
    the candidates that no other candidate beats on every objective on the
    held-out scenarios (a NaN counts as the worst), the best on the first
    objective there; a tie goes to the lower trial number."""
    rows = vt[vt["candidate"] != "defaults"].reset_index(drop=True)
    sign = np.array([1.0 if o.direction == "minimize" else -1.0 for o in tdef.objectives])
    vals = np.column_stack([rows[f"held_out:{o.label}"].to_numpy(float) for o in tdef.objectives])
    vals = np.where(np.isnan(vals), np.inf, vals * sign)        # lower is better, NaN worst
    keep = [i for i in range(len(rows))
            if not any((vals[j] <= vals[i]).all() and (vals[j] < vals[i]).any()
                       for j in range(len(rows)) if j != i)]
    first = min(keep, key=lambda i: (vals[i, 0], int(rows["trial"].iloc[i])))
    rule = (f"the held-out validation's choice: of the {len(rows)} validated Pareto candidates, "
            f"the one best on {tdef.objectives[0].label} on the held-out scenarios among those "
            "no other candidate beats there on every objective")
    return int(rows["trial"].iloc[first]), rule


def _pct(x) -> str:
    return "—" if isinstance(x, float) and math.isnan(x) else f"{100 * x:.1f}%"


def _print_validation(tdef: TuneDef, vt, vdef: SweepDef, tset: SweepDef, echo) -> None:
    echo(f"validation: {vdef.n_total} held-out scenarios (seed {vdef.seed}) against the "
         f"{tset.n_total} tuning scenarios (seed {tset.seed}); success with its 95 % Wilson interval")
    echo("defaults: " + ", ".join(f"{k} = {_fmt(v) if isinstance(v, float) else v}"
                                  for k, v in default_report(tdef).items()))
    head = f"{'gains':12} {'trial':>5}  {'success tuning':>22}  {'success held-out':>22}"
    for o in tdef.objectives:
        head += f"  {o.label + ' tuning':>24} {'held-out':>10} {'gap':>10}"
    echo(head)
    for r in vt.itertuples(index=False):
        row = dict(zip(vt.columns, r))
        line = f"{row['candidate']:12} {('—' if row['trial'] < 0 else str(row['trial'])):>5}"
        for tag in ("tuning", "held_out"):
            line += (f"  {_pct(row[f'{tag}_success_rate']):>6} "
                     f"[{_pct(row[f'{tag}_success_lo95'])}, {_pct(row[f'{tag}_success_hi95'])}]").rjust(24)
        for o in tdef.objectives:
            line += (f"  {_fmt(row[f'tuning:{o.label}']):>24} {_fmt(row[f'held_out:{o.label}']):>10} "
                     f"{_fmt(row[f'gap:{o.label}']):>10}")
        echo(line)
    echo("gap = held-out − tuning: a tuned set that overfits its scenarios shows a gap "
         "the default gains do not")
    for cand, worse in made_worse(tdef, vt).items():
        echo(f"{cand}: " + ("worse than the defaults on the held-out scenarios: "
                            + "; ".join(f"{name} {d:.4g} -> {c:.4g}" for name, d, c in worse)
                            if worse else "no recorded metric worse than the defaults"))


#: the metrics validation records besides the objectives, all lower-is-better
RECORDED_LOWER_BETTER = ("tv_u_roll.p50", "rms_u_roll.p50", "rms_e_late_roll.p50")


def made_worse(tdef: TuneDef, vt) -> dict:
    """{candidate: [(metric, defaults' value, candidate's value), ...]}: every
    metric the validation records on the held-out scenarios (success, the
    objectives, the recorded medians) that the candidate makes worse than
    the default gains."""
    if "defaults" not in set(vt["candidate"]):
        return {}
    base = vt[vt["candidate"] == "defaults"].iloc[0]
    lower = {"held_out_success_rate": ("success rate", False)}
    lower |= {f"held_out:{o.label}": (o.label, o.direction == "minimize") for o in tdef.objectives}
    lower |= {f"held_out:{k}": (k, True) for k in RECORDED_LOWER_BETTER}
    out = {}
    for _, row in vt[vt["candidate"] != "defaults"].iterrows():
        worse = []
        for col, (name, lower_better) in lower.items():
            if col not in vt.columns:
                continue
            d, c = float(base[col]), float(row[col])
            if math.isfinite(d) and math.isfinite(c) and (c > d if lower_better else c < d):
                worse.append((name, d, c))
        out[row["candidate"]] = worse
    return out
