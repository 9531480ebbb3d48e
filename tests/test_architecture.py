"""Meta-tests: the numerical core imports only numpy, numba and math, every
public function is documented, and the repository cites nothing outside it."""
import ast
import inspect
from pathlib import Path

import quadsmc

CORE = Path(quadsmc.__file__).parent / "core"
ALLOWED = {"numpy", "numba", "math", "os"}  # os: the QUADSMC_NO_JIT switch in jit.py


def test_core_imports_nothing_but_numpy_numba_math():
    for path in CORE.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level > 0:  # relative: inside quadsmc.core
                    continue
                roots = [node.module.split(".")[0]]
            else:
                continue
            for r in roots:
                assert r in ALLOWED, f"{path.name} imports {r}"
                if r == "os":
                    assert path.name == "jit.py"


def test_public_api_is_documented():
    for name in quadsmc.__all__:
        obj = getattr(quadsmc, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert inspect.getdoc(obj), name


def test_the_repository_cites_no_file_outside_it():
    """docs/SPEC.md is the in-repo copy of the equations; nothing may send a
    reader to files that are not in the repository."""
    import subprocess
    root = Path(__file__).resolve().parents[1]
    files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True,
                           check=True).stdout.split()
    # spelled in pieces, so that this file does not cite them itself
    outside = ("STYLE" + ".md", "paper" + ".txt", "../" + "shared")
    hits = []
    for name in files:
        if not name.endswith((".py", ".md", ".toml", ".txt")):
            continue
        text = (root / name).read_text(errors="ignore")
        hits += [f"{name}: {o}" for o in outside if o in text]
    assert not hits, hits
