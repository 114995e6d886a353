"""The import graph of the core package ``granflow``: no cycles, and plugins only through the
registry (docs/architecture.md, "Layers").

Every ``import`` statement of every module counts, wherever it stands: at the top, inside a
function (a lazy import is still a dependency) or under ``if TYPE_CHECKING:`` (a type is one
too). Relative imports are resolved against the module's package.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "granflow"


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, root: Path = ROOT) -> set[str]:
    """Every module ``path`` (in the package ``root``) imports (absolute names; ``from a import
    b`` gives ``a`` and, when ``a.b`` is a module of the package, ``a.b``)."""
    name = module_name(path, root)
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


def plugin_packages() -> set[str]:
    """Every top-level package of an installed plugin: the modules its entry points name in
    any of the registry's groups (third-party ones included), and the built-ins' folders."""
    from importlib.metadata import entry_points

    from granflow.plugin import KINDS

    found = {p.name for p in (ROOT.parent / "plugins").iterdir() if (p / "__init__.py").exists()}
    for group, _ in KINDS.values():
        for ep in entry_points(group=group):
            found.add(ep.module.partition(".")[0])
    return found - {"granflow"}


def plugin_imports(root: Path = ROOT) -> set[tuple[str, str]]:
    """(core module, plugin package) for every import of a plugin package in ``root``."""
    packages = plugin_packages()
    found = set()
    for path in root.rglob("*.py"):
        for target in imports_of(path, root):
            top = target.split(".")[0]
            if top in packages or top.startswith("granflow_"):
                found.add((module_name(path, root), top))
    return found


def test_the_core_reaches_plugins_only_through_the_registry():
    found = plugin_imports()
    assert not found, f"core modules importing plugin packages: {sorted(found)}"


def test_the_plugin_packages_include_every_built_in_and_kind():
    packages = plugin_packages()
    assert {"granflow_dem", "granflow_model_micropolar", "granflow_model_ns"} <= packages
    assert {"granflow_reader_h5md", "granflow_engine_lammps"} <= packages


def test_a_plugin_import_is_seen_wherever_it_stands(tmp_path):
    # the check itself: a lazy import, a type-only one and a from-import are all found
    package = tmp_path / "granflow"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "lazy.py").write_text("def f():\n    import granflow_dem.simulation\n")
    (package / "typed.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
        "    from granflow_model_ns.flow import Scales\n"
    )
    (package / "clean.py").write_text("from granflow import plugin\n")
    assert plugin_imports(package) == {
        ("granflow.lazy", "granflow_dem"),
        ("granflow.typed", "granflow_model_ns"),
    }
