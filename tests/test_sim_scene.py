"""Tests for the simulated scene: collision geometry of DSQ objects, mass, settling, cameras,
and grasping motions (dsq/sim/collision.py, scene.py, motion.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import trimesh
from conftest import EXACT_PRIMITIVES, random_pose

from dsq.shape.implicit import log_implicit_posed
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface
from dsq.sim import ik, motion, panda, scene
from dsq.sim.collision import exact_kind, geometry_from_mesh, geometry_from_parts

DENSITY = 500.0


def exact(name: str, pose: np.ndarray | None = None) -> DSQ:
    return DSQ.from_named(pose=pose, label=name, **EXACT_PRIMITIVES[name][0])


def object_geoms(sim: scene.Scene) -> np.ndarray:
    return np.flatnonzero(sim.model.geom_bodyid == sim.object_body_id)


def world_pose(sim: scene.Scene, geom: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = sim.data.geom_xmat[geom].reshape(3, 3)
    pose[:3, 3] = sim.data.geom_xpos[geom]
    return pose


def placed(z: float = 0.2) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [0.5, 0.1, z]
    return pose


# --- collision geometry ---------------------------------------------------------------


def test_box_part_becomes_a_box_geom_with_its_half_sizes() -> None:
    part_pose = random_pose(np.random.default_rng(3))
    sim = scene.build_scene(geometry_from_parts([exact("box", part_pose)]), object_pose=placed())
    (g,) = object_geoms(sim)
    assert sim.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(sim.model.geom_size[g], [0.03, 0.04, 0.05])
    # The geom sits where the part's pose puts it inside the placed object.
    np.testing.assert_allclose(world_pose(sim, g), placed() @ part_pose, atol=1e-9)


def test_cylinder_and_ellipsoid_become_native_geoms() -> None:
    geometry = geometry_from_parts([exact("cylinder"), exact("ellipsoid", placed(0.1))])
    sim = scene.build_scene(geometry, object_pose=placed())
    cyl, ell = object_geoms(sim)
    assert sim.model.geom_type[cyl] == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(sim.model.geom_size[cyl][:2], [0.03, 0.06])  # radius, half height
    assert sim.model.geom_type[ell] == mujoco.mjtGeom.mjGEOM_ELLIPSOID
    np.testing.assert_allclose(sim.model.geom_size[ell], [0.03, 0.04, 0.05])


def test_exact_kind_needs_the_exact_parameters() -> None:
    assert exact_kind(exact("box")) == "box"
    assert exact_kind(exact("truncated_cone")) is None
    assert exact_kind(DSQ.from_named(a1=0.03, a2=0.02, a3=0.06, e1=0.1, e2=1.0)) is None  # elliptic
    assert exact_kind(DSQ.from_named(a1=0.03, a2=0.03, a3=0.06, e1=0.1, e2=1.0, k=0.01)) is None


def hull_planes(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hull = trimesh.convex.convex_hull(vertices)
    return hull.face_normals, np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])


@pytest.mark.parametrize("name", ["cone", "truncated_cone"])
def test_cones_become_convex_meshes_on_their_surface(name: str) -> None:
    dsq = exact(name, random_pose(np.random.default_rng(5)))
    geometry = geometry_from_parts([dsq])
    (piece,) = geometry.pieces
    assert piece.kind == "mesh"
    # Hull vertices lie on the DSQ surface, and the inscribed hull misses none of the
    # surface by more than 1 mm.
    apex = dsq.pose @ np.array([0.0, 0.0, dsq.params[2], 1.0])  # a cone's tip counts as outside
    off_apex = np.linalg.norm(piece.vertices - apex[:3], axis=1) > 1e-9
    assert np.abs(log_implicit_posed(piece.vertices[off_apex], dsq.params, dsq.pose)).max() < 1e-6
    normals, offsets = hull_planes(piece.vertices)
    points, _ = sample_surface(dsq, 2000, np.random.default_rng(0))
    assert (points @ normals.T - offsets).max() < 1e-3
    sim = scene.build_scene(geometry, object_pose=placed())
    (g,) = object_geoms(sim)
    assert sim.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH


@pytest.mark.parametrize("segments", [5, 8])
def test_torus_becomes_segments_covering_it(segments: int) -> None:
    dsq = exact("truncated_torus")
    geometry = geometry_from_parts([dsq], bend_segments=segments)
    assert len(geometry.pieces) == segments and all(p.kind == "mesh" for p in geometry.pieces)
    sim = scene.build_scene(geometry, object_pose=placed())
    geoms = object_geoms(sim)
    assert len(geoms) == segments and np.all(sim.model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_MESH)
    # Every surface point is inside some piece (within 0.5 mm), and the pieces add up to
    # the torus.
    points, _ = sample_surface(dsq, 3000, np.random.default_rng(1))
    excess = np.full(len(points), np.inf)
    for piece in geometry.pieces:
        normals, offsets = hull_planes(piece.vertices)
        excess = np.minimum(excess, (points @ normals.T - offsets).max(axis=1))
    assert excess.max() < 5e-4
    assert geometry.pieces_volume == pytest.approx(EXACT_PRIMITIVES["truncated_torus"][1], rel=0.03)


# --- mass -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(EXACT_PRIMITIVES))
def test_mass_is_density_times_volume(name: str) -> None:
    sim = scene.build_scene(geometry_from_parts([exact(name)]), object_pose=placed())
    mass = sim.model.body_mass[sim.object_body_id]
    assert mass == pytest.approx(DENSITY * EXACT_PRIMITIVES[name][1], rel=0.03)


def test_mass_of_overlapping_parts_counts_the_overlap_once() -> None:
    # A 6 × 8 × 10 cm box and a cylinder (r 3 cm, h 12 cm) whose lower 2 cm are inside it.
    cyl_pose = np.eye(4)
    cyl_pose[2, 3] = 0.05 + 0.06 - 0.02
    parts = [exact("box"), exact("cylinder", cyl_pose)]
    union = 0.06 * 0.08 * 0.10 + math.pi * 0.03**2 * 0.12 - math.pi * 0.03**2 * 0.02
    config = scene.SceneConfig(density=800.0)
    sim = scene.build_scene(geometry_from_parts(parts), config, object_pose=placed())
    assert sim.model.body_mass[sim.object_body_id] == pytest.approx(800.0 * union, rel=0.01)


def test_user_mesh_object() -> None:
    mesh = trimesh.creation.box((0.04, 0.05, 0.06))
    halves = [trimesh.creation.box((0.04, 0.05, 0.03)).apply_translation([0, 0, z]) for z in (-0.015, 0.015)]
    sim = scene.build_scene(geometry_from_mesh(mesh, halves), object_pose=placed())
    assert len(object_geoms(sim)) == 2
    assert sim.model.body_mass[sim.object_body_id] == pytest.approx(DENSITY * 0.04 * 0.05 * 0.06, rel=1e-6)
    with pytest.raises(ValueError, match="watertight"):
        geometry_from_mesh(trimesh.Trimesh(mesh.vertices, mesh.faces[:-2]))


# --- physics --------------------------------------------------------------------------


@pytest.mark.parametrize("table_top", [0.0, 0.1])
def test_box_dropped_on_the_table_settles_on_it(table_top: float) -> None:
    rng = np.random.default_rng(2)
    yaw = rng.uniform(-np.pi, np.pi)
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    pose[:3, 3] = [0.5, 0.15, table_top + 0.05 + 0.01]  # 1 cm above the table
    sim = scene.build_scene(geometry_from_parts([exact("box")]), scene.SceneConfig(table_top=table_top), pose)
    result = scene.settle(sim)
    assert result.settled and result.time < 1.0
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    corners = np.hstack([signs * [0.03, 0.04, 0.05], np.ones((8, 1))])
    world = corners @ result.pose.T
    assert world[:, 2].min() == pytest.approx(table_top, abs=2e-3)
    np.testing.assert_allclose(result.pose[:2, 3], pose[:2, 3], atol=2e-3)  # dropped flat: no sliding
    assert np.linalg.norm(scene.object_velocity(sim)) < 0.02


def test_simulation_is_deterministic() -> None:
    tilt = random_pose(np.random.default_rng(6))
    tilt[:3, 3] = 0.0
    torus = exact("truncated_torus", tilt)
    poses = []
    for _ in range(2):
        sim = scene.build_scene(geometry_from_parts([torus]), object_pose=placed(0.1))
        poses.append(scene.settle(sim, max_time=1.0).pose)
    np.testing.assert_array_equal(poses[0], poses[1])
    assert 0.0 < poses[0][2, 3] < 0.1  # it fell onto the table


def test_object_pose_round_trip() -> None:
    sim = scene.build_scene(geometry_from_parts([exact("cylinder")]), object_pose=placed())
    pose = random_pose(np.random.default_rng(4))
    pose[:3, 3] += [0.5, 0.0, 0.4]
    scene.set_object_pose(sim, pose)
    np.testing.assert_allclose(scene.object_pose(sim), pose, atol=1e-12)
    np.testing.assert_allclose(sim.data.xpos[sim.object_body_id], pose[:3, 3])
    assert not np.any(scene.object_velocity(sim))


def test_cameras_use_opencv_axes() -> None:
    config = scene.SceneConfig()
    sim = scene.build_scene(config=config)
    fixed = scene.camera_pose(sim, scene.FIXED_CAMERA)
    np.testing.assert_allclose(fixed, config.fixed_camera, atol=1e-9)
    # The default looks at the workspace centre along +z, with image y pointing downwards.
    ahead = np.linalg.inv(fixed) @ np.array([0.5, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(ahead[:2], 0.0, atol=1e-9)
    assert ahead[2] > 0 and fixed[2, 1] < 0
    hand = np.eye(4)
    hand[:3, :3] = sim.data.body(panda.HAND_BODY).xmat.reshape(3, 3)
    hand[:3, 3] = sim.data.body(panda.HAND_BODY).xpos
    hand_camera = scene.camera_pose(sim, scene.HAND_CAMERA)
    np.testing.assert_allclose(hand_camera, hand @ config.hand_camera, atol=1e-9)
    no_cameras = scene.build_scene(config=scene.SceneConfig(fixed_camera=None, hand_camera=None))
    assert no_cameras.model.ncam == 0


# --- motion ---------------------------------------------------------------------------


def top_down(position: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = position
    return pose


def test_close_on_a_4cm_box_stops_at_its_width_and_lifts_it() -> None:
    cube = DSQ.from_named(a1=0.02, a2=0.02, a3=0.02, e1=0.1, e2=0.1)
    resting = np.eye(4)
    resting[:3, 3] = [0.5, 0.0, 0.02]
    sim = scene.build_scene(geometry_from_parts([cube]), object_pose=resting)
    model, data = sim.model, sim.data
    above = ik.solve_ik(model, top_down([0.5, 0.0, 0.17]), base_qpos=data.qpos)
    grasp = ik.solve_ik(model, top_down([0.5, 0.0, 0.02]), [above.q], base_qpos=data.qpos)
    assert above.q is not None and grasp.q is not None
    np.testing.assert_allclose(motion.move_arm(model, data, above.q, 1.5), above.q, atol=2e-3)
    np.testing.assert_allclose(motion.move_arm(model, data, grasp.q, 1.0), grasp.q, atol=2e-3)
    assert not any(motion.finger_contacts(model, data, scene.OBJECT_BODY))
    width = motion.close_gripper(model, data)
    assert width == pytest.approx(0.04, abs=1.5e-3)
    assert motion.held_by_both_fingers(model, data, scene.OBJECT_BODY)
    motion.move_arm(model, data, above.q, 1.0)
    assert scene.object_pose(sim)[2, 3] == pytest.approx(0.17, abs=5e-3)
    assert motion.held_by_both_fingers(model, data, scene.OBJECT_BODY)
