"""Tests for stage ``render``: camera geometry, exactness of the ray-cast points, labels, the
noise model's statistics, the Parquet round trip, determinism and the stage CLI."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh

from dsq.config import ParamError
from dsq.objects.mesh_io import LabelledMesh, save_labelled_mesh
from dsq.render.camera import Intrinsics, camera_poses, look_at, view_directions
from dsq.render.noise import axial_sigma
from dsq.render.raycast import box_corners, pixel_window
from dsq.render.store import VIEW_SCHEMA, read_views
from dsq.render.views import (
    RenderInputError,
    RenderSettings,
    read_objects,
    render_mesh,
    render_objects,
)
from stages.render import main as stage_main

REPO = Path(__file__).resolve().parents[1]

PARAMS = {
    "seed": 0,
    "render": {
        "views": 16,
        "distance": 0.6,
        "camera": {"width": 640, "height": 576, "fx": 504.0, "fy": 504.0, "cx": 319.5, "cy": 287.5},
        "noise_scale": 1.0,
        "min_points": 200,
        "workers": 1,
    },
}


def params(**render: object) -> dict:
    """A copy of :data:`PARAMS` with some ``render`` keys replaced (``seed`` top-level)."""
    p = copy.deepcopy(PARAMS)
    if "seed" in render:
        p["seed"] = render.pop("seed")
    p["render"].update(render)
    return p


def settings(**render: object) -> RenderSettings:
    return RenderSettings.from_params(params(**render))


def labelled(parts: list[trimesh.Trimesh]) -> LabelledMesh:
    """Concatenate meshes; part i's faces get label i."""
    verts, faces, labels, base = [], [], [], 0
    for i, m in enumerate(parts):
        verts.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + base)
        labels.append(np.full(len(m.faces), i, np.int64))
        base += len(m.vertices)
    return LabelledMesh(np.concatenate(verts), np.concatenate(faces), np.concatenate(labels))


def two_boxes() -> LabelledMesh:
    """Box 0 on x < −0.005, box 1 on x > 0.005 (a 1 cm gap between them)."""
    a = trimesh.creation.box([0.06, 0.05, 0.08])
    a.apply_translation([-0.035, 0.0, 0.0])
    b = trimesh.creation.box([0.06, 0.05, 0.08])
    b.apply_translation([0.035, 0.0, 0.0])
    return labelled([a, b])


def sphere(radius: float = 0.05) -> LabelledMesh:
    return labelled([trimesh.creation.icosphere(subdivisions=3, radius=radius)])


def mug() -> LabelledMesh:
    """Boolean union of a cylinder (label 0) and a torus handle (label 1), off-centre."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=48)
    handle = trimesh.creation.torus(major_radius=0.03, minor_radius=0.008)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.05, 0.0, 0.0])
    union = trimesh.boolean.union([body, handle], engine="manifold")
    union.apply_translation([0.1, -0.05, 0.2])
    centroids = union.triangles_center - [0.1, -0.05, 0.2]
    part = (np.hypot(centroids[:, 0], centroids[:, 1]) > 0.0401).astype(np.int64)
    return LabelledMesh(np.asarray(union.vertices), np.asarray(union.faces), part)


def mesh_distance(mesh: LabelledMesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (n,) from points (n, 3) to the mesh surface (open3d, float32: loses
    ~1e-4 m on long sliver triangles, see :func:`face_distance`)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32))
    )
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def face_distance(mesh: LabelledMesh, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact (float64) distance (n,) from points (n, 3) to the triangles ``faces`` (n,)."""
    tri = mesh.vertices[mesh.faces[faces]]
    closest = trimesh.triangles.closest_point(tri, points.astype(np.float64))
    return np.linalg.norm(closest - points, axis=1)


def write_objects(root: Path, objects: dict[str, tuple[str, LabelledMesh]]) -> Path:
    """Write meshes and a minimal objects.parquet under ``root/data/objects``; mesh paths
    are relative to ``root``. Returns the objects directory."""
    obj_dir = root / "data" / "objects"
    rows = {"object_id": [], "class": [], "split": [], "mesh": []}
    for oid, (cls, mesh) in objects.items():
        rel = Path("data/objects/meshes") / f"{oid}.ply"
        save_labelled_mesh(root / rel, mesh)
        rows["object_id"].append(oid)
        rows["class"].append(cls)
        rows["split"].append("train")
        rows["mesh"].append(rel.as_posix())
    pq.write_table(pa.table(rows), obj_dir / "objects.parquet")
    return obj_dir


