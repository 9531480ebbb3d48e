"""A sweep's parts directory into one result file: the parts are checked
against the hashes the journal recorded (a damaged part is set aside, never
merged), merged one at a time, and the merged file is tokened last."""
from __future__ import annotations

import contextlib
import os
import signal
from pathlib import Path

import numpy as np

import quadsmc.files.nesting as nesting
import quadsmc.files.owned as owned
import quadsmc.results.files as result_files
from quadsmc.errors import UserError
from quadsmc.files.parts import DAMAGED, done_ranges, part_name, parts_state
from quadsmc.study.definition import SweepDef


def sound_parts(parts: Path, defn: SweepDef, repair: bool) -> list[tuple[int, int]]:
    """The parts of ``parts`` that belong to ``defn``, one per chunk, in order.

    Without ``repair`` any other part-named file is one line (UserError).
    With ``repair`` (under the output lock, before a resume) a recorded part
    that changed since it was written is set aside as ``<name>.damaged`` (kept,
    never deleted: quadsmc deletes only what still matches its record) and
    its samples are recomputed; a part-named file of nobody's record is left
    alone, and refused only if its name is one this run must write."""
    st = parts_state(parts, defn.digest, defn.n_total)
    if not repair:
        if st.problems:
            raise UserError(st.problems[0] + "; run with --resume to recompute it")
        return st.ranges
    for name in st.damaged:
        aside = parts / (name + DAMAGED)
        k = 1
        while os.path.lexists(aside):      # never over a file already there
            k += 1
            aside = parts / f"{name}{DAMAGED}-{k}"
        with contextlib.suppress(FileNotFoundError):
            os.rename(parts / name, aside)
            owned.journal_append(parts, {"file": name, "removed": True})
    return st.ranges


def _check_names_free(parts: Path, todo) -> None:
    """No file of someone else's holds a part name this run will write."""
    for a, b in todo:
        p = parts / part_name(a, b)
        if os.path.lexists(p):
            raise UserError(f"{p}: a file quadsmc did not write has the name of a part it must "
                            "write; move it away and rerun")


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM while a temporary file is cleaned up."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def merge_parts(parts: Path, out: Path, meta: dict, ranges=None, register=None) -> int:
    """Stream the part files, in sample order, into one Parquet file (atomic,
    with quadsmc's write token and page checksums).

    Only parts the journal proves unchanged (their SHA-256), carrying this
    sweep's digest (``meta["sweep_digest"]``), one per chunk and holding
    exactly their chunk's samples, are accepted."""
    import pyarrow.parquet as pq

    from quadsmc.scenario.modes import label_modes_arrow
    digest = meta["sweep_digest"]
    ranges = done_ranges(parts) if ranges is None else ranges
    cur = 0
    for a, b in ranges:
        if a < cur:
            raise UserError(f"{parts}: parts overlap at sample {a}; run with --resume to repair")
        cur = b
    if not ranges:
        return 0
    rec, why = owned.read_manifest(parts)
    if rec is None:
        raise UserError(f"{parts}: {why}")
    files = owned.recorded_files(parts, rec)
    n = 0
    with owned.OwnedWrite(out, register) as w:
        writer = None
        try:
            for a, b in ranges:
                f = parts / part_name(a, b)
                if not owned.entry_matches(f, files.get(f.name)):
                    raise UserError(f"{f}: changed since quadsmc wrote it (its SHA-256 no longer "
                                    "matches); run with --resume to recompute it")
                try:
                    t = pq.read_table(f, page_checksum_verification=True)
                    raw = (t.schema.metadata or {}).get(owned.META_KEY)
                    ok = raw is not None and nesting.json_loads(raw).get("sweep_digest") == digest
                except Exception as exc:
                    if isinstance(exc, OSError) and exc.errno:
                        raise        # the disk, not the part
                    raise UserError(f"{f}: damaged part ({type(exc).__name__}); run with "
                                    "--resume to recompute it") from None
                if not ok:
                    raise UserError(f"{f}: belongs to another sweep; run with --resume to "
                                    "recompute it")
                if t.num_rows != b - a or not np.array_equal(t.column("sample_id").to_numpy(),
                                                             np.arange(a, b)):
                    raise UserError(f"{f}: does not hold samples {a}..{b - 1}; run with --resume "
                                    "to recompute it")
                t = label_modes_arrow(t)   # a part written before mode labels reads as a new one
                if writer is None:
                    schema = t.schema.with_metadata({
                        owned.META_KEY: result_files.dumps(meta).encode()})
                    writer = pq.ParquetWriter(w.fh, schema, write_page_checksum=True)
                writer.write_table(t.cast(schema))
                n += t.num_rows
        except BaseException:
            with _signals_deferred():
                if writer is not None:
                    with contextlib.suppress(Exception):
                        writer.close()
            raise
        assert writer is not None        # at least one part was merged
        with _signals_deferred():
            # the token goes in last, naming the time the merge ended
            writer.add_key_value_metadata({owned.TOKEN_KEY.decode(): w.retoken()})
            writer.close()
    return n
