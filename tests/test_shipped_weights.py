"""The weights shipped in the package: they load, they recognise, and the CLI says it used them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import trimesh

from dsq.cli import SHIPPED_MODELS
from dsq.cloud.io import write_cloud_ply
from dsq.config import load_params
from dsq.estimate.recognition import Recogniser
from dsq.metrics.iou import iou_dsqs_mesh
from dsq.nets.model_file import FORMAT_VERSION, load_payload
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.render.views import render_mesh
from dsq.shape.primitive import primitives_from_json
from tests.conftest import ROOT, run_in

BOX = trimesh.creation.box((0.06, 0.08, 0.12))


def _box_view() -> tuple[np.ndarray, np.ndarray]:
    mesh = LabelledMesh(np.asarray(BOX.vertices), np.asarray(BOX.faces), np.zeros(len(BOX.faces), np.int64))
    views, _ = render_mesh(mesh, "test-box", RenderSettings.from_params(load_params(ROOT / "params.yaml")))
    return views[4].points.astype(np.float64), views[4].camera_pose[:3, 3].copy()


def test_the_shipped_weights_are_current_small_and_carded() -> None:
    sizes = [(SHIPPED_MODELS / n).stat().st_size for n in ("seg.pt", "fit.pt", "complete.pt")]
    assert sum(sizes) <= 20 * 1024 * 1024
    assert load_payload(SHIPPED_MODELS / "fit.pt", "fitting")["format"] == FORMAT_VERSION
    assert load_payload(SHIPPED_MODELS / "complete.pt", "completion")["format"] == FORMAT_VERSION
    card = (SHIPPED_MODELS / "MODEL_CARD.md").read_text()
    assert "Test metrics" in card and "commit" in card
    assert "## Completion network" in card and "Out-of-distribution tables" in card


def test_the_shipped_weights_recognise_a_rendered_box() -> None:
    points, camera = _box_view()
    dsqs = Recogniser.load(SHIPPED_MODELS, "cpu").recognise(points, camera)
    assert dsqs and iou_dsqs_mesh(dsqs, BOX, 64) > 0.6


def test_the_cli_falls_back_to_the_shipped_weights_and_says_so(tmp_path: Path) -> None:
    points, camera = _box_view()
    write_cloud_ply(tmp_path / "box.ply", points)
    run = run_in([sys.executable, "-m", "dsq", "recognise", str(tmp_path / "box.ply"), "--out", str(tmp_path / "o.json"),
                  "--viewpoint=" + ",".join(f"{v:.6f}" for v in camera)], tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"models: {SHIPPED_MODELS} (shipped" in run.stderr
    assert primitives_from_json((tmp_path / "o.json").read_text()) and json.loads(run.stdout)["primitives"]