# ---------------------------------------------------------------------------- camera geometry


def test_view_directions_are_distinct_unit_vectors() -> None:
    d = view_directions(16)
    assert d.shape == (16, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    gaps = np.linalg.norm(d[:, None] - d[None], axis=2) + 10 * np.eye(16)
    assert gaps.min() > 0.3  # well spread, no duplicates
    np.testing.assert_array_equal(d, view_directions(16))  # deterministic
    assert abs(d.mean(axis=0)).max() < 0.1  # balanced over the sphere
    for n in (1, 2, 64):
        assert np.isfinite(camera_poses(np.zeros(3), 0.6, n)).all()


def test_camera_poses_are_rotations_looking_at_centre() -> None:
    centre = np.array([0.1, -0.2, 0.3])
    poses = camera_poses(centre, 0.6, 16)
    intr = Intrinsics(**PARAMS["render"]["camera"])
    for pose in poses:
        rot, eye = pose[:3, :3], pose[:3, 3]
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        np.testing.assert_allclose(np.linalg.norm(eye - centre), 0.6)
        np.testing.assert_allclose(rot[:, 2], (centre - eye) / 0.6, atol=1e-12)  # z looks at centre
        np.testing.assert_array_equal(pose[3], [0, 0, 0, 1])
        cam = (centre - eye) @ rot
        np.testing.assert_allclose(intr.project(cam[None])[0], [intr.cx, intr.cy], atol=1e-9)


def test_look_at_up_vector_never_degenerates() -> None:
    for direction in ([0, 0, 1], [0, 0, -1], [0, 1e-9, 1], [0, 1, 0]):
        pose = look_at(np.asarray(direction, float) * 0.6, np.zeros(3))
        assert np.isfinite(pose).all()
        np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)
    # ordinary views: image "down" (camera y) points against mesh +z
    pose = look_at(np.array([0.6, 0.0, 0.0]), np.zeros(3))
    assert pose[2, 1] < -0.99


# ------------------------------------------------------------------------ exactness of points


@pytest.mark.parametrize("make", [sphere, two_boxes, mug])
def test_exact_points_lie_on_mesh_and_face_camera(make) -> None:
    mesh = make()
    kept, dropped = render_mesh(mesh, "obj", settings(noise_scale=0.0))
    assert len(kept) == 16 and dropped == []
    for v in kept:
        assert v.points.dtype == np.float32 and v.labels.dtype == np.uint8
        assert len(v.points) > 1000
        # on the triangle it hit (exact float64 check) and so on the mesh
        assert face_distance(mesh, v.points, v.faces).max() < 1e-5
        # independent check with open3d's (float32) distance; tight where triangles are not slivers
        assert mesh_distance(mesh, v.points).max() < (1e-4 if make is mug else 1e-5)
        eye = v.camera_pose[:3, 3]
        assert np.all(np.einsum("ij,ij->i", v.normals, v.points - eye) < 0)
        np.testing.assert_array_equal(v.depth, v.exact_depth)


def test_labels_follow_the_part_that_was_hit() -> None:
    kept, _ = render_mesh(two_boxes(), "boxes", settings(noise_scale=0.0))
    both = 0
    for v in kept:
        x = v.points[:, 0]
        assert np.all(np.abs(x) > 0.005 - 1e-6)  # nothing inside the gap
        np.testing.assert_array_equal(v.labels, (x > 0).astype(np.uint8))
        both += len(np.unique(v.labels)) == 2
    assert both >= 8  # most views see both boxes


