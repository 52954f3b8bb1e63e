"""The Bullet replay of a grasp: Coulomb's law at the pads, the friction combination rule,
the object's mass properties against MuJoCo's, determinism, and the replayed sequence."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pybullet as p
import pytest

from dsq.shape.primitive import DSQ
from dsq.sim import bullet_replay as br
from dsq.sim.collision import CollisionPiece, ObjectGeometry, geometry_from_parts
from dsq.sim.physics import TrialPhysics
from dsq.sim.scene import SceneConfig, build_scene

HALF = 0.025  # the 5 cm cube's half size
G = br.GRAVITY


def cube(half: float = HALF) -> ObjectGeometry:
    volume = 8.0 * half**3
    return ObjectGeometry([CollisionPiece("box", np.full(3, half), np.eye(4), volume)], volume)


def at(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [x, y, z]
    return pose


def top_grasp(x: float, y: float, z: float) -> np.ndarray:
    """The §6 frame of a grasp from above: approach z down, closing y along world y."""
    pose = at(x, y, z)
    pose[:3, :3] = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]  # columns x, y, z
    return pose


GRASP = top_grasp(0.5, 0.0, HALF)  # across the cube's middle
PATH, DURATIONS = br.trial_hand_path(GRASP, lift=0.10, carry_z=0.30, bin_xy=(0.3, -0.5))


def replay(mass: float, physics: TrialPhysics, object_pose: np.ndarray | None = None) -> br.ReplayOutcome:
    pose = at(0.5, 0.0, HALF) if object_pose is None else object_pose
    return br.replay_grasp(cube(), mass, pose, GRASP, 2 * HALF, physics, 0.0, PATH, DURATIONS)


def test_a_light_box_grasped_across_its_middle_is_held_through_lift_and_carry() -> None:
    out = replay(0.2, TrialPhysics())
    assert out.held_after_lift and out.held_after_carry and out.held and out.failure_stage is None
    assert out.lift_m == pytest.approx(0.10, abs=2e-3)
    assert out.drift_m < 2e-3
    # The pads stop on the faces (the finger mesh's pad face lies 0.13 mm inside y = 0).
    assert out.closed_width == pytest.approx(2 * HALF, abs=5e-4)


def test_a_heavy_box_on_slippery_pads_slips() -> None:
    # 2 kg (19.6 N) against 2 · 0.05 · 70 N = 7 N of friction.
    out = replay(2.0, TrialPhysics(finger_friction=0.05))
    assert not out.held_after_lift and not out.held and out.failure_stage == "slipped_on_lift"
    assert out.lift_m < 0.01


@pytest.mark.parametrize("ratio, held", [(1.5, True), (0.75, False)])
def test_the_pads_hold_what_coulomb_friction_can_carry(ratio: float, held: bool) -> None:
    # Two pads squeezing with F each hold at most 2 μ F: the box's weight m g on either side.
    physics = TrialPhysics(finger_friction=0.1)
    mass = 2 * physics.finger_friction * physics.grip_force / (ratio * G)
    assert replay(mass, physics).held_after_lift is held


def test_nothing_between_the_fingers_is_not_held() -> None:
    out = replay(0.2, TrialPhysics(), object_pose=at(0.9, 0.5, HALF))
    assert not out.held
    assert out.closed_width < 1e-3  # the fingers closed on nothing
    assert abs(out.lift_m) < 1e-3


def test_the_replay_is_deterministic() -> None:
    first, second = replay(0.2, TrialPhysics()), replay(0.2, TrialPhysics())
    assert first == second


def test_a_light_block_squeezed_by_the_grip_force_is_held_as_at_a_four_times_finer_step() -> None:
    # A Duplo brick's block (31.8 × 31.8 × 19.2 mm, 6.4 g): 2 μ F = 70 N against 0.06 N of
    # weight. At 2 ms and 100 iterations Bullet let it slip out of the squeeze.
    half = np.array([0.0159, 0.0159, 0.0096])
    volume = 8.0 * float(np.prod(half))
    block = ObjectGeometry([CollisionPiece("box", half, np.eye(4), volume)], volume)
    grasp = top_grasp(0.5, 0.0, half[2])
    path, durations = br.trial_hand_path(grasp, lift=0.10, carry_z=0.30, bin_xy=(0.3, -0.5))
    outcomes = [br.replay_grasp(block, 0.0064, at(0.5, 0.0, half[2]), grasp, 2 * half[1], TrialPhysics(), 0.0,
                                path, durations, numerics=numerics)
                for numerics in (br.ReplayNumerics(), br.ReplayNumerics(br.TIMESTEP / 4, 100))]
    assert [o.held for o in outcomes] == [True, True]
    assert all(o.drift_m < 0.01 for o in outcomes)


def test_the_client_runs_at_the_step_and_iterations_asked_for() -> None:
    with br.bullet_client(br.ReplayNumerics(5e-4, 150)) as client:
        engine = p.getPhysicsEngineParameters(physicsClientId=client)
    assert engine["fixedTimeStep"] == pytest.approx(5e-4)
    assert engine["numSolverIterations"] == 150
    assert br.ReplayNumerics(1e-3, 300).steps(0.05) == 50
    assert br.ReplayNumerics(1e-3, 300).steps(1e-5) == 1  # at least one step


@pytest.mark.parametrize("timestep, iterations", [(0.0, 100), (-1e-3, 100), (0.02, 100), (1e-3, 0)])
def test_replay_numerics_out_of_range_are_refused(timestep: float, iterations: int) -> None:
    with pytest.raises(ValueError, match="replay numerics"):
        br.ReplayNumerics(timestep, iterations)


def _push(object_friction: float | None, pair: tuple[float, float] | None, push: float) -> float:
    """Effective μ of the cube pushed along the table by ``push`` × its weight for 0.4 s:
    (F − m a) / (m g) from the distance it slid. Either the module's mapping for
    ``object_friction``, or the raw coefficients ``pair`` (object, table)."""
    mass, seconds = 0.2, 0.4
    physics = TrialPhysics(object_friction=object_friction or 0.5)
    with br.bullet_client() as client:
        table = br.create_table(client, 0.0, physics)
        obj = br.create_object(client, cube(), mass, at(0.0, 0.0, HALF), physics)
        if pair is not None:
            p.changeDynamics(obj.body, -1, lateralFriction=pair[0], physicsClientId=client)
            p.changeDynamics(table, -1, lateralFriction=pair[1], physicsClientId=client)
        for _ in range(50):
            p.stepSimulation(physicsClientId=client)
        start = obj.pose()[:3, 3]
        direction = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)  # diagonal: a pyramid cone would show
        for _ in range(int(round(seconds / br.TIMESTEP))):
            centre = p.getBasePositionAndOrientation(obj.body, physicsClientId=client)[0]
            p.applyExternalForce(obj.body, -1, (push * mass * G * direction).tolist(), centre, p.WORLD_FRAME,
                                 physicsClientId=client)
            p.stepSimulation(physicsClientId=client)
        slid = float(np.linalg.norm((obj.pose()[:3, 3] - start)[:2]))
    acceleration = 2.0 * slid / seconds**2
    return push - acceleration / G


def test_bullet_multiplies_the_two_bodies_friction_coefficients() -> None:
    # Object 0.5, table 0.6: product 0.30, against min 0.5, max 0.6, mean 0.55.
    assert _push(None, (0.5, 0.6), 0.6) == pytest.approx(0.30, abs=0.01)


def test_the_mapping_gives_the_object_on_the_table_its_own_friction() -> None:
    assert _push(0.3, None, 0.6) == pytest.approx(0.30, abs=0.01)
    assert _push(0.3, None, 0.25) == pytest.approx(0.25, abs=1e-3)  # below μ m g: it stays


def test_every_pair_with_the_object_gets_mujocos_coefficients() -> None:
    physics = TrialPhysics(finger_friction=0.7, object_friction=0.4, rolling=0.003)
    bodies = br.contact_coefficients(physics)
    f_o, s_o, r_o = bodies["object"]

    def combined(other: str) -> tuple[float, float, float]:  # btManifoldResult's rules
        f, s, r = bodies[other]
        return f * f_o, s * f_o + s_o * f, r * f_o + r_o * f

    assert combined("finger") == pytest.approx((0.7, physics.finger[1], 0.0))
    assert combined("table") == pytest.approx((0.4, physics.object[1], 0.003))
    assert combined("palm") == pytest.approx((1.0, 0.005, 0.003))  # MuJoCo's max with its defaults


def _composite(obj: br.BulletObject) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass (3,) and inertia (3, 3) of the built body, object frame, from
    pybullet's own per-link data (every link frame is the object frame)."""
    links = range(-1, obj.links)
    infos = [p.getDynamicsInfo(obj.body, link, physicsClientId=obj.client) for link in links]
    masses = np.array([info[0] for info in infos])
    centres = np.array([info[3] for info in infos])
    com = masses @ centres / masses.sum()
    tensor = np.zeros((3, 3))
    for m, centre, info in zip(masses, centres, infos):
        rotation = np.array(p.getMatrixFromQuaternion(info[4])).reshape(3, 3)
        d = centre - com
        tensor += rotation @ np.diag(info[2]) @ rotation.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    return float(masses.sum()), com, tensor


