"""Running a sweep: a table of sampled scenarios in, a table of metrics out
(SPEC.md §7; the definition is :mod:`quadsmc.study.definition`).

Running streams chunks of samples through the kernel. Each finished chunk is
written atomically as one Parquet *part* in ``<out>.parts/``; at the end (or on
Ctrl-C / SIGTERM) the parts are merged, one at a time, into ``<out>``. A killed
process leaves the parts directory, which is itself a readable result and what
``resume`` continues from.
"""
from __future__ import annotations

import contextlib
import functools
import os
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

import quadsmc.files.owned as owned
import quadsmc.files.targets as outputs
import quadsmc.limits as budget
import quadsmc.results.files as result_files
from quadsmc.console import SweepProgress as Progress  # Rich on a terminal, nothing otherwise
from quadsmc.core import layout as L
from quadsmc.errors import UserError
from quadsmc.files.parts import done_ranges, part_name, parts_state, pending_chunks
from quadsmc.interrupts import Terminated, sigterm_raises
from quadsmc.scenario.specs import PARAM_NAMES, column
from quadsmc.study.definition import SweepDef, _with_cli
from quadsmc.study.merge import _check_names_free, merge_parts, sound_parts
from quadsmc.study.sampling import warnings_after_checks

__all__ = ["run_sweep", "sweep", "SweepInterrupted", "SweepResult"]

DEFAULT_CHUNK = 1000


# ---------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------
class SweepInterrupted(Terminated):
    """Raised inside a sweep by SIGTERM (SIGINT gives KeyboardInterrupt; quadsmc.interrupts)."""


@dataclass
class SweepResult:
    path: Path
    n_done: int
    n_total: int
    complete: bool
    seconds: float
    parts: Path | None = None
    #: names left in the parts directory that quadsmc did not write (it stays)
    left: list[str] = field(default_factory=list)


class LawSamples(NamedTuple):
    """The user laws a chunk's samples ran under (:func:`result_frame`)."""
    #: the laws (quadsmc.laws.Law)
    laws: tuple
    #: each sample's index into ``laws``, −1 for the built-in drivers
    which: np.ndarray
    #: each sample's ``t_law_nonfinite`` metric
    nonfinite: np.ndarray
    #: per law, its parameter columns of every sample of the chunk
    values: list


def result_frame(defn: SweepDef | None, start: int, table: np.ndarray, metrics: np.ndarray,
                 laws: LawSamples | None = None):
    """One row per sample: sample_id, every parameter (modes as categoricals
    of their labels), every metric, success, and the controller's label.

    ``laws``: the user laws the samples ran under; a user law's sample has
    its law's name as ``controller``, no ``control.kind`` (it ran no
    built-in law), its law's parameters as columns (NaN on the other
    samples) and ``t_law_nonfinite``."""
    import pandas as pd

    from quadsmc.scenario.modes import label_modes
    cols = {"sample_id": np.arange(start, start + len(table), dtype=np.int64)}
    if laws is not None and not len(laws.laws):
        laws = None
    kind = table[:, column("control.kind")]
    if laws is not None:
        kind = np.where(laws.which >= 0, np.nan, kind)
    for i, nm in enumerate(PARAM_NAMES):
        cols[nm] = kind if nm == "control.kind" else table[:, i]
    for i, nm in enumerate(L.METRIC_NAMES):
        cols[nm] = metrics[:, i]
    if laws is not None:
        for k, (law, values) in enumerate(zip(laws.laws, laws.values)):
            mine = laws.which == k
            for j, nm in enumerate(law.columns()):
                cols[nm] = np.where(mine, values[:, j], cols.get(nm, np.nan))
        cols["t_law_nonfinite"] = laws.nonfinite
    df = pd.DataFrame(cols)
    df["diverged"] = df["diverged"].astype(bool)
    settled = np.all([np.isfinite(metrics[:, L.M_CH + j * L.M_CH_STRIDE + L.M_SETTLE])
                      for j in range(L.N_CH)], axis=0)
    df["success"] = ~df["diverged"].to_numpy() & settled
    names = list(L.CONTROLLERS) + ([law.name for law in laws.laws] if laws is not None else [])
    code = table[:, column("control.kind")].astype(int)
    if laws is not None:
        code = np.where(laws.which >= 0, len(L.CONTROLLERS) + laws.which, code)
    df["controller"] = pd.Categorical.from_codes(code, categories=names)
    # the actuator headroom of each sample's plant (SPEC §15)
    from quadsmc.scenario import vehicles
    _, df["hover_throttle"], df["thrust_to_weight"] = vehicles.plant_headroom(table, column)
    return label_modes(df)


