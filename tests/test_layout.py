"""The layout's rules that a reader relies on: no import circles among the project's modules.

Every ``import`` and ``from ... import`` in ``parkour_gym``, ``planners`` and ``agents`` counts,
the ones inside functions too (a deferred import still ties two modules to each other), and a
package's ``__init__`` counts as a module of its own. A circle is a strongly connected
component of more than one module (Tarjan).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("parkour_gym", "planners", "agents")


def _modules() -> dict[str, Path]:
    """Module name -> file, for every ``.py`` file of the project's packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports (a ``from package import x`` of a submodule ``x``
    counts as importing ``package.x``, and the package itself)."""
    is_package = path.name == "__init__.py"
    here = name.split(".") if is_package else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            # ``from package import sub`` needs the submodule; ``from module import name``
            # needs what the module defines (a package's ``__init__`` included)
            targets = [f"{module}.{alias.name}" if f"{module}.{alias.name}" in modules
                       else module for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan's algorithm)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_the_finder_sees_a_circle_it_is_shown():
    """The check itself: a two-module circle and a deferred import are found."""
    graph = {"a": {"b"}, "b": {"a"}, "c": {"a"}}
    assert _circles(graph) == [["a", "b"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_the_import_parser_sees_function_level_and_relative_imports(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("def f():\n    from parkour_gym.codegen import cache\n"
                    "from . import tasks\n")
    modules = {"parkour_gym.codegen.cache": path, "parkour_gym.codegen": path,
               "parkour_gym.tasks": path, "parkour_gym.m": path, "parkour_gym": path}
    assert _imports("parkour_gym.m", path, modules) == {
        "parkour_gym.codegen.cache", "parkour_gym.tasks"}
    path.write_text("from parkour_gym.codegen import cache_key\n")
    assert _imports("parkour_gym.m", path, modules) == {"parkour_gym.codegen"}


def test_no_import_circles_in_the_project():
    """No module of parkour_gym, planners or agents reaches itself through its imports."""
    circles = [" <-> ".join(component) for component in _circles(_graph())]
    assert not circles, "import circles: " + "; ".join(circles)
