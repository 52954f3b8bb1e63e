"""Tests for the mink inverse kinematics of the gripper frame (dsq/sim/ik.py)."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from dsq.shape.primitive import DSQ
from dsq.sim import ik, panda, scene
from dsq.sim.collision import geometry_from_parts

POS_TOL = 2e-3
ROT_TOL = np.deg2rad(1.0)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return panda.load_panda()


def forward(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """Grip-site pose (4, 4) at arm configuration ``q`` (7,), computed independently of IK."""
    data = mujoco.MjData(model)
    panda.set_configuration(model, data, q)
    return panda.grip_pose(data)


def check_solution(model: mujoco.MjModel, result: ik.IKResult, target: np.ndarray) -> None:
    assert result.q is not None
    lower, upper = panda.arm_joint_limits(model).T
    assert np.all(result.q >= lower - 1e-9) and np.all(result.q <= upper + 1e-9)
    dp, dr = ik.pose_errors(forward(model, result.q), target)
    assert dp <= POS_TOL and dr <= ROT_TOL
    assert result.position_error == pytest.approx(dp, abs=1e-9)
    assert result.orientation_error == pytest.approx(dr, abs=1e-9)


def test_reaches_forward_kinematics_of_random_configurations(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(0)
    lower, upper = panda.arm_joint_limits(model).T
    for _ in range(10):
        q = np.clip(panda.HOME + rng.uniform(-0.8, 0.8, size=7), lower, upper)
        target = forward(model, q)
        check_solution(model, ik.solve_ik(model, target), target)


def test_reaches_top_down_pose_in_front_of_the_robot(model: mujoco.MjModel) -> None:
    target = np.eye(4)
    target[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (z) straight down
    target[:3, 3] = [0.5, 0.0, 0.1]  # table (z = 0) + 0.1 m
    check_solution(model, ik.solve_ik(model, target), target)


@pytest.mark.parametrize("yaw", [-2.5, -1.0, 0.7, 2.0])
def test_reaches_top_down_poses_of_any_yaw(model: mujoco.MjModel, yaw: float) -> None:
    c, s = np.cos(yaw), np.sin(yaw)
    target = np.eye(4)
    target[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    target[:3, 3] = [0.45, -0.2, 0.03]
    check_solution(model, ik.solve_ik(model, target), target)


def test_far_pose_is_rejected_at_once(model: mujoco.MjModel) -> None:
    target = np.eye(4)
    target[:3, 3] = [1.5, 0.0, 0.3]
    start = time.perf_counter()
    result = ik.solve_ik(model, target)
    assert result.q is None and np.isinf(result.position_error)
    assert time.perf_counter() - start < 0.05


def test_unreachable_but_not_obviously_far_returns_none(model: mujoco.MjModel) -> None:
    # Flange 0.84 m straight above the shoulder, hand pointing down: passes the reach check,
    # but no configuration puts the hand there with that orientation.
    target = np.eye(4)
    target[:3, 3] = [0.0, 0.0, 0.333 + 0.84 - panda.GRIP_OFFSET]  # flange above the grip
    target[:3, :3] = np.diag([1.0, -1.0, -1.0])
    assert not ik.clearly_unreachable(model, target)
    result = ik.solve_ik(model, target, max_iterations=30)
    assert result.q is None and result.position_error > POS_TOL


def test_reach_bound_holds_over_random_configurations(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(1)
    lower, upper = panda.arm_joint_limits(model).T
    data = mujoco.MjData(model)
    shoulder = ik.shoulder_position(model)
    np.testing.assert_allclose(shoulder, [0.0, 0.0, 0.333], atol=1e-9)
    qadr = panda.arm_qpos_indices(model)
    for i in range(3000):
        data.qpos[qadr] = rng.uniform(lower, upper)
        mujoco.mj_kinematics(model, data)
        assert np.linalg.norm(data.body(panda.HAND_BODY).xpos - shoulder) <= ik.MAX_FLANGE_REACH
        if i % 100 == 0:  # the check itself, on reachable poses
            assert not ik.clearly_unreachable(model, panda.grip_pose(data))


def _box_scene() -> scene.Scene:
    """A scene with a 4 cm box on the table: the arm's model plus fingers and a free object."""
    box = DSQ.from_named(a1=0.02, a2=0.02, a3=0.02, e1=0.1, e2=0.1)
    pose = np.eye(4)
    pose[:3, 3] = [0.3, 0.3, 0.02]
    return scene.build_scene(geometry_from_parts([box]), object_pose=pose, width=0.05)


def test_solves_in_a_scene_model_with_other_joints_held() -> None:
    sim = _box_scene()
    base = sim.data.qpos.copy()
    target = forward(sim.model, np.clip(panda.HOME + 0.3, *panda.arm_joint_limits(sim.model).T))
    result = ik.solve_ik(sim.model, target, base_qpos=base)
    assert result.q is not None
    q = base.copy()
    q[panda.arm_qpos_indices(sim.model)] = result.q
    data = mujoco.MjData(sim.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(sim.model, data)
    # The answer holds with the fingers and the object where they are (they were frozen).
    dp, dr = ik.pose_errors(panda.grip_pose(data), target)
    assert dp <= POS_TOL and dr <= ROT_TOL


def _top_down(x: float, y: float, z: float, yaw: float = 0.4) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pose[:3, 3] = [x, y, z]
    return pose


def test_straight_line_waypoints_lie_on_the_line(model: mujoco.MjModel) -> None:
    start, end = _top_down(0.5, 0.05, 0.2), _top_down(0.45, -0.02, 0.09)
    q0 = ik.solve_ik(model, start).q
    path = ik.straight_line_path(model, start, end, q0, 0.02)
    length = np.linalg.norm(end[:3, 3] - start[:3, 3])
    assert path is not None and len(path) == int(np.ceil(length / 0.02))
    direction = (end[:3, 3] - start[:3, 3]) / length
    travelled = []
    for q in path:
        reached = forward(model, q)
        offset = reached[:3, 3] - start[:3, 3]
        # Within the IK tolerance of the line, at the start's orientation.
        assert np.linalg.norm(offset - (offset @ direction) * direction) <= POS_TOL
        assert ik.pose_errors(reached, start)[1] <= ROT_TOL
        travelled.append(offset @ direction)
    assert np.all(np.diff(travelled) > 0.0) and np.max(np.diff(travelled)) <= 0.02 + 2 * POS_TOL
    assert ik.pose_errors(forward(model, path[-1]), end)[0] <= POS_TOL


def test_straight_line_out_of_reach_is_none_and_bad_spacing_is_refused(model: mujoco.MjModel) -> None:
    start = _top_down(0.5, 0.0, 0.2)
    q0 = ik.solve_ik(model, start).q
    assert ik.straight_line_path(model, start, _top_down(1.4, 0.0, 0.2), q0, 0.1) is None
    with pytest.raises(ValueError, match="spacing"):
        ik.straight_line_path(model, start, start, q0, 0.0)


def test_a_frozen_joint_past_its_limit_gives_no_solution_instead_of_an_error() -> None:
    # After a firm grasp the simulated fingers can sit a little past their joint limits; the
    # IK's QP is then infeasible for every step, which must read as "no solution".
    sim = _box_scene()
    base = sim.data.qpos.copy()
    finger = sim.model.joint(panda.FINGER_JOINTS[0])
    base[finger.qposadr[0]] = finger.range[0] - 0.005
    target = forward(sim.model, np.clip(panda.HOME + 0.3, *panda.arm_joint_limits(sim.model).T))
    result = ik.solve_ik(sim.model, target, base_qpos=base)
    assert result.q is None and np.isinf(result.position_error)
