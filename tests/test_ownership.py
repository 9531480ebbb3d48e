"""Ownership you can prove (docs/data-safety.md, quadsmc/files/owned.py): quadsmc
deletes, replaces or writes into only what it can show it created; a copy a
user made of a quadsmc file is the user's; one lock covers everything a run
writes; a part that changed is never merged.

Each test names the way a user's data was lost before, and holds the class:
the user's files are byte-identical afterwards."""
import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import interrupted, one_line_refusal, quick_save, snapshot, stop_after
from typer.testing import CliRunner

import quadsmc.results.files as result_files
from quadsmc import UserError
from quadsmc.cli import app
from quadsmc.files import owned
from quadsmc.files.targets import lock_path
from quadsmc.study.builtin import amplitude
from quadsmc.study.sweep import run_sweep, sweep

runner = CliRunner()
TINY = ["--set", "sim.horizon=0.05"]
ROOT = Path(__file__).resolve().parents[1]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def quick_figures(monkeypatch):
    """Sweep figures stood in for by tiny tokened PNGs (conftest.quick_save)."""
    from quadsmc.figures import plots
    monkeypatch.setattr(plots, "_save", quick_save)


@pytest.fixture(scope="module")
def small():
    """A 12-sample study, its uninterrupted result in memory."""
    d = amplitude(n=12, seed=3, base={"sim.horizon": 0.05})
    return d, sweep(d, chunk_size=4)


# ---------------------------------------------------------------------------
# the write token: a copy is the user's, a moved file stays quadsmc's
# ---------------------------------------------------------------------------
def test_a_copy_of_a_result_is_the_users(tmp_path):
    r = tmp_path / "r.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r, "-q").exit_code == 0
    assert owned.file_problem(r) is None
    copies = {
        "cp.parquet": lambda p: shutil.copyfile(r, p),
        "cp-p.parquet": lambda p: shutil.copy2(r, p),            # keeps the mtime
        "filtered.parquet": lambda p: pq.write_table(pq.read_table(r).slice(0, 3), p),
        "rewritten.parquet": lambda p: pq.write_table(pq.read_table(r), p),
    }
    for name, make in copies.items():
        p = tmp_path / name
        make(p)
        before = p.read_bytes()
        one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", p, "--overwrite", "-q"),
                "quadsmc replaces only what it can prove it wrote")
        assert p.read_bytes() == before, name
    # edited in place: its mtime moves, so it is no longer provably quadsmc's
    with open(r, "r+b") as fh:
        fh.seek(0, 2)
        fh.write(b"")
    os.utime(r)
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", r, "--overwrite", "-q"), "changed after")
    # moved, hard-linked: its status changed after its record, so it is no longer
    # provably quadsmc's (quadsmc cannot tell a move from a restored copy)
    r2 = tmp_path / "r2.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r2, "-q").exit_code == 0
    r3 = tmp_path / "r3.parquet"
    os.link(r2, r3)
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", r3, "--overwrite", "-q"), "hard link")
    assert os.stat(r3).st_nlink == 2 and r2.exists()


def test_a_copy_restored_into_the_same_inode_is_the_users(tmp_path, monkeypatch):
    """rm, then cp -p back: ext4 may give the copy the freed inode, and -p its
    mtime; its ctime is when it was copied back."""
    monkeypatch.setattr(owned, "CTIME_SLACK_NS", 500_000_000)
    r = tmp_path / "r.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r, "-q").exit_code == 0
    assert owned.file_problem(r) is None
    backup = tmp_path / "backup.parquet"
    shutil.copy2(r, backup)
    ino = os.stat(r).st_ino
    time.sleep(0.7)
    r.unlink()
    shutil.copy2(backup, r)
    st = os.stat(r)
    assert st.st_mtime_ns == os.stat(backup).st_mtime_ns
    assert "restored" in owned.file_problem(r) or st.st_ino != ino
    before = r.read_bytes()
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", r, "--overwrite", "-q"))
    assert r.read_bytes() == before


