"""The ceiling of a convex completion: free-space carving in closed form and on rendered views."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from dsq.estimate.table import TablePlane
from dsq.eval.ceiling import ceiling_iou, seen_empty
from dsq.metrics.iou import iou_meshes
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics, look_at
from dsq.render.raycast import box_corners, build_scene, cast_views, face_normals

INTR = Intrinsics(64, 48, 40.0, 40.0, 31.5, 23.5)


def test_points_in_front_of_a_wall_are_empty_and_behind_it_are_not() -> None:
    pose = np.eye(4)  # camera at the origin looking along +z; every pixel sees a wall at z = 1
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    pixels = np.c_[u.ravel(), v.ravel()]
    depth = np.ones(len(pixels))
    points = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.999], [0.0, 0.0, 1.5], [0.0, 0.0, -0.5], [5.0, 0.0, 1.0]])
    assert seen_empty(points, pose, INTR, pixels, depth, margin=0.004).tolist() == [True, False, False, False, False]
    # A pixel that saw nothing: the whole ray is empty, however far.
    hole = np.ones(len(pixels), bool)
    hole[np.flatnonzero((pixels[:, 0] == 32) & (pixels[:, 1] == 24))] = False
    far = np.array([[0.5 / 40.0 * 10.0, 0.5 / 40.0 * 10.0, 10.0]])  # projects onto pixel (32, 24)
    assert seen_empty(far, pose, INTR, pixels[hole], depth[hole])[0]
    assert not seen_empty(far, pose, INTR, pixels, depth)[0]


def _view(mesh: trimesh.Trimesh, eye: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    labelled = LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))
    pose = look_at(eye, mesh.bounds.mean(axis=0))
    hits = cast_views(build_scene(labelled, 1), pose[None], intr, box_corners(*mesh.bounds), face_normals(labelled))[0]
    return pose, hits.pixels, hits.depth


BIG = Intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)


def test_a_convex_object_reaches_its_own_hull() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    pose, pixels, depth = _view(box, np.array([0.4, 0.3, 0.3]), BIG)
    assert ceiling_iou(box, pose, BIG, pixels, depth) > 0.99


def test_carving_removes_the_notch_a_view_looks_into() -> None:
    # An L of three 5 cm cubes: its convex hull adds a half cube (IoU 3 / 3.5); a camera looking
    # into the notch sees it empty, so the carved hull is the L again.
    cubes = [trimesh.creation.box(extents=(0.05,) * 3, transform=trimesh.transformations.translation_matrix(t))
             for t in ([0, 0, 0], [0.05, 0, 0], [0, 0.05, 0])]
    from dsq.eval.external import body_union

    shape = body_union(trimesh.util.concatenate(cubes))
    assert iou_meshes(shape.convex_hull, shape) == pytest.approx(3 / 3.5, abs=0.02)
    pose, pixels, depth = _view(shape, np.array([0.35, 0.35, 0.1]), BIG)
    assert ceiling_iou(shape, pose, BIG, pixels, depth) > 0.95  # less the margin's 4 mm layer on the notch
    # Seen from the far side the notch is hidden behind the L, and the ceiling stays the hull's.
    pose, pixels, depth = _view(shape, np.array([-0.3, -0.3, 0.1]), BIG)
    assert ceiling_iou(shape, pose, BIG, pixels, depth) == pytest.approx(3 / 3.5, abs=0.03)


def test_the_table_cuts_the_hull_below_it() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))  # straddles z = 0
    pose, pixels, depth = _view(box, np.array([0.4, 0.3, 0.3]), BIG)
    assert ceiling_iou(box, pose, BIG, pixels, depth, table=TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)) \
        == pytest.approx(0.5, abs=0.03)
