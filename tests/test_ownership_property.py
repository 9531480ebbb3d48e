"""A property (Hypothesis): whatever stands around an output path (users'
files and directories, symbolic links, files with quadsmc-like names,
copies of quadsmc files and directories), every writing command leaves each
of those byte-identical, and ends with exit 0 or a one-line refusal (2).

The fast tier draws a few dozen file-system states; ``--tier slow`` draws
many more (the same test, a larger budget)."""
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from conftest import quick_save, snapshot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from quadsmc.cli import app
from quadsmc.figures import plots
from quadsmc.study.builtin import amplitude
from quadsmc.study.sweep import run_sweep

runner = CliRunner()
TINY = ["--set", "sim.horizon=0.05"]

#: names around the output ``r.parquet`` (and ``sim``, ``tu``) that a command may touch
NAMES = ["r.parquet", "r.parquet.parts", ".r.parquet.quadsmc-lock", ".r.parquet.lock",
         ".r.parquet.tmp-1", ".r.parquet.quadsmc-tmp-1-abcdefabcdef", "r-compare.csv",
         "r-report.html", "r-drivers.png", "r-success-map.png", "sim", ".sim.quadsmc-lock",
         "tu", "paper.toml"]
#: what a name may hold before the command runs
KINDS = ["bytes", "dir", "link-file", "link-dir", "copy-result", "copy-part", "copy-parts-dir",
         "copy-sim-dir", "copy-figure", "copy-parts-dir-plus"]

COMMANDS = {
    "amplitude": ["amplitude", "--n", "4", *TINY, "--out", "{w}/r.parquet", "-q"],
    "amplitude-overwrite": ["amplitude", "--n", "4", *TINY, "--out", "{w}/r.parquet",
                            "--overwrite", "-q"],
    "amplitude-resume": ["amplitude", "--n", "4", *TINY, "--out", "{w}/r.parquet", "--resume",
                         "-q"],
    "amplitude-plot": ["amplitude", "--n", "4", *TINY, "--out", "{w}/r.parquet", "--plot",
                       "--overwrite", "-q"],
    "compare": ["compare", "--n", "4", "--controllers", "do_ntsmc,pid", *TINY,
                "--out", "{w}/r.parquet", "--overwrite", "-q"],
    "simulate": ["simulate", "--out", "{w}/sim", *TINY, "--overwrite", "-q"],
    "simulate-parts": ["simulate", "--out", "{w}/r.parquet.parts", *TINY, "--overwrite", "-q"],
    "plot": ["plot", "{w}/r.parquet", "-q"],
    "report": ["report", "{w}/r.parquet"],
    "summarize": ["summarize", "{w}/r.parquet.parts"],
    "init": ["init", "paper", "{w}/paper.toml"],
}


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    """Genuine quadsmc files and directories, to be copied (as a user would)."""
    root = tmp_path_factory.mktemp("art")
    res = root / "q.parquet"
    assert runner.invoke(app, ["amplitude", "--n", "4", *TINY, "--out", str(res),
                               "-q"]).exit_code == 0
    import matplotlib.figure
    plots.save_figure(matplotlib.figure.Figure(figsize=(1, 1)), root / "q-drivers")
    d = amplitude(n=8, seed=1, base={"sim.horizon": 0.05})

    def stop(todo, compute):
        for i, (a, b) in enumerate(todo):
            if i == 1:
                raise KeyboardInterrupt
            yield a, b, compute(a, b)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(d, root / "i.parquet", chunk_size=4, executor=stop)
    assert runner.invoke(app, ["simulate", "--out", str(root / "sim"), *TINY,
                               "-q"]).exit_code == 0
    return {"result": res, "parts": root / "i.parquet.parts",
            "part": root / "i.parquet.parts" / "part-000000000-000000004.parquet",
            "sim": root / "sim", "figure": next(root.glob("q-*.png"))}


def _make(path: Path, kind: str, art: dict, outside: Path) -> None:
    if kind == "bytes":
        path.write_bytes(b"a user's file: " + path.name.encode())
    elif kind == "dir":
        path.mkdir()
        (path / "notes.txt").write_text("mine")
        (path / "part-000000000-000000004.parquet").write_bytes(b"looks like a part")
    elif kind == "link-file":
        path.symlink_to(outside / "precious.txt")
    elif kind == "link-dir":
        path.symlink_to(outside / "folder", target_is_directory=True)
    elif kind == "copy-result":
        shutil.copy2(art["result"], path)
    elif kind == "copy-part":
        shutil.copy2(art["part"], path)
    elif kind == "copy-figure":
        shutil.copy2(art["figure"], path)
    elif kind in ("copy-parts-dir", "copy-parts-dir-plus"):
        subprocess.run(["cp", "-a", str(art["parts"]), str(path)], check=True)
        if kind == "copy-parts-dir-plus":
            (path / "mine.txt").write_text("mine")
    elif kind == "copy-sim-dir":
        subprocess.run(["cp", "-a", str(art["sim"]), str(path)], check=True)


state = st.dictionaries(st.sampled_from(NAMES), st.sampled_from(KINDS), max_size=5)
commands = st.lists(st.sampled_from(sorted(COMMANDS)), min_size=1, max_size=3)


def _check(art, entries, cmds):
    with tempfile.TemporaryDirectory() as top, pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots, "_save", quick_save)
        top = Path(top)
        w, outside = top / "w", top / "outside"
        w.mkdir()
        outside.mkdir()
        (outside / "precious.txt").write_text("precious")
        (outside / "folder").mkdir()
        (outside / "folder" / "deep.txt").write_text("deep")
        for name, kind in entries.items():
            _make(w / name, kind, art, outside)
        before = snapshot(top)
        for c in cmds:
            args = [a.format(w=w) for a in COMMANDS[c]]
            r = runner.invoke(app, args)
            assert r.exit_code in (0, 2), (c, entries, r.exit_code, r.output)
            if r.exit_code == 2:
                lines = r.stderr.strip().splitlines()
                assert len(lines) == 1 and lines[0].startswith("error: "), (c, r.stderr)
            assert "Traceback" not in r.output, (c, r.output)
        after = snapshot(top)
        changed = {k: (v if not isinstance(v, bytes) else len(v)) for k, v in before.items()
                   if after.get(k) != v}
        assert not changed, (entries, cmds, sorted(changed))


FAST = settings(max_examples=15, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@FAST
@given(entries=state, cmds=commands)
def test_users_files_are_byte_identical_after_any_command(artifacts, entries, cmds):
    _check(artifacts, entries, cmds)


@pytest.mark.slow
@settings(FAST, max_examples=300, derandomize=False)
@given(entries=state, cmds=commands)
def test_users_files_are_byte_identical_after_any_command_long(artifacts, entries, cmds):
    _check(artifacts, entries, cmds)