def test_every_format_quadsmc_writes_carries_a_token_a_copy_does_not_match(tmp_path):
    """Parquet (a merged result, a part, a trajectory), PNG and SVG (through
    the one figure saver), HTML (test_report_out_replaces_only_a_report), the
    manifests' JSON and TOML parameter files."""
    import matplotlib.figure

    from quadsmc.figures import plots
    from quadsmc.scenario.paramfile import write_params_file
    r = tmp_path / "c.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r, "-q").exit_code == 0
    assert invoke("simulate", "--out", tmp_path / "sim", *TINY, "-q").exit_code == 0
    fig = matplotlib.figure.Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1])
    plots.save_figure(fig, tmp_path / "f", ("png", "svg"))
    write_params_file(tmp_path / "best.toml", {"gain.*.L": 2.0})
    written = [p for p in tmp_path.iterdir() if p.is_file()]
    written += [p for p in (tmp_path / "sim").iterdir()]
    exts = {p.suffix for p in written}
    assert {".parquet", ".png", ".svg", ".json", ".toml"} <= exts, exts
    for p in written:
        assert owned.file_problem(p) is None, p
        c = p.with_name("copy-" + p.name)
        shutil.copy2(p, c)
        assert "is a copy" in owned.file_problem(c), p
        c.unlink()


# ---------------------------------------------------------------------------
# the seven ways data was lost
# ---------------------------------------------------------------------------
def test_tune_out_never_writes_into_a_directory_quadsmc_did_not_make(tmp_path):
    tune_file = tmp_path / "t.toml"
    tune_file.write_text((ROOT / "sweeps" / "tune.toml").read_text())
    users = tmp_path / "mine"
    users.mkdir()
    for n in ("best.toml", "history.png", "trials.parquet", "scenarios.toml", "study.db"):
        (users / n).write_bytes(f"user's {n}".encode())
    outside = tmp_path / "precious.txt"
    outside.write_text("outside")
    (users / "validation.csv").symlink_to(outside)
    before = snapshot(tmp_path)
    one_line_refusal(invoke("tune", tune_file, "--trials", 1, "--out", users, "--no-validate", "-q"),
            "quadsmc writes only into a directory it made")
    assert snapshot(tmp_path) == before
    # an empty directory is a user's too; a symbolic link as --out is refused
    (tmp_path / "empty").mkdir()
    one_line_refusal(invoke("tune", tune_file, "--trials", 1, "--out", tmp_path / "empty", "-q"),
            "has no quadsmc manifest")
    (tmp_path / "link").symlink_to(users)
    one_line_refusal(invoke("tune", tune_file, "--trials", 1, "--out", tmp_path / "link", "-q"),
            "symbolic link")
    assert snapshot(tmp_path) == {**before, "empty": stat.S_IFDIR, "link": ("link", str(users))}
    assert not list(tmp_path.glob(".*quadsmc-lock"))


def test_the_lock_file_name_of_a_users_file_is_refused_never_truncated(tmp_path):
    out = tmp_path / "r.parquet"
    lock = lock_path(out)
    assert lock.name == ".r.parquet.quadsmc-lock"
    lock.write_text("my notes")
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q"),
            "exists and is not a quadsmc lock file")
    assert lock.read_text() == "my notes" and not out.exists()
    # the lock file names of earlier versions are users' files like any other
    lock.unlink()
    old = tmp_path / ".r.parquet.lock"
    old.write_text("mine too")
    assert invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q").exit_code == 0
    assert old.read_text() == "mine too" and not lock.exists()


