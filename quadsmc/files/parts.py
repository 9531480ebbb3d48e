"""A sweep's parts on disk: which part files a parts (or dataset) directory
holds, which of them its records prove sound, and what is missing.

Every part is named for its samples, ``part-<first>-<end>.parquet`` (nine
digits each, ``end`` exclusive), and recorded in the directory's journal with
its SHA-256 before it takes its name (:mod:`quadsmc.files.owned`). A part counts
only while the journal proves it unchanged, it carries the sweep's digest, it
holds exactly its samples, and no earlier part covers them.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import quadsmc.files.nesting as nesting
import quadsmc.files.owned as owned

_PART = owned.PART_NAME
is_part_name = owned.is_part_name
DAMAGED = ".damaged"      # a recorded part that no longer matches its hash, set aside


def part_name(a: int, b: int) -> str:
    return f"part-{a:09d}-{b:09d}.parquet"


def _named_ranges(parts: Path) -> list[tuple[str, int, int]]:
    out = []
    with contextlib.suppress(OSError), os.scandir(parts) as it:
        for e in it:
            m = _PART.fullmatch(e.name)
            if m:
                out.append((e.name, int(m.group(1)), int(m.group(2))))
    return sorted(out, key=lambda r: (r[1], r[2]))


def done_ranges(parts: Path) -> list[tuple[int, int]]:
    """Sample ranges of the parts in ``parts`` that its journal proves
    quadsmc's and unchanged (their SHA-256), in order."""
    rec, _ = owned.load_records(parts)
    if rec is None:
        return []
    files = owned.recorded_files(parts, rec)
    return [(a, b) for name, a, b in _named_ranges(parts)
            if name in files and owned.entry_matches(parts / name, files[name])]


def pending_chunks(n_total: int, done: list[tuple[int, int]], chunk: int) -> list[tuple[int, int]]:
    """Chunks of at most ``chunk`` samples covering what ``done`` does not."""
    todo, cur = [], 0
    for a, b in sorted(done) + [(n_total, n_total)]:
        while cur < a:
            nxt = min(a, cur + chunk)
            todo.append((cur, nxt))
            cur = nxt
        cur = max(cur, b)
    return todo


def missing_ranges(n_total: int, done: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The sample ranges [a, b) that ``done`` (sorted, not overlapping) leaves out."""
    return pending_chunks(n_total, done, max(n_total, 1))


def part_problem(path: Path, a: int, b: int, digest: str) -> str | None:
    """None if ``path`` is a sound part of samples [a, b) of the sweep ``digest``."""
    import pyarrow.parquet as pq
    try:
        f = pq.ParquetFile(path, page_checksum_verification=True)
        raw = (f.schema_arrow.metadata or {}).get(owned.META_KEY)
        if raw is None or nesting.json_loads(raw).get("sweep_digest") != digest:
            return "belongs to another sweep"
        if f.metadata.num_rows != b - a:
            return f"holds {f.metadata.num_rows} rows, not {b - a}"
        ids = f.read(columns=["sample_id"]).column(0).to_numpy()
    except Exception as exc:  # pyarrow raises several types for a damaged file
        return f"is damaged ({type(exc).__name__})"
    if not np.array_equal(ids, np.arange(a, b)):
        return f"does not hold samples {a}..{b - 1}"
    return None


@dataclass
class PartsState:
    """What a parts (or dataset) directory holds, as its records prove it."""
    ranges: list[tuple[int, int]]            # sound parts, in order, not overlapping
    damaged: list[str] = field(default_factory=list)   # recorded, but changed since
    foreign: list[str] = field(default_factory=list)   # part-named files of nobody's record
    problems: list[str] = field(default_factory=list)  # one line per refused part

    @property
    def n_done(self) -> int:
        return sum(b - a for a, b in self.ranges)


def parts_state(parts: Path, digest: str, n_total: int, rec: dict | None = None) -> PartsState:
    """Sort the part-named files of ``parts`` into sound parts of the sweep
    ``digest`` (journaled, unchanged since, of this sweep, holding exactly
    their samples, one per range) and the rest; nothing is changed on disk.
    ``rec``: the directory's manifest, if already read."""
    if rec is None:
        rec, _ = owned.load_records(parts)
    files = owned.recorded_files(parts, rec) if rec is not None else {}
    st = PartsState([])
    cur = 0
    for name, a, b in _named_ranges(parts):
        f = parts / name
        if name not in files:
            st.foreign.append(name)
            st.problems.append(f"{f}: in no record of this directory (a file quadsmc did not "
                               "write here, or a copy); not counted")
            continue
        if not owned.entry_matches(f, files[name]):
            st.damaged.append(name)
            st.problems.append(f"{f}: changed since quadsmc wrote it (its SHA-256 no longer "
                               "matches); not counted")
            continue
        why = None if a < b <= n_total else "is outside this sweep's samples"
        why = why or part_problem(f, a, b, digest)
        if why is None and a < cur:
            why = "overlaps another part"
        if why is not None:
            st.damaged.append(name)
            st.problems.append(f"{f}: {why}; not counted")
            continue
        st.ranges.append((a, b))
        cur = b
    return st


