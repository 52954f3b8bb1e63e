"""The package's floors: every module of ``dsq`` belongs to one floor, imports (anywhere in its
body, function-level imports included) point only to its own floor or below, and no two
modules import each other, directly or round a longer cycle (docs/ARCHITECTURE.md, "Floors")."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import ROOT

#: Floor → its units (a top-level module or a subpackage of ``dsq``), lowest first.
FLOORS: dict[str, tuple[str, ...]] = {
    "foundation": ("dsq", "dsq.errors", "dsq.dispatch", "dsq.seeding", "dsq.hardware", "dsq.fields", "dsq.methods",
                   "dsq.atomic", "dsq.input_limits", "dsq.environment", "dsq.params_schema", "dsq.config",
                   "dsq.tables", "dsq.outputs", "dsq.profile", "dsq.workers_ray", "dsq.workers"),
    "geometry": ("dsq.shape", "dsq.cloud"),
    "data": ("dsq.metrics", "dsq.objects", "dsq.render", "dsq.visualise", "dsq.trial_log", "dsq.body_union"),
    "learning": ("dsq.data", "dsq.nets"),
    "methods": ("dsq.train", "dsq.estimate", "dsq.grasp", "dsq.sim", "dsq.view_protocols", "dsq.completion"),
    "benchmarks": ("dsq.eval", "dsq.trials", "dsq.scene", "dsq.clutter"),
    "faces": ("dsq.report", "dsq.cli", "dsq.api", "dsq.ship_weights", "dsq.__main__"),
}
LEVEL = {unit: i for i, units in enumerate(FLOORS.values()) for unit in units}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / "dsq").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _unit(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def _imports(path: Path) -> set[str]:
    """The dsq modules ``path`` imports (``from a import b`` names a.b when b is a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found.update(n for n in names if n in MODULES)
    return found


GRAPH = {module: _imports(path) - {module} for module, path in MODULES.items()}


def test_every_module_has_a_floor() -> None:
    missing = sorted({_unit(m) for m in MODULES} - set(LEVEL))
    assert not missing, f"give these a floor in tests/test_floors.py and docs/ARCHITECTURE.md: {missing}"


def test_imports_point_down() -> None:
    upward = [f"{m} → {n}" for m, targets in GRAPH.items() for n in sorted(targets)
              if LEVEL[_unit(n)] > LEVEL[_unit(m)]]
    assert not upward, f"imports to a higher floor: {upward}"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def test_no_import_cycles() -> None:
    assert _cycles(GRAPH) == []


def test_the_cycle_finder_finds_cycles() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_report_reads_results_not_stage_code() -> None:
    """The report stage's code imports neither the evaluation's nor the trials' (so editing a
    figure reruns only ``report``, and editing a stage never reruns it through code alone)."""
    reached, todo = set(), [m for m in MODULES if _unit(m) == "dsq.report"]
    while todo:
        module = todo.pop()
        if module not in reached:
            reached.add(module)
            todo.extend(GRAPH[module])
    assert not {m for m in reached if _unit(m) in ("dsq.eval", "dsq.trials")}


#: Functions allowed past :data:`MAX_FUNCTION_LINES`: the report's template (one f-string).
LONG_TEMPLATES = {("dsq.report.reporting", "build_report")}
MAX_FUNCTION_LINES = 80


def test_functions_are_short() -> None:
    long = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES and (module, node.name) not in LONG_TEMPLATES:
                    long.append(f"{module}.{node.name}: {lines} lines")
    assert not long, f"split these (at most {MAX_FUNCTION_LINES} lines): {long}"