def test_only_temporary_files_a_lock_record_names_are_removed(tmp_path):
    out = tmp_path / "r.parquet"
    lookalikes = [tmp_path / ".r.parquet.tmp-123", tmp_path / ".r.parquet.quadsmc-tmp-9-abcdefabcdef",
                  tmp_path / ".r.parquet.tmp-old-77"]
    for p in lookalikes:
        p.write_text("user's")
    # what a writer killed with SIGKILL leaves: its record, and the temporary file it names
    stale = tmp_path / ".r.parquet.quadsmc-tmp-4242-0123456789ab"
    stale.write_bytes(b"half a file")
    stale_dir = tmp_path / ".r.parquet.quadsmc-tmp-4242-ba9876543210"
    stale_dir.mkdir()
    (stale_dir / "x").write_bytes(b"half")
    lock_path(out).write_text("{}")
    ino = os.stat(lock_path(out)).st_ino
    lock_path(out).write_text(json.dumps({"quadsmc_lock": 1, "ino": ino, "pid": 4242, "host": "h",
                                          "since": "then", "command": "quadsweep amplitude",
                                          "temps": [stale.name, stale_dir.name,
                                                    lookalikes[0].name]}))
    assert invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q").exit_code == 0
    assert not stale.exists() and not stale_dir.exists()
    # named in the record, but not a name quadsmc gives its temporary files: kept
    assert all(p.read_text() == "user's" for p in lookalikes)
    assert not lock_path(out).exists()


def test_a_killed_writers_temporary_files_are_removed_by_the_next_one(tmp_path):
    """A real SIGKILL mid-part-write: the next run removes what the record names."""
    out = tmp_path / "k.parquet"
    code = (
        "import sys, time, pathlib\n"
        "from quadsmc.files.targets import OutputLock\n"
        "from quadsmc.files.owned import OwnedWrite\n"
        "out = pathlib.Path(sys.argv[1])\n"
        "with OutputLock(out):\n"
        "    w = OwnedWrite(out.with_name('fig.png')).__enter__()\n"
        "    w.fh.write(b'half'); w.fh.flush()\n"
        "    print(w.tmp, flush=True)\n"
        "    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE,
                            text=True)
    tmp = Path(proc.stdout.readline().strip())
    assert tmp.exists() and owned.TEMP_PATTERN.fullmatch(tmp.name)
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q"),
            "another quadsmc process is writing it")
    proc.kill()
    proc.wait(10)
    assert invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q").exit_code == 0
    assert not tmp.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.parquet"]


def test_a_completed_resume_removes_only_quadsmcs_parts(tmp_path, small):
    d, ref = small
    out = tmp_path / "r.parquet"
    parts = interrupted(d, out, 4, 1)
    (parts / "notes.txt").write_text("mine")
    (parts / "sub").mkdir()
    (parts / "sub" / "deep.txt").write_text("mine too")
    with pytest.warns(UserWarning, match="kept, because it holds 2 file"):
        res = run_sweep(d, out, chunk_size=4, resume=True)
    assert res.complete
    pd.testing.assert_frame_equal(result_files.read_results(out)[0], ref)
    assert snapshot(parts) == {"notes.txt": b"mine", "sub": stat.S_IFDIR, "sub/deep.txt": b"mine too"}


