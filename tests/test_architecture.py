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


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """Module -> the package modules it imports, at any depth of the file
    (imports inside functions included). ``sources`` maps a dotted module
    name to its text; a package is named without ``.__init__``."""
    graph = {}
    for name, text in sources.items():
        is_pkg = name in {m.rsplit(".", 1)[0] for m in sources if "." in m} or name == "quadsmc"
        pkg = name if is_pkg else name.rsplit(".", 1)[0]
        out = set()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in sources]
                # "from pkg import a, b": the submodules a and b, and pkg itself only
                # for the names that are not submodules
                found = subs + ([mod] if len(subs) < len(node.names) else [])
            else:
                continue
            out |= {m for m in found if m in sources and m != name}
        graph[name] = out
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of two or more modules (Tarjan), sorted."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def package_sources() -> dict[str, str]:
    root = Path(quadsmc.__file__).parent
    out = {}
    for path in root.rglob("*.py"):
        parts = path.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path.read_text()
    return out


def test_the_graph_finds_a_cycle_hidden_in_a_function():
    """The checker itself: a cycle closed by an import inside a function, and
    one through ``from . import``, are found; a chain is not a cycle."""
    srcs = {"p": "", "p.a": "from p.b import f\n", "p.b": "def f():\n    from . import c\n",
            "p.c": "import p.a\n", "p.d": "from p import a\n"}
    assert cycles(import_graph(srcs)) == [["p.a", "p.b", "p.c"]]
    srcs["p.c"] = ""
    assert cycles(import_graph(srcs)) == []


def test_the_package_has_no_import_cycle():
    graph = import_graph(package_sources())
    assert len(graph) > 40 and "quadsmc.cli.base" in graph["quadsmc.cli"]
    assert cycles(graph) == []
