"""Package layers: no import cycle between the project's units, and the documented direction.

A unit is ``monitor.<subpackage or top-level module>`` or ``replay.<module>``. The graph is
read with ``ast`` from the sources of ``monitor/`` and ``replay/``: every ``import`` and
``from ... import`` anywhere in a module (also inside functions), relative imports resolved.
Imports inside one unit are not edges.

Direction (bottom to top): the physics (``monitor.engine``, ``monitor.dynamics``) imports
nothing else of the project (dynamics: engine only); ``monitor.signal`` imports only engine;
``replay`` (MCAP reading, writing, playback) only engine, signal and acquisition; the virtual
bench never imports the estimators or the node, nor they the bench; the CLI's commands are
imported by the CLI only. ``monitor.errors`` (the root of the user-caused errors) is a leaf:
it imports nothing of the project, and every unit may import it.
"""
from __future__ import annotations

import ast
import functools
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("monitor", "replay")
#: the leaf every unit may import (it imports nothing of the project)
LEAF = "monitor.errors"


def _unit(module: str) -> str | None:
    """The unit of a dotted module name (None: outside the project, or a package root)."""
    parts = module.split(".")
    if parts[0] not in PACKAGES or len(parts) < 2:
        return None
    return ".".join(parts[:2])


def _module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_package else parts), is_package


def _imported(node: ast.AST, module: str, is_package: bool) -> list[str]:
    """Dotted names an import statement reaches (for ``from X import a``: X.a as well, so a
    submodule imported from its package counts as that submodule)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[:len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    return [target] + [f"{target}.{a.name}" for a in node.names if a.name != "*"]


@functools.cache
def import_graph() -> dict[str, dict[str, list[str]]]:
    """``{unit: {imported unit: ["path:line", ...]}}`` over monitor/ and replay/."""
    graph: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            module, is_package = _module_name(path)
            src = _unit(module) or module
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
                names = _imported(node, module, is_package)
                # "from monitor import batch" names the unit monitor.batch; "from .x import y"
                # names .x (and .x.y, the same unit)
                for dst in {u for u in map(_unit, names) if u is not None}:
                    if dst != src:
                        graph[src][dst].append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return graph


def find_cycle(graph) -> list[str] | None:
    """One cycle of the graph as [a, b, ..., a], or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state:
            found = visit(u)
            if found:
                return found
    return None


def _where(graph, cycle: list[str]) -> str:
    return "\n".join(f"  {a} -> {b}: {', '.join(graph[a][b][:3])}" for a, b in zip(cycle, cycle[1:]))


def test_find_cycle_finds_one():
    g = {"a": {"b": ["x:1"]}, "b": {"c": ["x:2"]}, "c": {"a": ["x:3"]}, "d": {"a": ["x:4"]}}
    assert find_cycle(g) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": []}, "b": {}}) is None


def test_relative_and_function_local_imports_are_edges():
    graph = import_graph()
    # monitor/commands/*.py import the node inside their run functions
    assert "monitor.node" in graph["monitor.commands"]
    # monitor/analysis.py imports the identification with relative imports
    assert "monitor.identify" in graph["monitor.analysis"]


def test_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle " + " -> ".join(cycle) + "\n" + _where(graph, cycle)


def _allowed(graph, unit_prefix: str, allowed: set[str]) -> list[str]:
    bad = []
    for src, dsts in graph.items():
        if src == unit_prefix or src.startswith(unit_prefix + "."):
            for dst, where in dsts.items():
                if dst not in allowed | {LEAF} and not dst.startswith(unit_prefix + "."):
                    bad.append(f"{src} -> {dst}: {', '.join(where[:3])}")
    return bad


def test_the_error_root_is_a_leaf():
    graph = import_graph()
    assert dict(graph.get(LEAF, {})) == {}
    # and it is used: the physics' errors derive from it
    assert LEAF in graph["monitor.engine"] and LEAF in graph["monitor.dynamics"]


def test_physics_imports_nothing_above_it():
    graph = import_graph()
    assert _allowed(graph, "monitor.engine", set()) == []
    assert _allowed(graph, "monitor.dynamics", {"monitor.engine"}) == []


def test_signal_imports_only_the_engine():
    assert _allowed(import_graph(), "monitor.signal", {"monitor.engine"}) == []


def test_replay_imports_only_engine_signal_acquisition():
    allowed = {"monitor.engine", "monitor.signal", "monitor.acquisition"}
    assert _allowed(import_graph(), "replay", allowed) == []


def test_bench_does_not_import_the_estimators_or_the_node():
    deps = import_graph()["monitor.bench"]
    assert not {"monitor.identify", "monitor.diagnose", "monitor.analysis", "monitor.worker", "monitor.node"} & set(deps)


def test_the_estimators_do_not_import_the_bench():
    """The virtual bench is a data source: the evaluation harnesses that run the estimators
    on it live in ``monitor.evaluate``, above both."""
    graph = import_graph()
    bad = [f"{src} -> monitor.bench: {', '.join(graph[src]['monitor.bench'][:3])}"
           for src in ("monitor.identify", "monitor.diagnose", "monitor.analysis", "monitor.worker")
           if "monitor.bench" in graph[src]]
    assert bad == []


def test_only_the_cli_imports_the_commands():
    graph = import_graph()
    bad = [f"{src} -> {dst}: {', '.join(where[:3])}" for src, dsts in graph.items() for dst, where in dsts.items()
           if dst in ("monitor.cli", "monitor.commands") and src not in ("monitor.cli", "monitor.commands")]
    assert bad == []
    assert "monitor.cli" not in graph["monitor.commands"]
