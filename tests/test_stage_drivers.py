"""Every dvc.yaml stage has one driver, ``run_<stage>_stage``, that its entry point calls."""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
STAGES = list(yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"])


def _driver_imports(stage: str) -> list[tuple[str, str]]:
    """(module, name) of every ``run_*_stage`` that ``stages/<stage>.py`` imports from dsq."""
    tree = ast.parse((ROOT / "stages" / f"{stage}.py").read_text())
    return [
        (node.module, alias.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dsq")
        for alias in node.names
        if re.fullmatch(r"run_\w+_stage", alias.name)
    ]


def test_every_stage_calls_its_own_driver() -> None:
    assert STAGES == ["synth", "render", "shard", "train_seg", "train_fit", "train_complete", "evaluate", "grasp",
                      "clear_table", "report"]
    for stage in STAGES:
        imports = _driver_imports(stage)
        assert [name for _, name in imports] == [f"run_{stage}_stage"], stage
        module, name = imports[0]
        driver = getattr(importlib.import_module(module), name)
        assert inspect.isfunction(driver) and driver.__doc__, stage
        assert next(iter(inspect.signature(driver).parameters)) == "params", stage
        assert name in getattr(importlib.import_module(module), "__all__", [name]), stage  # public where curated


def test_architecture_names_every_driver() -> None:
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
    for stage in STAGES:
        module, name = _driver_imports(stage)[0]
        assert f"| {stage} | `{module}.{name}` |" in text, stage


def test_no_other_stage_drivers_exist() -> None:
    """A ``run_*_stage`` outside the table would be a second convention."""
    found = set()
    for path in (ROOT / "dsq").rglob("*.py"):
        found |= set(re.findall(r"^def (run_\w+_stage)\(", path.read_text(), flags=re.M))
    assert found == {f"run_{s}_stage" for s in STAGES}