def test_depth_and_reprojection_match_the_pixels() -> None:
    s = settings(noise_scale=3.0)
    intr = s.intrinsics
    kept, _ = render_mesh(mug(), "mug", s)
    for v in kept:
        pose = v.camera_pose
        cam = (v.points.astype(np.float64) - pose[:3, 3]) @ pose[:3, :3]
        np.testing.assert_allclose(cam[:, 2], v.depth, atol=2e-6)  # float32 storage
        uv = intr.project(cam)
        np.testing.assert_allclose(uv, v.pixels, atol=0.01)
        assert np.all((uv > -0.5) & (uv < np.array([intr.width, intr.height]) - 0.5))
        assert not np.array_equal(v.depth, v.exact_depth)


def test_pixel_window_loses_no_hit() -> None:
    """The fast path (rays of the projected bounding box only) equals casting every pixel."""
    mesh = mug()
    s = settings(noise_scale=0.0, views=4)
    fast, _ = render_mesh(mesh, "mug", s)
    full, _ = render_mesh(mesh, "mug", s, full_image=True)
    for a, b in zip(fast, full):
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.labels, b.labels)


def test_pixel_window_edge_cases() -> None:
    intr = Intrinsics(**PARAMS["render"]["camera"])
    corners = box_corners(np.full(3, -1.0), np.full(3, 1.0))
    assert pixel_window(corners, look_at(np.zeros(3), np.array([1.0, 0, 0])), intr) == (0, 640, 0, 576)
    pose = look_at(np.zeros(3), np.array([1.0, 0, 0]))
    behind = box_corners(np.array([-3.0, -0.1, -0.1]), np.array([-2.0, 0.1, 0.1]))
    aside = box_corners(np.array([1.0, 5.0, -0.1]), np.array([1.2, 6.0, 0.1]))
    assert pixel_window(behind, pose, intr) == (0, 0, 0, 0)
    assert pixel_window(aside, pose, intr) == (0, 0, 0, 0)
    u0, u1, v0, v1 = pixel_window(aside - [0, 5.5, 0], pose, intr)  # in view: a finite window
    assert 0 < u0 < 320 < u1 < 640 and 0 < v0 < 288 < v1 < 576


# -------------------------------------------------------------------------------------- noise


@pytest.mark.parametrize("distance,scale", [(0.6, 1.0), (1.5, 2.0)])
def test_noise_has_the_model_standard_deviation(distance: float, scale: float) -> None:
    """A square facing the single camera: every exact depth equals ``distance``."""
    half = 0.3 * distance
    plane = trimesh.Trimesh(
        [[0, -half, -half], [0, half, -half], [0, half, half], [0, -half, half]], [[0, 1, 2], [0, 2, 3]]
    )
    mesh = labelled([plane])
    s = settings(views=1, distance=distance, noise_scale=scale)
    (v,), _ = render_mesh(mesh, "plane", s)
    np.testing.assert_allclose(v.camera_pose[:3, 3], [distance, 0, 0], atol=1e-12)
    np.testing.assert_allclose(v.exact_depth, distance, atol=1e-6)
    residual = v.depth - v.exact_depth
    sigma = float(axial_sigma(np.array(distance), scale))
    assert len(residual) > 50_000
    assert residual.std() == pytest.approx(sigma, rel=0.1)
    assert abs(residual.mean()) < 0.05 * sigma
    # the residual is along the ray: points stay on the plane's pixel rays, off the plane in x
    np.testing.assert_allclose(v.points[:, 0], -residual, atol=5e-6)


# --------------------------------------------------------------------- stage, files, reading


def test_params_are_validated() -> None:
    with pytest.raises(ParamError, match="render.distance"):
        settings(distance=5.0)
    with pytest.raises(ParamError, match="render.camera.cx"):
        RenderSettings.from_params(
            params(camera={**PARAMS["render"]["camera"], "cx": 700.0})
        )
    with pytest.raises(ParamError, match="render.views"):
        settings(views=0)
    with pytest.raises(ParamError, match="render.workers"):
        settings(workers=1.5)


