"""The external objects of the out-of-distribution table, and the naive completions."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh

from dsq.config import load_params
from dsq.eval.external import (
    EXTERNAL_MESHES,
    SIZE_RANGE,
    external_mesh,
    external_samples,
    visible_box,
    visible_hull,
)
from dsq.metrics.iou import iou_meshes, mesh_occupancy
from dsq.render.settings import RenderSettings
from tests.conftest import ROOT


@pytest.mark.parametrize("name", EXTERNAL_MESHES)
def test_every_external_mesh_is_a_watertight_volume(name: str) -> None:
    assert external_mesh(name).is_volume


def test_samples_are_seeded_sized_and_seen_from_their_camera() -> None:
    settings = RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))
    names = EXTERNAL_MESHES[:2]
    a, b = (external_samples(0, 2, settings, names) for _ in range(2))
    assert [s.sample_id for s in a] == [s.sample_id for s in b] and len(a) == 4
    for x, y in zip(a, b):
        assert np.array_equal(x.points, y.points) and np.array_equal(x.pose, y.pose)
        scale = np.cbrt(abs(np.linalg.det(x.pose[:3, :3])))
        assert SIZE_RANGE[0] - 1e-9 <= scale * external_mesh(x.name).extents.max() <= SIZE_RANGE[1] + 1e-9
        # The view lies on the sample's mesh and the camera is outside it.
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(x.mesh.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(x.mesh.faces, np.uint32)))
        assert scene.compute_distance(o3d.core.Tensor(x.points.astype(np.float32))).numpy().max() < 0.01
        assert not mesh_occupancy(x.mesh, x.camera[None])[0]
    assert not np.array_equal(a[0].pose, a[1].pose)


def test_the_naive_completions_of_a_whole_sphere_are_close_to_it() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    points, _ = trimesh.sample.sample_surface_even(sphere, 3000, seed=0)
    assert iou_meshes(visible_hull(points), sphere) > 0.95
    assert abs(iou_meshes(visible_box(points), sphere) - np.pi / 6) < 0.05  # sphere in its bounding cube