def _meta(defn: SweepDef, row: np.ndarray, *, complete: bool, n_done: int, chunk: int) -> dict:
    varied = set(defn.varied_names)
    return result_files.provenance(
        kind="sweep", sweep=defn.to_dict(), sweep_digest=defn.digest, seed=int(defn.seed),
        n_total=defn.n_total, n_done=int(n_done), complete=complete, chunk_size=int(chunk),
        dt="varied" if "sim.dt" in varied else float(row[column("sim.dt")]),
        horizon="varied" if "sim.horizon" in varied else float(row[column("sim.horizon")]),
        varied=defn.varied_names)


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _check_parts(parts: Path, defn: SweepDef) -> None:
    rec, why = owned.read_manifest(parts)
    if rec is None:
        raise UserError(f"--resume: {parts} {why}; quadsmc continues only what it wrote")
    if rec.get("sweep_digest") != defn.digest:
        raise UserError(f"--resume: {parts} holds a different sweep (definition, n or seed differ); "
                        "run it with the same arguments, or start afresh without --resume")


def find_resumable(defn: SweepDef, root: Path = Path("results"),
                   single_file: bool = True) -> Path | None:
    """The newest unfinished sweep under ``root`` holding this very sweep, as its
    output path (a ``*.parquet.parts`` directory, or a dataset directory)."""
    best = None
    for parts in root.glob(f"{outputs.glob_escape(defn.name)}-*"):
        if not parts.is_dir() or parts.is_symlink() or parts.name.endswith(".parts") != single_file:
            continue
        rec, _ = owned.read_manifest(parts)
        if rec is not None and rec.get("sweep_digest") == defn.digest and (
                best is None or parts.stat().st_mtime > best.stat().st_mtime):
            best = parts
    if best is None:
        return None
    return best.with_name(best.name[: -len(".parts")]) if best.name.endswith(".parts") else best




INFO = owned.MANIFEST   # in a parts or dataset directory: the sweep, its digest, completeness


def compute_chunk(defn: SweepDef, values, row, a: int, b: int, n_threads=None,
                  paths=None) -> np.ndarray:
    """Metrics (b − a, M) of samples [a, b): the one unit of work of any backend.
    The rows were validated (``validate_all``) before any chunk was sent.
    ``paths``: the study's :meth:`SweepDef.paths` (default: the chunk's own).
    A sweep that runs user laws has one more column: ``t_law_nonfinite``."""
    table = defn.table(values, a, b, row, validate=False)
    return _metrics(defn, values, table, a, b, n_threads, paths)


def _metrics(defn: SweepDef, values, table, a: int, b: int, n_threads, paths) -> np.ndarray:
    """The chunk's metrics, each sample under its law: the built-in drivers
    (its control.kind) or a user law's (a Dask worker resolves the law from
    its name: a module it can import, or a law file at the same path). A
    sample's metrics do not depend on the others in its batch, so the chunk
    runs as one batch per law."""
    from quadsmc.engine.runner import run_table
    if not defn.user_laws:
        return run_table(table, n_threads=n_threads, validate=False, paths=paths).metrics
    from quadsmc.laws import run_table as run_law
    idx = defn.law_index(values, a, b)
    out = np.full((b - a, L.N_METRICS + 1), np.nan)
    for k in np.unique(idx):
        rows = np.flatnonzero(idx == k)
        sub = np.ascontiguousarray(table[rows])
        if k < 0:
            out[rows, :L.N_METRICS] = run_table(sub, n_threads=n_threads, validate=False,
                                                paths=paths).metrics
            continue
        law = defn.user_laws[k]
        res = run_law(sub, law, defn.law_values(law, values, a, b)[rows], n_threads=n_threads,
                      paths=paths, validate=False)
        out[rows, :L.N_METRICS] = res.metrics
        out[rows, L.N_METRICS] = res.law_nonfinite
    return out


