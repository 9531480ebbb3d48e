"""Meta-tests: the numerical core imports only numpy, numba and math (STYLE.md
habit 1), and every public function is documented."""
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
