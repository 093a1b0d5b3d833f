"""Each module has one job: no import cycle among a package's modules, none too long.

Imports are read from the source, those inside functions included: a lazy import that
closes a cycle is still two modules that need each other. The only such imports allowed
are the convenience methods of a data class that reach its file format
(:data:`LAZY_EDGES`, each with its reason); they must stay inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("push_envs", "forward_models", "evaluation")
MAX_LINES = 500
LONG_ALLOWED = {"forward_models/lwpr/_jit.py"}  # numba caches the compiled kernels per file
LAZY_EDGES = {
    ("push_envs.data.episode", "push_envs.data.hdf5"): "PushDataset.load / save",
    ("push_envs.data.episode", "push_envs.data.minari"): "PushDataset.from_minari",
    ("forward_models.base", "forward_models.io"): "BaseForwardModel.save / load",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(path: Path, name: str, known: set[str], *, top_only: bool = False) -> set[str]:
    """The project modules ``path`` (module ``name``) imports, by dotted name.

    ``top_only``: only the imports run when the module is imported (not those in functions).
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, *([base] if base else [])])
            # "from pkg import mod" imports the module pkg.mod if there is one
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name and not name.startswith(target + "."):
                found.add(target)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle_and_only_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycle_among_the_modules_of_a_package():
    modules = _modules()
    known = set(modules)
    graph = {name: _imports(path, name, known) for name, path in modules.items()}
    # a package's __init__ gathers its modules' public names: an edge into it is no cycle
    inits = {n for n, p in modules.items() if p.name == "__init__.py"}
    graph = {
        n: {m for m in deps if m not in inits and (n, m) not in LAZY_EDGES}
        for n, deps in graph.items()
    }
    assert _cycles(graph) == []


@pytest.mark.parametrize("edge", sorted(LAZY_EDGES))
def test_an_allowed_cycle_edge_is_a_lazy_import(edge):
    modules = _modules()
    importer, imported = edge
    assert imported in _imports(modules[importer], importer, set(modules)), "stale entry"
    top = _imports(modules[importer], importer, set(modules), top_only=True)
    assert imported not in top, f"{importer} imports {imported} when it is imported"


@pytest.mark.parametrize(
    "path", sorted(_modules().values()), ids=lambda p: str(p.relative_to(ROOT))
)
def test_no_module_is_over_the_length_a_reader_takes_in(path):
    rel = path.relative_to(ROOT).as_posix()
    lines = len(path.read_text().splitlines())
    assert rel in LONG_ALLOWED or lines <= MAX_LINES, f"{rel}: {lines} lines"


def test_test_files_have_unique_names():
    """Test files outside packages are imported by their base name: two would clash."""
    names = [p.name for p in (ROOT / "tests").rglob("*.py")]
    assert sorted({n for n in names if names.count(n) > 1}) == []
