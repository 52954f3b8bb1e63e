"""Scenes: a ray-cast frame of a table with three objects, seen from 0.7 m at 40° elevation —
the table plane, the objects' masks, the whole pipeline in the robot's frame, the command
line and its one-line refusals."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from dsq import cli
from dsq.render.camera import Intrinsics
from dsq.scene.segmentation import depth_components, segment_depth
from dsq.scene.synthetic import KINECT_NFOV, mask_ious, orbit_pose, render_tabletop
from dsq.seeding import rng_for
from tests.conftest import ROOT, run_in

WEIGHTS = ROOT / "dsq" / "weights"


def _standing(mesh: trimesh.Trimesh, x: float, y: float) -> trimesh.Trimesh:
    mesh.apply_translation((x, y, -mesh.bounds[0, 2]))
    return mesh


def _objects() -> list[trimesh.Trimesh]:
    """A box, a slim cylinder and a 12 cm-wide low cylinder, which the hand cannot span."""
    box = trimesh.creation.box(extents=(0.06, 0.05, 0.12))
    box.apply_transform(trimesh.transformations.rotation_matrix(0.5, (0, 0, 1)))
    return [_standing(box, 0.0, -0.17), _standing(trimesh.creation.cylinder(0.03, 0.10, sections=48), 0.05, 0.0),
            _standing(trimesh.creation.cylinder(0.06, 0.05, sections=64), -0.02, 0.17)]


@pytest.fixture(scope="module")
def frame():
    return render_tabletop(_objects(), orbit_pose(0.7, math.radians(40.0)), KINECT_NFOV, rng_for(0, "test-scene"))


@pytest.fixture(scope="module")
def recogniser():
    from dsq.estimate.recognition import Recogniser

    return Recogniser.load(WEIGHTS, "cpu")


def test_the_table_and_each_object_are_found(frame) -> None:
    segmentation = segment_depth(frame.depth, frame.intrinsics)
    rotation, eye = frame.camera_pose[:3, :3], frame.camera_pose[:3, 3]
    up = rotation.T @ np.array([0.0, 0.0, 1.0])  # the table's normal in the camera frame
    plane = segmentation.table.plane
    assert math.degrees(math.acos(min(1.0, float(plane.normal @ up)))) < 1.0
    assert abs(plane.offset - eye[2]) < 0.003  # the camera's height above the table top
    masks = np.stack([segmentation.mask(k) for k in range(len(segmentation.objects))])
    assert len(masks) == 3
    ious = mask_ious(masks, frame.labels, 3)
    assert np.all(ious >= 0.5), ious


def test_depth_components_cut_at_depth_jumps() -> None:
    depth = np.full((4, 6), 0.7)
    depth[:, 3:] = 0.75  # 5 cm behind: another surface
    mask = np.ones_like(depth, dtype=bool)
    mask[0, 0] = False
    labels = depth_components(depth, mask)
    assert labels[0, 0] == -1 and len(np.unique(labels[mask])) == 2
    assert np.all(labels[:, :3][mask[:, :3]] == labels[1, 0]) and np.all(labels[:, 3:] == labels[0, 3])


def test_run_scene_in_the_robot_frame(frame, recogniser) -> None:
    from dsq.grasp.hand import load_panda_hand, table_collisions
    from dsq.grasp.hand_points import points_in_hand
    from dsq.scene.pipeline import run_scene

    result = run_scene(frame.depth, frame.intrinsics, recogniser, camera_pose=frame.camera_pose, max_grasps=5)
    assert result.frame == "robot" and len(result.objects) == 3
    np.testing.assert_allclose(result.table.normal, [0, 0, 1], atol=0.02)
    assert abs(result.table.offset) < 0.003
    truth = [m.bounds.mean(axis=0) for m in _objects()]
    hand = load_panda_hand()
    for obj in result.objects:
        centre = np.mean([d.pose[:3, 3] for d in obj.dsqs], axis=0)
        nearest = min(range(3), key=lambda i: np.linalg.norm(truth[i][:2] - centre[:2]))
        assert np.linalg.norm(truth[nearest][:2] - centre[:2]) < 0.03
        u0, v0, u1, v1 = obj.bbox
        assert obj.mask[v0:v1, u0:u1].sum() == obj.mask.sum() == len(obj.points)
        if nearest == 2:  # 12 cm across: no grasp fits
            assert obj.grasps == [] and obj.note
            continue
        assert 1 <= len(obj.grasps) <= 5 and obj.note is None
        poses = np.stack([g.pose for g in obj.grasps])
        openings = np.array([g.opening for g in obj.grasps])
        assert not table_collisions(hand, poses, openings, result.table.point, result.table.normal).any()
        others = np.concatenate([o.points for o in result.objects if o is not obj])
        assert not points_in_hand(hand, poses, openings, others).any()
    scores = [r.score for r in result.ranking]
    assert scores == sorted(scores, reverse=True) and len(scores) == sum(len(o.grasps) for o in result.objects)
    best_object, best_grasp = result.best()
    assert best_grasp is best_object.grasps[0]
    assert set(result.timings) == {"segment", "recognise", "grasp", "total"}


def _write_inputs(folder: Path, depth: np.ndarray, intrinsics: Intrinsics, pose: np.ndarray | None = None) -> list[str]:
    """The frame as a millimetre PNG and CameraInfo JSON (and a pose JSON): their arguments."""
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(folder / "depth.png")
    k = [intrinsics.fx, 0, intrinsics.cx, 0, intrinsics.fy, intrinsics.cy, 0, 0, 1]
    (folder / "k.json").write_text(json.dumps({"K": k, "width": intrinsics.width, "height": intrinsics.height}))
    args = [str(folder / "depth.png"), "--intrinsics", str(folder / "k.json")]
    if pose is not None:
        (folder / "t.json").write_text(json.dumps(pose.tolist()))
        args += ["--camera-pose", str(folder / "t.json")]
    return args


def test_the_command_line_writes_the_scene(frame, tmp_path: Path) -> None:
    out, png, mesh = tmp_path / "scene.json", tmp_path / "scene.png", tmp_path / "scene.ply"
    args = _write_inputs(tmp_path, frame.depth, frame.intrinsics, frame.camera_pose)
    run = run_in([sys.executable, "-m", "dsq", "scene", *args, "--out", str(out), "--png", str(png), "--mesh",
                  str(mesh), "--models", str(WEIGHTS), "--device", "cpu", "--max-grasps", "3"], ROOT, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    document = json.loads(out.read_text())
    assert json.loads(run.stdout) == document
    assert document["frame"] == "robot" and len(document["objects"]) == 3
    assert all(o["primitives"] and len(o["bbox"]) == 4 and len(o["grasps"]) <= 3 for o in document["objects"])
    assert document["ranking"] and "note" in document["objects"][0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Image.open(png).size == (frame.intrinsics.width, frame.intrinsics.height)
    assert trimesh.load(mesh, force="mesh").is_watertight
    assert "object " in run.stderr and "no collision-free grasp" in run.stderr


def _floating_box() -> np.ndarray:
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.1))
    box.apply_translation((0.0, 0.0, 0.1))
    return render_tabletop([box], orbit_pose(), KINECT_NFOV, rng_for(1, "test-scene"), table=False).depth


@pytest.mark.parametrize("case,message", [
    ("size", "the intrinsics say 320 × 576"),
    ("zeros", "no pixel has a depth"),
    ("floating", "no table found"),
    ("empty", "no object on the table"),
])
def test_bad_frames_get_one_line_and_write_nothing(frame, tmp_path: Path, capsys, case: str, message: str) -> None:
    intrinsics, depth = frame.intrinsics, frame.depth
    if case == "size":
        intrinsics = Intrinsics(320, 576, 504.0, 504.0, 159.5, 287.5)
    elif case == "zeros":
        depth = np.zeros_like(depth)
    elif case == "floating":
        depth = _floating_box()
    elif case == "empty":
        depth = render_tabletop([], orbit_pose(), KINECT_NFOV, rng_for(2, "test-scene")).depth
    outputs = [tmp_path / "scene.json", tmp_path / "scene.png", tmp_path / "scene.ply"]
    args = _write_inputs(tmp_path, depth, intrinsics)
    code = cli.main(["scene", *args, "--out", str(outputs[0]), "--png", str(outputs[1]), "--mesh", str(outputs[2]),
                     "--models", str(WEIGHTS)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not any(p.exists() for p in outputs)
