"""docs/*.md stays true, as the README does (test_readme.py): every ```text
block of a doc that starts with ``$ `` is a transcript. Its ``$ `` lines are
commands (a trailing backslash continues one on the next line); the lines
after each, up to the next ``$ ``, must appear in what that command prints
(stdout and stderr, as a terminal shows them), in order, after the README's
masks (run times ``in N s``, ``(N samples/s)``, ``-YYYYMMDD-HHMMSS`` stamps)
and the doc masks below; ``...`` lines are skipped. A doc's commands run in
order, through bash (pipes, ``$PWD``, ``VAR=value`` prefixes work), in one fresh
temporary directory, with this interpreter's ``quadsweep`` first on PATH.

The one machine-dependent value the docs show besides times is the kernel
cache directory ``quadsweep warmup`` prints (docs/cluster.md): it is masked
(``cache: ...)``). cluster.md's first warmup points NUMBA_CACHE_DIR at the
fresh directory, so it really compiles and the "about 30 s" notice (the default
before any compile was measured there) is machine-independent.

The other docs' transcripts are real processes through bash: they run in the
slow tier (``--tier slow``). Docs whose commands take minutes (:data:`SLOW`:
the tuning run of robustness.md, the cold compile of cluster.md) are not run
by the test suite but by ``.ci/check-docs`` (this file as a script,
``--slow``), which ``.ci/run`` calls after it;
:func:`test_every_transcript_is_checked_somewhere` keeps that split complete.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from test_readme import _norm
from test_readme import first_missing as readme_first_missing

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: run by .ci/check-docs after the test suite (minutes each on two cores)
SLOW = ("cluster.md", "robustness.md")

#: machine-dependent parts of a line beyond test_readme's masks
_DOC_MASKS = [(re.compile(r"\bcache: [^)]*\)"), "cache: CACHE)")]


def _dnorm(line: str) -> str:
    line = _norm(line)
    for rx, sub in _DOC_MASKS:
        line = rx.sub(sub, line)
    return line


def transcripts(text: str) -> list[tuple[str, list[str]]]:
    """(command, shown output lines) of every ```text block starting with ``$ ``."""
    out = []
    for block in re.findall(r"```text\n(.*?)```", text, re.S):
        lines = block.rstrip("\n").splitlines()
        if not (lines and lines[0].startswith("$ ")):
            continue
        i = 0
        while i < len(lines):
            line = lines[i]
            assert line.startswith("$ "), f"output line before any command: {line!r}"
            cmd = line[2:]
            while cmd.rstrip().endswith("\\"):
                i += 1
                cmd = cmd.rstrip()[:-1].rstrip() + " " + lines[i].strip()
            i += 1
            shown = []
            while i < len(lines) and not lines[i].startswith("$ "):
                shown.append(lines[i])
                i += 1
            out.append((cmd, shown))
    return out


def first_missing(shown: list[str], printed: str) -> str | None:
    """The first shown line that is not in ``printed`` (in order), or None."""
    return readme_first_missing(shown, printed, norm=_dnorm)


def run(cmd: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg", "NO_COLOR": "1", "COLUMNS": "200",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    return subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=cwd, env=env, text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=1200)


def check(doc: str, cmd: str, shown: list[str], cwd: Path) -> str | None:
    """None if ``cmd`` succeeds and prints ``shown``, else what is wrong."""
    proc = run(cmd, cwd)
    if proc.returncode != 0:
        return f"{doc}: `{cmd}` exited {proc.returncode}:\n{proc.stdout}"
    miss = first_missing(shown, proc.stdout)
    if miss is not None:
        return f"{doc}: `{cmd}`: the doc shows\n  {miss}\nwhich is not in its output:\n{proc.stdout}"
    return None


def _docs_with_transcripts() -> list[str]:
    return sorted(p.name for p in DOCS.glob("*.md") if transcripts(p.read_text()))


def _cases(names):
    return [(name, k, cmd, shown) for name in names
            for k, (cmd, shown) in enumerate(transcripts((DOCS / name).read_text()))]


FAST = [n for n in _docs_with_transcripts() if n not in SLOW]


# --- the parser and the comparison, on made-up text --------------------------
def test_transcripts_join_continuations_and_split_commands():
    text = ("```text\n$ quadsweep run a \\\n      --n 5 \\\n   -q\nline 1\n...\nline 2\n"
            "$ quadsweep b\nline 3\n```\n```text\nnot a transcript\n```\n"
            "```sh\n$ quadsweep c\n```\n")
    assert transcripts(text) == [("quadsweep run a --n 5 -q", ["line 1", "...", "line 2"]),
                                 ("quadsweep b", ["line 3"])]


