"""Every package's face stays true: its docstring names each of its modules, and what its
``__all__`` lists exists."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGES = sorted(p.parent for p in (ROOT / "dsq").rglob("__init__.py") if p.parent != ROOT / "dsq")


@pytest.mark.parametrize("folder", PACKAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_docstring_names_every_module_and_all_is_true(folder: Path) -> None:
    name = ".".join(folder.relative_to(ROOT).parts)
    package = importlib.import_module(name)
    doc = package.__doc__ or ""
    modules = sorted(p.stem for p in folder.glob("*.py") if p.stem != "__init__")
    modules += sorted(p.name for p in folder.iterdir() if (p / "__init__.py").is_file())
    unnamed = [m for m in modules if not re.search(rf"\b{re.escape(m)}\b", doc)]
    assert not unnamed, f"{name}: the package docstring does not name {unnamed}"
    for exported in getattr(package, "__all__", []):
        assert hasattr(package, exported), f"{name}.__all__ lists {exported!r}, which it does not define"