def chunk_frame(defn: SweepDef, values, row, a: int, b: int, metrics=None, n_threads=None,
                paths=None):
    """The result rows (:func:`result_frame`) of samples [a, b), simulating
    them here unless a backend already did (``metrics``)."""
    table = defn.table(values, a, b, row, validate=False)
    if metrics is None:
        metrics = _metrics(defn, values, table, a, b, n_threads, paths)
    budget.check_metrics(table, metrics)
    laws = None
    if defn.user_laws:
        laws = LawSamples(defn.user_laws, defn.law_index(values, a, b), metrics[:, L.N_METRICS],
                          [defn.law_values(law, values, a, b) for law in defn.user_laws])
    return result_frame(defn, a, table, metrics[:, :L.N_METRICS], laws)


def local_executor(todo, compute):
    """Run the chunks one after the other in this process."""
    for a, b in todo:
        yield a, b, compute(a, b)


def _write_info(target: Path, defn: SweepDef, meta: dict, register=None) -> None:
    """The directory's manifest: the sweep, its digest and the metadata (its
    parts are recorded in the journal beside it)."""
    owned.write_manifest(target, {"kind": "sweep-parts", "sweep_digest": defn.digest,
                                  "sweep": defn.to_dict(), "meta": meta},
                         register=register, journal=True)


class _WriteFailed(Exception):
    """An OSError (full disk, file-size limit, ...) while writing a part."""


def run_sweep(defn: SweepDef, out: Path, *, chunk_size: int = DEFAULT_CHUNK,
              n_threads: int | None = None, resume: bool = False, overwrite: bool = False,
              progress: bool = False, executor: Callable | None = None,
              single_file: bool = True, on_start: Callable[..., object] | None = None
              ) -> SweepResult:
    """Run ``defn`` into ``out``, chunk by chunk.

    ``single_file`` (default) writes one Parquet file ``out``, building it from
    part files in ``<out>.parts/``; otherwise ``out`` is a Parquet dataset
    directory of parts. ``resume`` continues from the parts already written;
    without it an existing target is an error unless ``overwrite`` — and even
    then only a target quadsmc wrote is replaced (:mod:`quadsmc.files.targets`).
    Every input and budget is checked before anything is written; the output
    is locked while it is written (a second writer is refused).
    ``executor(todo, compute)`` yields ``(a, b, metrics)`` per finished chunk in
    any order (default: :func:`local_executor`); parts are written here, one per
    chunk, so no sample appears twice. On Ctrl-C or SIGTERM the finished chunks
    are kept (a single file is merged with metadata ``complete: false``) and
    :class:`SweepInterrupted` / ``KeyboardInterrupt`` propagates with the
    :class:`SweepResult` as its first argument. A full disk keeps the finished
    parts for ``resume`` and raises a one-line :class:`UserError`.
    ``on_start(paths)`` runs once every input is checked and before the clock
    of :attr:`SweepResult.seconds` starts, with ``paths()`` giving the study's
    :meth:`SweepDef.paths`: the CLI compiles the kernels there
    (:func:`quadsmc.engine.warmup.warm`), so bad input is refused without a compile and
    the compile is not counted as sweep time.
    """
    chunk_size = budget.whole_number("--chunk-size", chunk_size, 1, budget.MAX_CHUNK)
    n_threads = budget.check_threads(n_threads)
    t0 = time.perf_counter()
    out = Path(out)
    if not out.name:        # ".", "" or "/": refused before a parts name is made of it
        outputs.check_target(out, overwrite=overwrite, resume=resume)
    parts = parts_dir(out) if single_file else out
    companions = (parts,) if single_file else ()
    with warnings_after_checks():           # nor before a refused target
        values, row = defn.checked_values()     # bad input: nothing written
        outputs.check_target(out, overwrite=overwrite, resume=resume, companions=companions)
    study_paths = functools.cache(lambda: defn.paths(values, row))   # built once
    if on_start is not None:
        on_start(study_paths)
        t0 = time.perf_counter()
    paths = study_paths()                   # every chunk: one specialisation
    try:
        start = getattr(executor, "start", None)
        if start is not None:
            start()                         # e.g. connect to a cluster, before writing
        with outputs.OutputLock(out) as lock:
            return _Locked(defn, out, parts, values, row, chunk_size, n_threads, single_file,
                           paths, lock).run(resume, overwrite, progress, executor, t0)
    finally:
        close = getattr(executor, "close", None)
        if close is not None:
            close()