def test_a_stale_figure_is_a_failure():
    printed = ("sweep: 100 samples in 3.2 s (31 samples/s) -> results/a-20261217-101010.parquet\n"
               "do_ntsmc   500   86.2% [82.9, 88.9]\nkernels loaded in 0.9 s (cache: /x/y)\n")
    shown = ["sweep: 100 samples in 9.9 s (5 samples/s) -> results/a-20260101-000000.parquet",
             "...", "do_ntsmc 500 86.2% [82.9, 88.9]", "kernels loaded in 1.0 s (cache: /elsewhere)"]
    assert first_missing(shown, printed) is None
    stale = shown[:2] + ["do_ntsmc 500 86.3% [82.9, 88.9]"] + shown[3:]
    assert first_missing(stale, printed) == "do_ntsmc 500 86.3% [82.9, 88.9]"
    assert first_missing(shown[::-1], printed) is not None, "order matters"


def test_every_transcript_is_checked_somewhere():
    names = _docs_with_transcripts()
    assert set(SLOW) <= set(names), "a slow doc that no longer shows commands"
    assert "results.md" in FAST
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".ci/check-docs" in ci.split(".venv/bin/python -m pytest -q", 1)[1], \
        ".ci/run calls .ci/check-docs after the test suite"
    script = (ROOT / ".ci" / "check-docs").read_text()
    assert "tests/test_docs.py --slow" in script
    assert os.access(ROOT / ".ci" / "check-docs", os.X_OK)


# --- the fast docs' transcripts, run ------------------------------------------
@pytest.fixture(scope="module")
def workdirs(tmp_path_factory):
    return {name: tmp_path_factory.mktemp(name.removesuffix(".md")) for name in FAST}


# a doc's commands run in order in one directory: on one xdist worker
# (--dist loadgroup), in collection order
@pytest.mark.slow
@pytest.mark.parametrize("doc, k, cmd, shown",
                         [pytest.param(*c, marks=pytest.mark.xdist_group(f"docs-{c[0]}"),
                                       id=f"{c[0]}:{c[1]}") for c in _cases(FAST)])
def test_shown_output_is_what_the_command_prints(doc, k, cmd, shown, workdirs):
    problem = check(doc, cmd, shown, workdirs[doc])
    assert problem is None, problem


# --- the slow docs, for .ci/check-docs -----------------------------------------
def main(argv: list[str]) -> int:
    """``python tests/test_docs.py --slow`` (or doc names): run each doc's
    transcripts in a fresh directory; exit 1 if any shown line is not printed."""
    names = list(SLOW) if argv == ["--slow"] else [Path(a).name for a in argv]
    if not names:
        print("usage: test_docs.py --slow | DOC.md ...", file=sys.stderr)
        return 2
    failed = 0
    for name in names:
        cases = transcripts((DOCS / name).read_text())
        if not cases:
            print(f"{name}: no transcripts", file=sys.stderr)
            return 2
        with tempfile.TemporaryDirectory(prefix=f"docs-{name[:-3]}-") as tmp:
            for cmd, shown in cases:
                t = time.perf_counter()
                problem = check(name, cmd, shown, Path(tmp))
                dt = time.perf_counter() - t
                print(f"{'FAIL' if problem else 'ok  '} {name}: {cmd}  ({dt:.1f} s)", flush=True)
                if problem:
                    print(problem, file=sys.stderr)
                    failed += 1
    print(f"check-docs: {failed} failed" if failed else "check-docs: every shown line printed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
