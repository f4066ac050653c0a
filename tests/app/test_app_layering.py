"""app/'s modules import each other one way: routes -> services -> plain state.

Read statically (every ``import app.x`` / ``from app.x import``, function-level and
TYPE_CHECKING ones included): the import graph has no cycle, the state imports no
service, and no service imports a route, the dependency module or the servers.
"""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[2] / "app"
SERVICES = ("app.camera", "app.camera_extract", "app.finetune", "app.player", "app.prefetch")
ABOVE_SERVICES = ("app.routers", "app.deps", "app.main", "app.server", "app.viewer")


def _module(path: Path) -> str:
    rel = path.relative_to(APP.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found |= {n for n in names if n == "app" or n.startswith("app.")}
    return found


def _graph() -> dict[str, set[str]]:
    files = {_module(p): p for p in APP.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in files and i != m} for m, p in files.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_app_import_graph_has_no_cycle():
    graph = _graph()
    assert len(graph) > 30 and "app.state" in graph  # the walk found the package
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_the_state_imports_no_service_and_services_no_route():
    graph = _graph()
    assert not {m for m in graph["app.state"] if m.startswith(SERVICES + ("app.services",))}
    for service in (*SERVICES, "app.services"):
        above = {m for m in graph[service] if m.startswith(ABOVE_SERVICES)}
        assert not above, f"{service} imports {above}"
