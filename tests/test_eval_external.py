"""The external objects of the out-of-distribution tables (free pose, tabletop), their ground
truth as the union of bodies, the naive completions, and that none of them enters training."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial import Delaunay

from dsq.config import load_params
from dsq.eval.external import (
    EXTERNAL_MESHES,
    PLACEMENT,
    SIZE_RANGE,
    TABLE,
    TABLETOP_CAMERA,
    body_union,
    external_mesh,
    external_samples,
    visible_box,
    visible_hull,
)
from dsq.metrics.iou import iou_meshes, mesh_occupancy
from dsq.render.settings import RenderSettings
from tests.conftest import ROOT
from tests.test_dvc_deps import import_closure

SETTINGS = RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))


@pytest.mark.parametrize("name", EXTERNAL_MESHES)
def test_every_external_mesh_is_one_watertight_volume(name: str) -> None:
    mesh = external_mesh(name)
    assert mesh.is_watertight and mesh.volume > 0.0


def test_the_table_has_forty_meshes_and_the_fixed_urdf_list() -> None:
    assert len(EXTERNAL_MESHES) == 40 == len(set(EXTERNAL_MESHES))
    urdfs = [n for n in EXTERNAL_MESHES if n.startswith("random_urdfs/")]
    assert urdfs == [f"random_urdfs/{i:03d}/{i:03d}.obj" for i in range(len(urdfs))] and len(urdfs) == 24


def test_two_overlapping_cubes_are_their_union() -> None:
    # Unit cubes at the origin and shifted by (0.5, 0.5, 0): they share a 0.5 × 0.5 × 1 block.
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0), transform=trimesh.transformations.translation_matrix([0.5, 0.5, 0]))
    raw = trimesh.util.concatenate([a, b])
    union = body_union(raw)
    assert union.is_watertight and union.volume == pytest.approx(2.0 - 0.25, abs=1e-9)
    overlap, single = np.array([[0.25, 0.25, 0.0]]), np.array([[-0.25, -0.25, 0.0]])
    assert not mesh_occupancy(raw, overlap)[0]  # ray parity on the raw bodies counts the overlap as empty
    assert mesh_occupancy(union, overlap)[0] and mesh_occupancy(union, single)[0]


def test_a_body_that_is_not_closed_is_refused() -> None:
    from dsq.eval.external import ExternalMeshError

    box = trimesh.creation.box()
    torn = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    with pytest.raises(ExternalMeshError, match="not a watertight volume"):
        body_union(trimesh.util.concatenate([torn, box.copy().apply_translation([3.0, 0, 0])]))


def _points_on_mesh(sample) -> float:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(sample.mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(sample.mesh.faces, np.uint32)))
    return float(scene.compute_distance(o3d.core.Tensor(sample.points.astype(np.float32))).numpy().max())


@pytest.mark.parametrize("protocol", ["free_pose", "tabletop"])
def test_samples_are_seeded_sized_and_seen_from_their_camera(protocol: str) -> None:
    names = EXTERNAL_MESHES[:2]
    a, b = (external_samples(0, 2, SETTINGS, names, (protocol,)) for _ in range(2))
    assert [s.sample_id for s in a] == [s.sample_id for s in b] and len(a) == 4
    for x, y in zip(a, b):
        assert np.array_equal(x.points, y.points) and np.array_equal(x.pose, y.pose)
        scale = np.cbrt(abs(np.linalg.det(x.pose[:3, :3])))
        assert SIZE_RANGE[0] - 1e-9 <= scale * external_mesh(x.name).extents.max() <= SIZE_RANGE[1] + 1e-9
        assert _points_on_mesh(x) < 0.01 and not mesh_occupancy(x.mesh, x.camera[None])[0]
        assert len(x.pixels) == len(x.depth) == len(x.points)
    assert not np.array_equal(a[0].pose, a[1].pose)


def test_tabletop_samples_rest_on_the_table_seen_by_the_trials_camera() -> None:
    from dsq.render.camera import look_at
    from dsq.sim.scene import SceneConfig
    from dsq.trials.trial import TrialSettings

    fixed = SceneConfig().fixed_camera
    assert np.allclose(look_at(*TABLETOP_CAMERA), fixed)
    trial = TrialSettings.__dataclass_fields__
    assert PLACEMENT == (trial["placement_x"].default, trial["placement_y"].default)
    for s in external_samples(0, 3, SETTINGS, ("duck.obj", "teddy2_VHACD_CHs.obj"), ("tabletop",)):
        assert s.table is TABLE and abs(s.mesh.bounds[0, 2]) < 1e-9  # resting on z = 0
        centre = s.mesh.bounds.mean(axis=0)
        assert PLACEMENT[0][0] <= centre[0] <= PLACEMENT[0][1] and PLACEMENT[1][0] <= centre[1] <= PLACEMENT[1][1]
        assert np.allclose(s.camera, TABLETOP_CAMERA[0]) and s.points[:, 2].min() > -0.01
        # A stable pose: the centre of mass lies above the footprint (the contact points' 2-D hull).
        foot = s.mesh.vertices[s.mesh.vertices[:, 2] < 1e-6][:, :2]
        assert len(foot) >= 3 and Delaunay(foot).find_simplex(s.mesh.center_mass[None, :2])[0] >= 0


def test_the_naive_completions_of_a_whole_sphere_are_close_to_it() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    points, _ = trimesh.sample.sample_surface_even(sphere, 3000, seed=0)
    assert iou_meshes(visible_hull(points), sphere) > 0.95
    assert abs(iou_meshes(visible_box(points), sphere) - np.pi / 6) < 0.05  # sphere in its bounding cube


def test_on_the_table_the_naive_completions_reach_down_to_it() -> None:
    # The top half of a box's surface resting on z = 0: the hull alone is the top half, the
    # hull extruded to the table (and the box on the table) the whole box.
    box = trimesh.creation.box(extents=(0.06, 0.04, 0.1), transform=trimesh.transformations.translation_matrix(
        [0, 0, 0.05]))
    points, _ = trimesh.sample.sample_surface_even(box, 4000, seed=0)
    top = points[points[:, 2] >= 0.05]
    assert iou_meshes(visible_hull(top), box) < 0.55
    assert iou_meshes(visible_hull(top, TABLE), box) > 0.95
    assert iou_meshes(visible_box(top, TABLE), box) > 0.95


def test_no_training_stage_reads_the_evaluation_meshes() -> None:
    """Stages synth to train_fit build and learn from procedural primitives alone: none of their
    code imports pybullet_data or opens its meshes (the household, toy and random_urdfs sets).
    Stage train_complete reads random_urdfs 100-999 only (tests/test_completion_meshes.py)."""
    import ast

    for stage in ("synth", "render", "shard", "train_seg", "train_fit"):
        for path in import_closure(ROOT / "stages" / f"{stage}.py"):
            tree = ast.parse(path.read_text())
            imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
            imported |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
            strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
            assert not any(m.split(".")[0] == "pybullet_data" for m in imported), f"{stage} imports it in {path}"
            assert not any("random_urdfs/" in t or t.endswith(".obj") for t in strings), f"{stage} names a mesh in {path}"
