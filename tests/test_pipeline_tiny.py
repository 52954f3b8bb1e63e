"""The whole pipeline on the ``tiny`` profile, through ``dvc repro``, in a copy of the repo."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pyarrow.parquet as pq

from dsq.data.schema import column_points, read_split
from dsq.objects.splits import SPLIT_NAMES
from dsq.config import load_params
from tests.conftest import run_in


def test_outputs_exist_and_are_consistent(tiny_repo: Path) -> None:
    params = load_params(tiny_repo / "params.yaml")
    n_objects = len(params["synth"]["classes"]) * params["synth"]["objects_per_class"]
    objects = pq.read_table(tiny_repo / "data/objects/objects.parquet")
    assert objects.num_rows == n_objects
    for mesh in objects.column("mesh").to_pylist():
        assert (tiny_repo / mesh).is_file()
    views = json.loads((tiny_repo / "data/views/summary.json").read_text())
    assert views["views"]["kept"] + views["views"]["dropped"] == views["views"]["rendered"] == n_objects * 16
    ids_by_split = {}
    for split in SPLIT_NAMES:
        seg = read_split(tiny_repo / "data/shards/seg", split)
        assert seg.num_rows > 0
        assert column_points(seg, "points").shape[1:] == (256, 3)
        ids_by_split[split] = set(seg.column("object_id").to_pylist())
        fit = read_split(tiny_repo / "data/shards/fit", split)
        assert set(fit.column("primitive").to_pylist()) <= {
            "box", "cylinder", "ellipsoid", "cone", "truncated_cone", "truncated_torus"
        }
    assert not (ids_by_split["train"] & ids_by_split["val"]) and not (ids_by_split["train"] & ids_by_split["test"])
    assert not (ids_by_split["val"] & ids_by_split["test"])


def test_repro_is_up_to_date_and_a_stage_reruns(tiny_repo: Path) -> None:
    status = run_in([sys.executable, "-m", "dvc", "status"], tiny_repo)
    assert status.returncode == 0 and "up to date" in status.stdout
    before = (tiny_repo / "data/objects/objects.parquet").read_bytes()
    run = run_in([sys.executable, "-m", "dvc", "repro", "-f", "-s", "synth"], tiny_repo)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tiny_repo / "data/objects/objects.parquet").read_bytes() == before


def test_training_outputs(tiny_repo: Path) -> None:
    seg = json.loads((tiny_repo / "reports/train/seg_metrics.json").read_text())
    fit = json.loads((tiny_repo / "reports/train/fit_metrics.json").read_text())
    assert 0.0 <= seg["test_accuracy"] <= 1.0 and 1 <= seg["best_epoch"]
    assert 0.0 <= fit["test_iou_mesh_mean_over_primitives"] <= 1.0
    for name in ("seg_curves.csv", "fit_curves.csv"):
        lines = (tiny_repo / "reports/train" / name).read_text().splitlines()
        assert lines[0].startswith("epoch,train_loss") and len(lines) >= 2
    assert (tiny_repo / "data/models/seg.pt").is_file() and (tiny_repo / "data/models/fit.pt").is_file()