class _Locked:
    """One sweep's writing, under its output lock: the parts, the merge, the
    clean-up (run_sweep's body)."""

    def __init__(self, defn, out, parts, values, row, chunk_size, n_threads, single_file,
                 paths, lock):
        self.defn, self.out, self.parts = defn, out, parts
        self.values, self.row, self.chunk_size, self.n_threads = values, row, chunk_size, n_threads
        self.single_file, self.paths, self.lock = single_file, paths, lock
        self.companions = (parts,) if single_file else ()
        self.fresh = False

    def _prepare(self, resume: bool, overwrite: bool) -> SweepResult | None:
        defn, out, parts = self.defn, self.out, self.parts
        if resume and parts.is_dir():
            _check_parts(parts, defn)
            if self.single_file and os.path.lexists(out):
                why = outputs.not_ours(out)     # the merge will replace it
                if why:
                    raise UserError(f"--out {out}: exists and {why}; quadsmc replaces only what "
                                    "it can prove it wrote (move it away)")
            return None
        if resume and self.single_file and os.path.lexists(out):
            meta = result_files.read_meta(out)
            if meta.get("sweep_digest") != defn.digest:
                raise UserError(f"--resume: {out} holds a different sweep")
            if meta.get("complete"):
                return SweepResult(out, defn.n_total, defn.n_total, True, 0.0)
            raise UserError(f"--resume: {out} is incomplete but its parts directory {parts} "
                            "is gone")
        outputs.check_target(out, overwrite=overwrite, companions=self.companions)  # under the lock
        for p in (parts, out):
            if os.path.lexists(p):
                outputs.remove(p)
        try:
            parts.mkdir()
            self.fresh = True
            _write_info(parts, defn, self._meta(False, 0), self.lock.register)
        except OSError as exc:
            if self.fresh:
                owned.remove_owned_dir(parts)
                with contextlib.suppress(OSError):
                    parts.rmdir()
            raise UserError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
        return None

    def _meta(self, complete: bool, n_done: int) -> dict:
        return _meta(self.defn, self.row, complete=complete, n_done=n_done, chunk=self.chunk_size)

    def _write_part(self, a: int, b: int, df, part_meta) -> None:
        name = part_name(a, b)

        def journal(tmp):       # before the part takes its name: every part is recorded
            owned.journal_append(self.parts, {"file": name, **owned.file_entry(tmp)})
        result_files.write_parquet(df, self.parts / name, part_meta, register=self.lock.register,
                              on_finished=journal)

    def _finish(self, complete: bool) -> tuple[int, list[str]]:
        defn, parts = self.defn, self.parts
        ranges = parts_state(parts, defn.digest, defn.n_total).ranges
        k = sum(b - a for a, b in ranges)
        if complete and k != defn.n_total:   # pragma: no cover - a part vanished mid-run
            raise UserError(f"{parts}: holds {k} of {defn.n_total} samples at the end; "
                            "run with --resume to recompute the rest")
        meta = self._meta(complete, k)
        left: list[str] = []
        if self.single_file:
            if k:
                merge_parts(parts, self.out, meta, ranges, register=self.lock.register)
            if complete:
                left = owned.remove_owned_dir(parts)
        else:
            _write_info(parts, defn, meta, self.lock.register)
        return k, left

    def run(self, resume, overwrite, progress, executor, t0) -> SweepResult:
        done_result = self._prepare(resume, overwrite)
        if done_result is not None:
            return done_result
        defn, out, parts = self.defn, self.out, self.parts
        done = sound_parts(parts, defn, repair=True)
        n_done = sum(b - a for a, b in done)
        todo = pending_chunks(defn.n_total, done, self.chunk_size)
        _check_names_free(parts, todo)
        bar = Progress(defn.n_total, progress, already=n_done)
        part_meta = self._meta(False, 0)

        def compute(a, b):
            return compute_chunk(defn, self.values, self.row, a, b, self.n_threads, self.paths)

        def disk_error(exc, what) -> UserError:
            bar.close()
            k = sum(b - a for a, b in done_ranges(parts))
            why = exc.strerror or str(exc).split("\n")[0]
            return UserError(f"--out {out}: {why} while {what}; the {k} finished samples are kept "
                             f"in {parts}: free some space and rerun with --resume --out {out}")

        try:
            with sigterm_raises(SweepInterrupted):
                for a, b, metrics in (executor or local_executor)(todo, compute):
                    df = chunk_frame(defn, self.values, self.row, a, b, metrics)
                    try:
                        self._write_part(a, b, df, part_meta)
                    except OSError as exc:
                        raise _WriteFailed(exc, f"writing samples {a}..{b - 1}") from None
                    bar.update(b - a)
        except KeyboardInterrupt as exc:
            bar.close()
            if self.fresh and not done_ranges(parts):   # nothing finished: nothing is kept
                owned.remove_owned_dir(parts)
                raise type(exc)(SweepResult(out, 0, defn.n_total, False,
                                            time.perf_counter() - t0, None)) from None
            try:
                k, _ = self._finish(complete=False)
            except KeyboardInterrupt:   # another Ctrl-C while merging: the parts stay for --resume
                k = sum(b - a for a, b in done_ranges(parts))
            except OSError as err:
                raise disk_error(err, "merging the finished chunks") from None
            res = SweepResult(out, k, defn.n_total, False, time.perf_counter() - t0, parts)
            raise type(exc)(res) from None
        except _WriteFailed as exc:
            raise disk_error(*exc.args) from None
        except BaseException:
            bar.close()
            if self.fresh and not done_ranges(parts):   # nothing finished: leave nothing behind
                owned.remove_owned_dir(parts)
            raise
        bar.close()
        try:
            _, left = self._finish(complete=True)
        except OSError as err:
            raise disk_error(err, "merging the parts") from None
        if left:
            warnings.warn(f"{parts}: kept, because it holds {len(left)} file(s) quadsmc did not "
                          f"write or could not verify ({', '.join(left[:3])}"
                          f"{', ...' if len(left) > 3 else ''}); the result is complete in {out}",
                          stacklevel=2)
        return SweepResult(out, defn.n_total, defn.n_total, True, time.perf_counter() - t0,
                           left=left)


