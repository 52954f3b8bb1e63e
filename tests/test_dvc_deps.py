"""dvc.yaml lists the code its stages run: every module a stage imports (transitively, inside
the project, including imports inside functions) is covered by one of that stage's ``deps``,
and every data path a stage reads or writes is on its ``cmd:`` line."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

from tests.conftest import ROOT

PROJECT_PACKAGES = ("dsq", "stages")
STAGES = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def _module_file(name: str) -> Path | None:
    base = ROOT.joinpath(*name.split("."))
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return base.with_suffix(".py") if base.with_suffix(".py").is_file() else None


def _imported_names(path: Path) -> set[str]:
    """Every project module name that ``path`` imports anywhere in its body (absolute imports;
    ``from a.b import c`` yields a.b and a.b.c, since c may be a module)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.split(".")[0] in PROJECT_PACKAGES)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] in PROJECT_PACKAGES:
                names.add(node.module)
                names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def import_closure(start: Path) -> set[Path]:
    """The project files (absolute paths) that running ``start`` may execute: its imports,
    theirs, and the ``__init__.py`` of every package on the way."""
    seen: set[Path] = set()
    # ``python -m stages.x`` runs the package's __init__ before the stage module.
    todo = [start] + [d / "__init__.py" for d in start.parents if d != ROOT and ROOT in d.parents
                      and (d / "__init__.py").is_file()]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for name in _imported_names(path):
            parts = name.split(".")
            for depth in range(1, len(parts) + 1):
                found = _module_file(".".join(parts[:depth]))
                if found is not None and found not in seen:
                    todo.append(found)
    return seen


def _paths(entries: list) -> list[str]:
    return [e if isinstance(e, str) else next(iter(e)) for e in entries]


def _covered(path: str, deps: list[str]) -> bool:
    return any(path == d or path.startswith(d.rstrip("/") + "/") for d in deps)


def test_the_closure_follows_function_level_imports() -> None:
    closure = {p.relative_to(ROOT).as_posix() for p in import_closure(ROOT / "stages" / "evaluate.py")}
    # evaluate imports the estimators inside its worker functions; both must be found.
    assert "dsq/estimate/recognition.py" in closure and "dsq/estimate/icp.py" in closure
    assert "dsq/__init__.py" in closure and "stages/__init__.py" in closure


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_every_imported_module_is_a_dependency(stage: str) -> None:
    deps = _paths(STAGES[stage]["deps"])
    closure = sorted(p.relative_to(ROOT).as_posix() for p in import_closure(ROOT / "stages" / f"{stage}.py"))
    missing = [p for p in closure if not _covered(p, deps)]
    assert not missing, f"stage {stage}: add to its deps in dvc.yaml: {missing}"


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_data_paths_are_on_the_cmd_line(stage: str) -> None:
    spec = STAGES[stage]
    tokens = set(spec["cmd"].split())
    data = [p for p in _paths(spec["deps"]) if not p.startswith(("dsq", "stages"))]
    for path in data + _paths(spec.get("outs", [])):
        parts = path.split("/")
        # A file inside an output folder named on the line (reports/eval/…) needs no mention.
        named = any("/".join(parts[:i]) in tokens for i in range(1, len(parts) + 1))
        assert named, f"stage {stage}: {path} is not on its cmd line: {spec['cmd']}"
    assert "--params params.yaml" in spec["cmd"]
