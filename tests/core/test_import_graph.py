"""The import graph of the core package ``granflow``: no cycles, and plugins only through the
registry (docs/architecture.md, "Layers").

Every ``import`` statement of every module counts, wherever it stands: at the top, inside a
function (a lazy import is still a dependency) or under ``if TYPE_CHECKING:`` (a type is one
too). Relative imports are resolved against the module's package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2] / "granflow"

#: core modules that still import a plugin package directly, each with the reason and the
#: issue that removes it; the test fails when one of them stops doing so (shrink the list)
KNOWN_PLUGIN_IMPORTS = {
    # bench knobs that need engine / model internals move to their plugins (issue 17, after
    # the kernel and model rewrites that edit these two files)
    ("granflow.bench.knobs_dem", "granflow_dem"),
    ("granflow.bench.knobs_micropolar", "granflow_model_micropolar"),
    ("granflow.bench.knobs_micropolar", "granflow_model_ns"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports (absolute names; ``from a import b`` gives ``a`` and, when
    ``a.b`` is a module of the package, ``a.b``)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    edges: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = {t for t in imports_of(path) if t in modules and t != name}
        # importing a submodule runs its package's __init__ first: not an edge of its own
        edges[name] = targets
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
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
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_every_kind_of_import():
    edges = graph()
    assert "granflow.config" in edges["granflow.plugin"]  # top level
    assert "granflow.trajectory" in edges["granflow.driver"]  # inside a function
    assert "granflow.data" in edges["granflow.plugin"]  # under TYPE_CHECKING
    assert len(edges) > 50


def test_the_core_has_no_import_cycles():
    found = cycles(graph())
    assert not found, "import cycles in granflow/: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def plugin_imports() -> set[tuple[str, str]]:
    found = set()
    for path in ROOT.rglob("*.py"):
        for target in imports_of(path):
            top = target.split(".")[0]
            if top.startswith("granflow_"):
                found.add((module_name(path), top))
    return found


def test_the_core_reaches_plugins_only_through_the_registry():
    unexpected = plugin_imports() - KNOWN_PLUGIN_IMPORTS
    assert not unexpected, f"core modules importing plugin packages: {sorted(unexpected)}"


@pytest.mark.parametrize("known", sorted(KNOWN_PLUGIN_IMPORTS))
def test_every_known_exception_is_still_needed(known):
    assert known in plugin_imports(), f"{known} no longer imports the plugin: drop it from the list"
