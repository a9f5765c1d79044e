"""The house's layering, read from the code's own imports: models -> synthesis -> systems -> sims.

Every import of a project module (module-level or inside a function) is an edge; an edge from a
lower layer to a higher one, or a circle among modules, fails with the modules named.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAMESPACE = "robust_dexterity"
LAYERS = ("models", "synthesis", "systems", "sims")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported_modules(path: Path, modules: set[str]) -> set[str]:
    """Project modules that ``path`` imports, as names without the namespace prefix."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}: relative import; use {NAMESPACE}.<layer>... instead")
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            top, _, rest = name.partition(".")
            if top in LAYERS:
                raise AssertionError(f"{path}: imports {name!r} outside the {NAMESPACE} namespace")
            if top == NAMESPACE and rest in modules:
                found.add(rest)
    return found


def import_graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for layer in LAYERS for p in (ROOT / layer).rglob("*.py")}
    return {name: _imported_modules(path, set(files)) - {name} for name, path in files.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    component = []
                    while True:
                        u = stack.pop()
                        on_stack.discard(u)
                        component.append(u)
                        if u == v:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on_stack.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on_stack:
                low[v] = min(low[v], index[w])
    return found


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_graph_is_read(graph):
    # A check that found no edges would pass vacuously: the house has well over a hundred.
    assert len(graph) > 50
    assert sum(len(deps) for deps in graph.values()) > 100
    assert "synthesis.dregion" in graph["synthesis.controllers"]


def test_no_module_imports_a_higher_layer(graph):
    upward = [
        f"{name} -> {dep}"
        for name, deps in graph.items()
        for dep in sorted(deps)
        if LAYERS.index(dep.split(".")[0]) > LAYERS.index(name.split(".")[0])
    ]
    assert not upward, "imports running upward:\n" + "\n".join(upward)


def test_no_import_circles(graph):
    found = circles(graph)
    assert not found, "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_the_circle_finder_finds_circles():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_every_package_folder_is_installed():
    """Each folder with an ``__init__.py`` under a layer is listed in pyproject's packages."""
    text = (ROOT / "pyproject.toml").read_text()
    for init in (p for layer in LAYERS for p in (ROOT / layer).rglob("__init__.py")):
        package = f"{NAMESPACE}." + _module_name(init)
        assert f'"{package}"' in text, f"{package} is missing from [tool.setuptools] packages"
