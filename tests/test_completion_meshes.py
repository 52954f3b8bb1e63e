"""The completion network's training meshes never include an evaluation mesh."""

from __future__ import annotations

from pathlib import Path

import pytest

from dsq.completion.data import split_sources, training_sources
from dsq.completion.meshes import TRAINING_URDFS, EvaluationMeshError, training_urdf
from dsq.eval.external import EVALUATION_URDFS, EXTERNAL_MESHES, HOUSEHOLD_TOYS
from tests.conftest import ROOT
from tests.test_dvc_deps import import_closure


def test_training_urdfs_leave_the_evaluation_range_out() -> None:
    assert set(TRAINING_URDFS).isdisjoint(range(100))
    assert set(TRAINING_URDFS).isdisjoint(EVALUATION_URDFS)
    for index in (0, 23, 99, 1000):
        with pytest.raises(EvaluationMeshError, match="reserved for evaluation"):
            training_urdf(index)


def test_training_sources_are_training_urdfs_and_synth_train_objects(tmp_path: Path) -> None:
    sources = training_sources(len(TRAINING_URDFS), None)
    assert len(sources) == 900
    assert all(s.source == "random_urdfs" and s.index >= 100 for s in sources)
    train, val = split_sources(sources)
    assert {s.index for s in train}.isdisjoint({s.index for s in val}) and len(val) == 90
    with pytest.raises(Exception, match="training meshes"):
        training_sources(901, None)


def test_train_complete_code_names_no_evaluation_mesh() -> None:
    """No module stage train_complete runs names a household or toy mesh of the tables, and only
    dsq/completion/meshes.py (the guarded reader) opens pybullet_data."""
    names = [Path(n).stem for n in HOUSEHOLD_TOYS] + [n for n in EXTERNAL_MESHES if n.startswith("random_urdfs")]
    for path in import_closure(ROOT / "stages" / "train_complete.py"):
        text = path.read_text()
        hits = [n for n in names if f"{n}.obj" in text or f"/{n}" in text]
        assert not hits, f"{path} names evaluation meshes {hits}"
        if path.name != "meshes.py":
            assert "import pybullet_data" not in text and "getDataPath" not in text, f"{path} reads pybullet_data"
