"""Recognition: the command line on clouds rendered outside the pipeline, and bad input."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dsq.cloud.io import write_cloud_ply
from dsq.config import load_params
from dsq.estimate.recognition import merge_small_parts
from dsq.metrics.iou import iou_dsqs_mesh
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.render.views import render_mesh
from dsq.shape.primitive import primitives_from_json
from tests.conftest import ROOT, run_in


def _rendered_sphere(radius: float = 0.03, view: int = 5, camera: bool = False):
    """An icosphere rendered by the project's camera from one view: mesh, points (n, 3), and
    with ``camera`` the optical centre (3,)."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    mesh = LabelledMesh(np.asarray(sphere.vertices), np.asarray(sphere.faces), np.zeros(len(sphere.faces), np.int64))
    settings = RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))
    views, _ = render_mesh(mesh, "test-sphere", settings)
    if camera:
        return sphere, views[view].points.astype(np.float64), views[view].camera_pose[:3, 3].copy()
    return sphere, views[view].points.astype(np.float64)


def _recognise(args: list[str], cwd: Path) -> "subprocess.CompletedProcess":  # noqa: F821
    return run_in([sys.executable, "-m", "dsq", "recognise", *args], cwd, timeout=300)


def test_sphere_round_trip_with_the_tiny_model(tiny_repo: Path, tmp_path: Path) -> None:
    sphere, points, camera = _rendered_sphere(camera=True)
    # Move the cloud to an arbitrary frame: the command must answer in that frame.
    rotation = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])
    rotation[:3, 3] = [0.3, -0.2, 0.5]
    cloud = points @ rotation[:3, :3].T + rotation[:3, 3]
    viewpoint = rotation[:3, :3] @ camera + rotation[:3, 3]
    write_cloud_ply(tmp_path / "sphere.ply", cloud)
    out, mesh, png = tmp_path / "shapes.json", tmp_path / "union.ply", tmp_path / "view.png"
    run = _recognise([str(tmp_path / "sphere.ply"), "--out", str(out), "--mesh", str(mesh), "--png", str(png),
                      "--viewpoint=" + ",".join(f"{v:.6f}" for v in viewpoint),
                      "--models", str(tiny_repo / "data/models")], tiny_repo)
    assert run.returncode == 0, run.stderr[-2000:]
    dsqs = primitives_from_json(out.read_text())
    assert json.loads(run.stdout)["primitives"] and all(d.score is not None for d in dsqs)
    moved_sphere = sphere.copy().apply_transform(rotation)
    iou = iou_dsqs_mesh(dsqs, moved_sphere, 64)
    assert iou > 0.8, f"IoU {iou:.3f} with {len(dsqs)} parts"
    union = trimesh.load(mesh, force="mesh")
    assert union.is_watertight and union.volume > 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "content,message",
    [
        (None, "no such file"),
        (np.zeros((0, 3)), "empty"),
        (np.full((100, 3), np.nan), "NaN"),
        (np.random.default_rng(0).normal(size=(20, 3)) * 0.05, "at least 50"),
        (np.random.default_rng(1).normal(size=(500, 3)) * 100.0, "millimetres"),
    ],
    ids=["missing", "empty", "nan", "few", "millimetres"],
)
def test_bad_clouds_get_one_line(tmp_path: Path, content: np.ndarray | None, message: str) -> None:
    path = tmp_path / "cloud.npy"
    if content is not None:
        np.save(path, content)
    run = _recognise([str(path)], ROOT)  # data/models or the shipped weights: the cloud is refused first
    assert run.returncode == 2
    assert run.stderr.startswith("error: ") and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert message.lower() in run.stderr.lower()


def test_missing_models_get_one_line(tmp_path: Path) -> None:
    _, points = _rendered_sphere()
    np.save(tmp_path / "cloud.npy", points)
    run = _recognise([str(tmp_path / "cloud.npy"), "--models", str(tmp_path / "no-models")], ROOT)
    assert run.returncode == 2 and "model file not found" in run.stderr and run.stderr.count("\n") == 1


def test_merge_small_parts_relabels_to_nearest_large_part() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal(size=(200, 3)) * 0.01
    b = rng.normal(size=(200, 3)) * 0.01 + [0.1, 0, 0]
    stray = np.array([[0.095, 0, 0], [0.005, 0, 0]])
    points = np.concatenate([a, b, stray])
    labels = np.concatenate([np.zeros(200, int), np.ones(200, int), [2, 3]])
    merged = merge_small_parts(points, labels, 30)
    assert merged[-2] == 1 and merged[-1] == 0 and set(merged) == {0, 1}
    assert np.array_equal(merge_small_parts(points[:400], labels[:400], 30), labels[:400])