def test_render_objects_writes_views_and_counts_drops(tmp_path: Path) -> None:
    obj_dir = write_objects(
        tmp_path,
        {"box_000": ("box", two_boxes()), "tiny_000": ("tiny", sphere(0.004)), "mug_000": ("mug", mug())},
    )
    out = tmp_path / "data" / "views"
    summary = render_objects(read_objects(obj_dir), settings(), out, root=tmp_path)
    names = sorted(p.name for p in out.iterdir())
    assert names == [".dsq-output", "box_000.parquet", "mug_000.parquet", "summary.json", "tiny_000.parquet"]
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["views"] == {"rendered": 48, "kept": 32, "dropped": 16}
    assert summary["per_class"]["tiny"] == {"objects": 1, "rendered": 16, "kept": 0, "dropped": 16}
    assert summary["per_class"]["box"]["kept"] == 16
    assert summary["points_per_view"]["min"] >= 200
    assert pq.read_schema(out / "box_000.parquet").remove_metadata().equals(VIEW_SCHEMA)
    assert read_views(out / "tiny_000.parquet") == []

    # the reader returns exactly what the renderer produced
    kept, _ = render_mesh(two_boxes(), "box_000", settings())
    views = read_views(out / "box_000.parquet")
    assert [v.view for v in views] == list(range(16))
    for v, r in zip(views, kept):
        assert (v.object_id, v.cls) == ("box_000", "box")
        assert v.points.dtype == np.float32 and v.points.shape == r.points.shape
        np.testing.assert_array_equal(v.points, r.points)
        np.testing.assert_array_equal(v.labels, r.labels)
        np.testing.assert_array_equal(v.camera_pose, r.camera_pose)
        np.testing.assert_array_equal(v.intrinsics, [504.0, 504.0, 319.5, 287.5, 640, 576])
    assert len(read_views(out)) == 32  # a directory reads every object


def _files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def test_outputs_are_deterministic_and_independent_of_workers(tmp_path: Path) -> None:
    objects = {f"obj_{i:03d}": ("mug" if i % 2 else "box", mug() if i % 2 else two_boxes()) for i in range(4)}
    table = read_objects(write_objects(tmp_path, objects))
    one = render_objects(table, settings(workers=1), tmp_path / "one", root=tmp_path)
    again = render_objects(table, settings(workers=1), tmp_path / "again", root=tmp_path)
    two = render_objects(table, settings(workers=2), tmp_path / "two", root=tmp_path)
    assert one == again == two
    assert _files(tmp_path / "one") == _files(tmp_path / "again") == _files(tmp_path / "two")
    render_objects(table, settings(seed=1), tmp_path / "seed1", root=tmp_path)
    assert _files(tmp_path / "seed1")["obj_000.parquet"] != _files(tmp_path / "one")["obj_000.parquet"]


def _run_stage(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "stages.render", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_stage_cli_writes_outputs(tmp_path: Path) -> None:
    write_objects(tmp_path, {"box_000": ("box", two_boxes())})
    (tmp_path / "params.yaml").write_text(json.dumps(params(views=4)))
    res = _run_stage(tmp_path)
    assert res.returncode == 0, res.stderr
    assert "4/4 views kept" in res.stdout
    assert len(read_views(tmp_path / "data" / "views" / "box_000.parquet")) == 4


def test_stage_cli_rejects_bad_param(tmp_path: Path) -> None:
    write_objects(tmp_path, {"box_000": ("box", two_boxes())})
    (tmp_path / "params.yaml").write_text(json.dumps(params(noise_scale=-1.0)))
    res = _run_stage(tmp_path)
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1
    assert "render.noise_scale" in res.stderr
    assert not (tmp_path / "data" / "views").exists()


def test_stage_rejects_missing_objects_and_bad_mesh(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(json.dumps(params()))
    assert stage_main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: objects table not found") and err.count("\n") == 1

    write_objects(tmp_path, {"box_000": ("box", two_boxes()), "bad_000": ("box", two_boxes())})
    (tmp_path / "data/objects/meshes/bad_000.ply").write_bytes(b"ply\nthis is not a mesh\n")
    assert stage_main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: object bad_000: cannot read mesh") and err.count("\n") == 1
    assert not (tmp_path / "data" / "views").exists()
    assert [p.name for p in (tmp_path / "data").iterdir()] == ["objects"]  # no temp dir left

    (tmp_path / "data/objects/meshes/bad_000.ply").unlink()
    with pytest.raises(RenderInputError, match="mesh file not found"):
        render_objects(read_objects("data/objects"), settings(), "data/views")