def test_the_built_body_has_the_mass_centre_and_inertia_mujoco_gives_the_object() -> None:
    # A cylinder, an ellipsoid and a tapered hull, overlapping: three kinds of piece.
    def part(pose_xyz: tuple[float, float, float], **named: float) -> DSQ:
        return DSQ.from_named(pose=at(*pose_xyz), **named)

    geometry = geometry_from_parts([
        part((0.0, 0.0, 0.0), a1=0.02, a2=0.02, a3=0.03, e1=0.1, e2=1.0),
        part((0.04, 0.0, 0.01), a1=0.03, a2=0.02, a3=0.015, e1=1.0, e2=1.0),
        part((-0.03, 0.01, 0.0), a1=0.015, a2=0.015, a3=0.02, e1=0.1, e2=1.0, k=0.5),
    ])
    assert [piece.kind for piece in geometry.pieces] == ["cylinder", "ellipsoid", "mesh"]
    mass = 0.3
    model = build_scene(geometry, SceneConfig(object_mass=mass)).model
    body = model.body("object").id
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, model.body_iquat[body])
    rotation = rotation.reshape(3, 3)
    mj_inertia = rotation @ np.diag(model.body_inertia[body]) @ rotation.T

    com, tensor = br.mass_properties(geometry, mass)
    np.testing.assert_allclose(com, model.body_ipos[body], atol=1e-9)
    np.testing.assert_allclose(tensor, mj_inertia, rtol=1e-6, atol=1e-12)
    with br.bullet_client() as client:
        obj = br.create_object(client, geometry, mass, at(0.5, 0.0, 0.1), TrialPhysics())
        built_mass, built_com, built_tensor = _composite(obj)
        assert obj.mass() == pytest.approx(mass, rel=1e-12) and built_mass == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(built_com, com, atol=1e-9)
        np.testing.assert_allclose(built_tensor, tensor, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(obj.pose(), at(0.5, 0.0, 0.1), atol=1e-12)


def test_an_inset_hull_is_the_hull_moved_in_by_the_margin() -> None:
    corners = np.array(list(itertools.product([-HALF, HALF], repeat=3)))
    inset = br.inset_hull(corners, 0.001)
    np.testing.assert_allclose(np.sort(np.abs(inset), axis=0), np.full((8, 3), HALF - 0.001), atol=1e-12)
    with br.bullet_client() as client:  # grown back by Bullet's margin, it rests on its faces
        br.create_table(client, 0.0, TrialPhysics())
        geometry = ObjectGeometry([CollisionPiece("mesh", np.zeros(3), np.eye(4), 8 * HALF**3, 0, corners,
                                                  np.zeros((0, 3), dtype=np.int64))], 8 * HALF**3)
        obj = br.create_object(client, geometry, 0.2, at(0.0, 0.0, HALF + 0.002), TrialPhysics())
        for _ in range(500):
            p.stepSimulation(physicsClientId=client)
        assert obj.pose()[2, 3] == pytest.approx(HALF, abs=1e-4)


def test_the_trial_path_lifts_then_rises_then_crosses_in_the_trials_times() -> None:
    poses, durations = br.trial_hand_path(GRASP, 0.10, 0.30, (0.3, -0.5), lift_time=1.0, carry_time=2.0)
    assert len(poses) == 3 and durations[0] == 1.0 and sum(durations[1:]) == pytest.approx(2.0)
    np.testing.assert_allclose(poses[0][:3, 3], GRASP[:3, 3] + [0.0, 0.0, 0.10])
    np.testing.assert_allclose(poses[2][:3, 3], [0.3, -0.5, 0.30])
    rise, across = 0.30 - (HALF + 0.10), np.hypot(0.2, 0.5)
    assert durations[1] / durations[2] == pytest.approx(rise / across)
    # Already at the carry height: no rise.
    assert len(br.trial_hand_path(GRASP, 0.10, 0.05, (0.3, -0.5))[0]) == 2
    for pose in poses:
        np.testing.assert_allclose(pose[:3, :3], GRASP[:3, :3])  # the hand keeps its orientation