def sweep(definition: SweepDef | Mapping | str | Path, *, out: Path | None = None,
          n: int | None = None, seed: int | None = None, chunk_size: int = DEFAULT_CHUNK,
          n_threads: int | None = None, overwrite: bool = False, progress: bool = False):
    """Run a sweep and return its result as a pandas DataFrame.

    ``definition`` is a :class:`SweepDef`, a dict in the sweep-file form, a
    shipped sweep's name (``"amplitude"``) or the path of a TOML sweep file.
    With ``out`` the result is also written there as Parquet; without, it is
    kept in memory only. ``progress`` shows a progress bar on stderr. Mode
    parameters (``control.kind``, ``control.switching``, ...) are categorical
    columns of their labels.

    >>> df = sweep({"name": "demo", "n": 4,
    ...             "vary": {"dist.roll.amplitude": {"dist": "uniform", "low": 0, "high": 2}}})
    >>> len(df), bool(df["success"].all())     # small amplitudes: every sample settles
    (4, True)
    >>> df["control.kind"].iloc[0]
    'do_ntsmc'
    >>> short = sweep("paper", n=2, seed=1)     # a shipped sweep by name
    >>> short.attrs["quadsmc"]["sweep"]["name"], len(short)
    ('paper', 2)
    """
    import pandas as pd

    if isinstance(definition, (str, Path)):
        defn = SweepDef.load(definition, n=n, seed=seed)
    elif isinstance(definition, SweepDef):
        defn = definition
    else:
        defn = SweepDef.from_dict(_with_cli(dict(definition), n, seed, ()))
    if out is not None:
        res = run_sweep(defn, Path(out), chunk_size=chunk_size, n_threads=n_threads,
                        overwrite=overwrite, progress=progress)
        df, meta = result_files.read_results(res.path)
        df.attrs["quadsmc"] = meta
        return df
    values, row = defn.checked_values()
    paths = defn.paths(values, row)
    bar = Progress(defn.n_total, progress)
    frames = []
    try:
        for a, b in pending_chunks(defn.n_total, [], chunk_size):
            frames.append(chunk_frame(defn, values, row, a, b, n_threads=n_threads, paths=paths))
            bar.update(b - a)
    finally:
        bar.close()
    df = pd.concat(frames, ignore_index=True)
    df.attrs["quadsmc"] = _meta(defn, row, complete=True, n_done=defn.n_total, chunk=chunk_size)
    return df