def test_one_lock_covers_the_result_its_parts_and_its_figures(tmp_path):
    out = tmp_path / "r.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q").exit_code == 0
    code = ("import sys, time, pathlib\nfrom quadsmc.files.targets import OutputLock\n"
            "with OutputLock(pathlib.Path(sys.argv[1])):\n"
            "    print('held', flush=True)\n    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        before = snapshot(tmp_path)
        for args in (["simulate", "--out", tmp_path / "r.parquet.parts", "--overwrite", *TINY],
                     ["amplitude", "--n", 4, *TINY, "--out", out, "--overwrite"],
                     ["plot", out], ["report", out]):
            one_line_refusal(invoke(*args, "-q") if args[0] != "report" else invoke(*args),
                    "another quadsmc process is writing it")
        assert snapshot(tmp_path) == before
    finally:
        proc.kill()
        proc.wait(10)


def test_a_part_with_flipped_bytes_is_never_merged(tmp_path, small):
    d, ref = small
    out = tmp_path / "r.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, out, chunk_size=4, executor=stop_after(2))
    part = tmp_path / "r.parquet.parts" / "part-000000000-000000004.parquet"
    st = os.stat(part)
    data = bytearray(part.read_bytes())
    col = pq.read_table(part).column_names.index("final_abs_e_roll")
    meta = pq.ParquetFile(part).metadata.row_group(0).column(col)
    data[meta.data_page_offset + 40] ^= 0x5A        # inside that column's values
    part.write_bytes(bytes(data))
    os.utime(part, ns=(st.st_atime_ns, st.st_mtime_ns))    # even with its old mtime
    r = invoke("summarize", part.parent)        # counted as missing, and said
    assert r.exit_code == 0 and "INCOMPLETE: 4 of 12; missing samples 0..3, 8..11" in r.stdout
    assert f"{part}: changed since quadsmc wrote it" in r.stderr
    with pytest.warns(UserWarning, match="part-000000000-000000004.parquet.damaged"):
        res = run_sweep(d, out, chunk_size=4, resume=True)
    assert res.complete
    got = result_files.read_results(out)[0]
    np.testing.assert_array_equal(got["final_abs_e_roll"].to_numpy(), ref["final_abs_e_roll"].to_numpy())
    assert (tmp_path / "r.parquet.parts" / (part.name + ".damaged")).read_bytes() == bytes(data)


# ---------------------------------------------------------------------------
# completeness is what the rows prove
# ---------------------------------------------------------------------------
def test_summarize_of_a_parts_directory_counts_what_is_there(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"
    parts = interrupted(d, out, 4, 2)
    # a duplicate of a part under another range's name, and a part copied in from elsewhere
    shutil.copy2(parts / "part-000000000-000000004.parquet", parts / "part-000000008-000000012.parquet")
    r = invoke("summarize", parts)
    assert r.exit_code == 0, r.output
    assert "8 samples (INCOMPLETE: 8 of 12; missing samples 8..11)" in r.stdout
    assert "part-000000008-000000012.parquet: in no record" in r.stderr
    j = json.loads(invoke("summarize", parts, "--json").stdout)
    assert (j["complete"], j["n_done"], j["n_total"], j["missing"]) == (False, 8, 12, [[8, 12]])
    jf = json.loads(invoke("summarize", out, "--json").stdout)       # the merged file
    assert (jf["complete"], jf["n_done"], jf["missing"]) == (False, 8, [[8, 12]])


def test_forged_complete_metadata_is_not_trusted(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"
    run_sweep(d, out, chunk_size=4)
    t = pq.read_table(out)
    meta = json.loads(t.schema.metadata[b"quadsmc"])
    assert meta["complete"] is True
    forged = tmp_path / "forged.parquet"
    pq.write_table(t.slice(2, 5), forged)          # keeps "complete": true
    j = json.loads(invoke("summarize", forged, "--json").stdout)
    assert (j["complete"], j["n_done"], j["missing"]) == (False, 5, [[0, 2], [7, 12]])
    dup = tmp_path / "dup.parquet"                 # twelve rows, but sample 0 twice
    import pyarrow as pa
    pq.write_table(pa.concat_tables([t.slice(0, 1), t.slice(0, 11)]), dup)
    j = json.loads(invoke("summarize", dup, "--json").stdout)
    assert (j["complete"], j["n_done"], j["missing"]) == (False, 11, [[11, 12]])


# ---------------------------------------------------------------------------
# no write goes through a link
# ---------------------------------------------------------------------------
def test_no_write_goes_through_a_symbolic_link(tmp_path, quick_figures):
    r = tmp_path / "c.parquet"
    assert invoke("compare", "--n", 4, "--controllers", "do_ntsmc,pid", *TINY, "--out", r,
                  "-q").exit_code == 0
    target = tmp_path / "precious.txt"
    target.write_text("precious")
    for name in ("c-drivers.png", "c-compare.csv", "c-report.html"):
        link = tmp_path / name
        if os.path.lexists(link):
            link.unlink()
        link.symlink_to(target)
        args = {"c-drivers.png": ["plot", r, "-q"],
                "c-compare.csv": ["compare", "--n", 4, "--controllers", "do_ntsmc,pid", *TINY,
                                  "--out", r, "--overwrite", "-q"],
                "c-report.html": ["report", r]}[name]
        one_line_refusal(invoke(*args), name)
        assert target.read_text() == "precious" and link.is_symlink()
        link.unlink()


def test_a_changed_compare_table_is_the_users(tmp_path):
    r = tmp_path / "c.parquet"
    args = ["compare", "--n", 4, "--controllers", "do_ntsmc,pid", *TINY, "--out", r, "-q"]
    assert invoke(*args).exit_code == 0
    csv = tmp_path / "c-compare.csv"
    assert invoke(*args, "--overwrite").exit_code == 0       # its own table: replaced
    csv.write_text(csv.read_text() + "my,extra,row\n")
    before = snapshot(tmp_path)
    one_line_refusal(invoke(*args, "--overwrite"), "is not the comparison table quadsmc made")
    assert snapshot(tmp_path) == before


# ---------------------------------------------------------------------------
# found in review: each a way the records could be fooled
# ---------------------------------------------------------------------------
def test_a_copied_lock_record_removes_nothing(tmp_path):
    """A lock file copied with its directory names temporary files by paths
    relative to it and its own inode: the copy is not a lock, and no record
    can name a file outside the output's directory."""
    a, b = tmp_path / "A", tmp_path / "B"
    a.mkdir()
    live = a / ".r.parquet.quadsmc-tmp-1-0123456789ab"
    live.write_bytes(b"a live writer's")
    outside = tmp_path / ".x.quadsmc-tmp-1-0123456789ab"
    outside.write_bytes(b"elsewhere")
    st_ino = None
    lock = lock_path(a / "r.parquet")
    lock.write_text("{}")
    st_ino = os.stat(lock).st_ino
    lock.write_text(json.dumps({"quadsmc_lock": 1, "ino": st_ino, "pid": 1, "host": "h",
                                "since": "s", "command": "c",
                                "temps": [live.name, "../" + outside.name, str(outside)]}))
    subprocess.run(["cp", "-a", str(a), str(b)], check=True)
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", b / "r.parquet", "-q"),
            "is not a quadsmc lock file")
    assert (b / live.name).exists() and outside.exists()
    # the original record is the killed writer's own: it removes its temp, and nothing outside
    assert invoke("amplitude", "--n", 4, *TINY, "--out", a / "r.parquet", "-q").exit_code == 0
    assert not live.exists() and outside.read_bytes() == b"elsewhere"


def test_an_empty_or_linked_file_at_the_locks_name_is_one_line_refusal(tmp_path):
    out = tmp_path / "b.parquet"
    lock_path(out).touch()
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q"), "not a quadsmc lock file")
    assert lock_path(out).exists()
    lock_path(out).unlink()
    victim = tmp_path / "victim"
    victim.write_text("")
    os.link(victim, lock_path(out))
    one_line_refusal(invoke("amplitude", "--n", 4, *TINY, "--out", out, "-q"), "not a quadsmc lock file")
    assert victim.read_text() == "" and not out.exists()


def test_a_file_that_appears_at_the_output_during_a_run_is_not_replaced(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"

    def appear(todo, compute):
        for i, (a, b) in enumerate(todo):
            if i == 1:
                out.write_text("my thesis data")
            yield a, b, compute(a, b)
    with pytest.raises(UserError, match="while quadsmc was writing it; it was left as it is"):
        run_sweep(d, out, chunk_size=4, executor=appear)
    assert out.read_text() == "my thesis data"
    # the finished parts are kept for a resume into another name
    assert sorted(p.name for p in (tmp_path / "r.parquet.parts").glob("part-*")) == [
        "part-000000000-000000004.parquet", "part-000000004-000000008.parquet",
        "part-000000008-000000012.parquet"]


def test_a_damaged_part_is_set_aside_without_replacing_a_file(tmp_path, small):
    d, ref = small
    out = tmp_path / "r.parquet"
    parts = interrupted(d, out, 4, 2)
    (parts / "part-000000000-000000004.parquet.damaged").write_text("my notes")
    part = parts / "part-000000000-000000004.parquet"
    data = bytearray(part.read_bytes())
    data[200] ^= 1
    part.write_bytes(bytes(data))
    with pytest.warns(UserWarning):
        assert run_sweep(d, out, chunk_size=4, resume=True).complete
    assert (parts / "part-000000000-000000004.parquet.damaged").read_text() == "my notes"
    assert (parts / "part-000000000-000000004.parquet.damaged-2").read_bytes() == bytes(data)


def test_a_journal_names_nothing_outside_its_directory(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, out, chunk_size=4, executor=stop_after(2))
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    parts = tmp_path / "r.parquet.parts"
    with open(parts / "_quadsmc.log", "a") as fh:
        fh.write(json.dumps({"file": "../victim.txt", "ino": os.stat(victim).st_ino}) + "\n")
        fh.write(json.dumps({"file": "notes.db", "ino": 1}) + "\n")
    (parts / "notes.db").write_text("mine too")
    with pytest.warns(UserWarning, match="notes.db"):
        assert run_sweep(d, out, chunk_size=4, resume=True).complete
    assert victim.read_text() == "mine" and (parts / "notes.db").read_text() == "mine too"


def test_a_fifo_journal_or_claim_lock_does_not_hang(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"
    parts = interrupted(d, out, 4, 2)
    (parts / "_quadsmc.log").unlink()
    os.mkfifo(parts / "_quadsmc.log")
    r = invoke("summarize", parts)
    assert r.exit_code == 2 and "no sound part" in r.stderr


def test_ctrl_c_before_any_chunk_leaves_nothing(tmp_path, small):
    d, _ = small
    out = tmp_path / "r.parquet"
    with pytest.raises(KeyboardInterrupt) as e:
        run_sweep(d, out, chunk_size=4, executor=stop_after(0))
    assert e.value.args[0].n_done == 0
    assert list(tmp_path.iterdir()) == []


def test_plot_checks_every_figure_before_writing_any(tmp_path, quick_figures):
    r = tmp_path / "a.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r, "-q").exit_code == 0
    (tmp_path / "a-histograms.png").write_text("mine")
    before = snapshot(tmp_path)
    one_line_refusal(invoke("plot", r, "-q"), "a-histograms.png: exists and carries no quadsmc write record")
    assert snapshot(tmp_path) == before


def test_names_too_long_for_what_quadsmc_derives_are_refused_first(tmp_path):
    r = invoke("amplitude", "--n", 4, *TINY, "--out", tmp_path / ("x" * 230 + ".parquet"), "-q")
    one_line_refusal(r, "bytes; at most 200")
    assert list(tmp_path.iterdir()) == []


def test_trajectory_plot_into_the_current_directory_and_not_into_a_file(tmp_path, monkeypatch):
    import matplotlib.figure

    import quadsmc
    from quadsmc.figures import paths as path_plots
    from quadsmc.figures import plots

    def one_figure(frame, refs, out_dir, *a, **k):   # the drawing is another test's; the place is this one's
        fig = matplotlib.figure.Figure(figsize=(1, 1))
        return plots.save_figure(fig, out_dir / "overview")
    monkeypatch.setattr(plots, "trajectory_figures", one_figure)
    monkeypatch.setattr(path_plots, "tracking_figures", lambda frame, out, *a, **k: [])
    traj = quadsmc.simulate({"sim.horizon": 0.05})
    monkeypatch.chdir(tmp_path)
    written = traj.save_figures(".")
    assert [p.name for p in written] == ["overview.png"] and written[0].parent == tmp_path
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UserError, match="exists and is not a directory"):
        traj.save_figures("afile")


def test_report_out_replaces_only_a_report(tmp_path, quick_figures):
    r = tmp_path / "r.parquet"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", r, "-q").exit_code == 0
    other = tmp_path / "other.html"
    assert invoke("amplitude", "--n", 4, *TINY, "--out", tmp_path / "o.parquet", "-q").exit_code == 0
    os.rename(tmp_path / "o.parquet", other)      # a quadsmc result under a report's name
    before = other.read_bytes()
    one_line_refusal(invoke("report", r, "--out", other))
    assert other.read_bytes() == before
    assert invoke("report", r, "--out", tmp_path / "rep.html").exit_code == 0
    again = invoke("report", r, "--out", tmp_path / "rep.html")    # its own report: asks first
    assert again.exit_code == 2 and "pass --overwrite" in again.output
    assert invoke("report", r, "--out", tmp_path / "rep.html", "--overwrite").exit_code == 0
