"""Tests for the arm's time law (dsq/sim/motion.py, dsq/sim/limits.py): the minimum-jerk
scaling's closed forms, the smoothed joint-space path, the stretch to the Panda's published
limits (checked by finite differences of the commanded targets), the servos reaching the
ends, determinism, and the grip site's speed on a trial's carry."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dsq.sim import limits, motion, panda

DT = 0.002
#: (3, 7) joint velocity, acceleration and jerk limits.
JOINT = np.stack([limits.JOINT_VELOCITY, limits.JOINT_ACCELERATION, limits.JOINT_JERK])
#: A path with sharp corners (90°, a near-reversal) and unequal segments, from HOME.
CORNERS = panda.HOME + np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.3, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.6, 0.3, 0.2, -0.2, 0.0, 0.0, 0.0],
    [0.5, 0.3, 0.15, -0.15, 0.0, 0.1, 0.0],
    [0.5, 0.2, 0.15, -0.15, 0.3, 0.1, -0.4],
])


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return panda.load_panda()


def _differences(targets: np.ndarray, start: np.ndarray) -> list[np.ndarray]:
    """Finite-difference velocity, acceleration and jerk (each (n, 7)) of servo targets sent
    one per step after resting at ``start``, and resting at the last target afterwards."""
    x = np.vstack([np.repeat(start[None], 3, axis=0), targets, np.repeat(targets[-1:], 3, axis=0)])
    return [np.diff(x, k, axis=0) / DT**k for k in (1, 2, 3)]


def test_the_minimum_jerk_scaling_and_its_closed_form_peaks() -> None:
    tau = np.linspace(0.0, 1.0, 200001)
    sigma = motion.min_jerk(tau)
    np.testing.assert_allclose(sigma[0], 10 * tau**3 - 15 * tau**4 + 6 * tau**5, atol=1e-15)
    # At rest at both ends: position 0 → 1, velocity and acceleration zero.
    np.testing.assert_allclose(sigma[:3, [0, -1]], [[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]], atol=1e-15)
    for k in range(3):  # each row is the derivative of the one above it
        np.testing.assert_allclose(np.gradient(sigma[k], tau)[1:-1], sigma[k + 1][1:-1], atol=1e-6)
    np.testing.assert_allclose(np.abs(sigma[1:]).max(axis=1), motion.QUINTIC_PEAKS, rtol=1e-9)
    np.testing.assert_allclose(motion.QUINTIC_PEAKS, [1.875, 5.7735, 60.0], rtol=1e-5)
    # Outside [0, 1]: at rest.
    np.testing.assert_allclose(motion.min_jerk(np.array([-0.5, 1.5])), [[0, 1], [0, 0], [0, 0], [0, 0]])


def test_a_straight_move_has_the_closed_form_peaks_and_ends_exactly() -> None:
    q0, q1 = panda.HOME, panda.HOME + np.array([0.4, 0.3, -0.3, 0.5, 0.3, -0.4, 0.6])
    trajectory = motion.plan_trajectory(np.vstack([q0, q1]), 2.0, DT)
    assert not trajectory.stretched and trajectory.duration == pytest.approx(2.0) and trajectory.steps == 1000
    T, dq = trajectory.duration, np.abs(q1 - q0)
    closed = np.array(motion.QUINTIC_PEAKS)[:, None] * dq / np.array([T, T**2, T**3])[:, None]
    np.testing.assert_allclose(trajectory.peaks(), closed, rtol=1e-5)
    ends = trajectory.state(np.array([0.0, T]))
    np.testing.assert_allclose(ends[0], [q0, q1], atol=1e-12)
    np.testing.assert_allclose(ends[1:3], 0.0, atol=1e-12)
    targets = trajectory.targets()
    assert targets.shape == (1000, 7) and np.array_equal(targets[-1], q1)
    # On the line from q0 to q1 throughout.
    along = (targets - q0) @ (q1 - q0) / ((q1 - q0) @ (q1 - q0))
    np.testing.assert_allclose(targets, q0 + along[:, None] * (q1 - q0), atol=1e-12)
    assert np.all(np.diff(along) > 0)


def test_corners_are_smoothed_into_a_c2_path_near_every_waypoint() -> None:
    path = motion.JointPath.through(CORNERS)
    assert len(path.waypoints) == len(CORNERS)
    directions = np.diff(CORNERS, axis=0) / np.linalg.norm(np.diff(CORNERS, axis=0), axis=1)[:, None]
    for i in range(1, len(CORNERS) - 1):
        d = path.blends[i]
        assert d == pytest.approx(motion.BLEND_FRACTION * min(path.knots[i] - path.knots[i - 1],
                                                              path.knots[i + 1] - path.knots[i]))
        # Continuous c, c', c'' where the blend begins and ends and at the waypoint.
        for edge in (path.knots[i] - d, path.knots[i], path.knots[i] + d):
            below, above = path.derivatives(np.array([edge - 1e-9, edge + 1e-9]))[:3].transpose(1, 0, 2)
            np.testing.assert_allclose(below, above, atol=1e-6)
        # It passes the waypoint at 0.1875·d·|u_out − u_in|.
        at = path.derivatives(np.array([path.knots[i]]))[0, 0]
        cut = 0.1875 * d * np.linalg.norm(directions[i] - directions[i - 1])
        assert np.linalg.norm(at - CORNERS[i]) == pytest.approx(cut, rel=1e-9)
    # Between the blends it is the polygon itself.
    free = 0
    for i in range(len(CORNERS) - 1):
        begin, end = path.knots[i] + path.blends[i], path.knots[i + 1] - path.blends[i + 1]
        if end > begin:
            s = np.linspace(begin, end, 5)
            line = CORNERS[i] + np.outer(s - path.knots[i], directions[i])
            np.testing.assert_allclose(path.derivatives(s)[0], line, atol=1e-12)
            free += 1
    assert free >= 3
    # A repeated waypoint is dropped; a path that goes nowhere stays put.
    again = motion.JointPath.through(np.vstack([CORNERS[:3], CORNERS[2:3] + 1e-5, CORNERS[3:]]))
    np.testing.assert_array_equal(again.waypoints, path.waypoints)
    still = motion.plan_trajectory(np.vstack([panda.HOME, panda.HOME]), 0.5, DT)
    assert still.steps == 250 and np.array_equal(still.targets(), np.repeat(panda.HOME[None], 250, axis=0))


def test_finite_differences_of_the_commanded_targets_stay_within_the_joint_limits() -> None:
    # 0.3 s is far too short for this path: the stretch makes a limit bind.
    trajectory = motion.plan_trajectory(CORNERS, 0.3, DT)
    assert trajectory.stretched
    targets = trajectory.targets()
    differences = _differences(targets, CORNERS[0])
    ratios = [float((np.abs(d).max(axis=0) / bound).max()) for d, bound in zip(differences, JOINT)]
    assert max(ratios) <= 1.0 and max(ratios) > 0.9, ratios
    # The analytic peaks agree with the finite differences (no step at any waypoint).
    np.testing.assert_allclose([np.abs(d).max(axis=0) for d in differences[:2]], trajectory.peaks()[:2],
                               rtol=2e-2, atol=1e-3)
    assert (trajectory.peaks() / JOINT).max() <= motion.LIMIT_FRACTION + 1e-9
    # A waypoint polygon's corners would need a velocity step: the targets never stop or jump.
    v = np.linalg.norm(differences[0], axis=1)[3:-3]
    assert v[len(v) // 10 : -len(v) // 10].min() > 0.05 * v.max()


def test_a_too_short_duration_is_lengthened_to_the_limits() -> None:
    q0, q1 = panda.HOME, panda.HOME + np.array([1.2, -0.8, 0.5, 0.9, -1.5, 1.0, 2.0])
    dq = np.abs(q1 - q0)
    shortest = max(np.max(motion.QUINTIC_PEAKS[0] * dq / (motion.LIMIT_FRACTION * JOINT[0])),
                   math.sqrt(np.max(motion.QUINTIC_PEAKS[1] * dq / (motion.LIMIT_FRACTION * JOINT[1]))),
                   math.cbrt(np.max(motion.QUINTIC_PEAKS[2] * dq / (motion.LIMIT_FRACTION * JOINT[2]))))
    quick = motion.plan_trajectory(np.vstack([q0, q1]), 0.2, DT)
    assert quick.stretched and quick.steps == math.ceil(shortest / DT)
    assert quick.duration == pytest.approx(shortest, abs=DT)
    assert (quick.peaks() / JOINT).max() <= motion.LIMIT_FRACTION + 1e-6
    # Joint 7's 2 rad bind the velocity: its peak is the limit's fraction.
    assert quick.peaks()[0, 6] / JOINT[0, 6] == pytest.approx(motion.LIMIT_FRACTION, rel=5e-3)
    slow = motion.plan_trajectory(np.vstack([q0, q1]), 5.0, DT)
    assert not slow.stretched and slow.duration == pytest.approx(5.0)


def test_the_grip_sites_cartesian_limits_stretch_a_fast_wrist_turn(model: mujoco.MjModel) -> None:
    """Joint 7 may turn at 2.61 rad/s but the hand's rotation is limited to 2.5 rad/s."""
    data = mujoco.MjData(model)
    panda.set_configuration(model, data, panda.HOME, 0.08)
    turned = panda.HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
    joints_only = motion.plan_trajectory(np.vstack([panda.HOME, turned]), 0.1, DT)
    both = motion.arm_trajectory(model, data, [turned], 0.1)
    assert both.steps > joints_only.steps
    grip = motion.grip_peaks(model, both)
    assert grip[0, 1] == pytest.approx(motion.LIMIT_FRACTION * limits.ROTATION_VELOCITY, rel=5e-3)
    assert np.all(grip <= motion.CARTESIAN_LIMITS)
    # The grip peaks are those of the hand's commanded motion (finite differences of its FK).
    angles = []
    for q in both.targets():
        data.qpos[panda.arm_qpos_indices(model)] = q
        mujoco.mj_kinematics(model, data)
        angles.append(data.site(panda.GRIP_SITE).xmat.reshape(3, 3).copy())
    relative = np.einsum("nji,njk->nik", np.array(angles[:-1]), np.array(angles[1:]))
    rate = np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)) / DT
    assert rate.max() == pytest.approx(grip[0, 1], rel=1e-3)


def test_the_servos_reach_the_ends_smoothly_and_deterministically(model: mujoco.MjModel) -> None:
    runs = []
    for _ in range(2):
        data = mujoco.MjData(model)
        panda.set_configuration(model, data, panda.HOME, 0.08)
        speeds: list[np.ndarray] = []
        reached = motion.follow_path(model, data, list(CORNERS[1:]), 1.0, 0.5,
                                     lambda d: speeds.append(d.qvel[panda.arm_dof_indices(model)].copy()))
        np.testing.assert_allclose(reached, CORNERS[-1], atol=1e-3)
        assert np.abs(data.qvel[panda.arm_dof_indices(model)]).max() < 1e-2
        speeds_array = np.array(speeds)
        # The arm follows the targets: its own joint speeds stay within the published limits.
        assert np.all(np.abs(speeds_array).max(axis=0) <= limits.JOINT_VELOCITY)
        reached_line = motion.move_arm(model, data, panda.HOME, 1.0, 0.5)
        np.testing.assert_allclose(reached_line, panda.HOME, atol=1e-3)
        runs.append((data.qpos.copy(), speeds_array))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def _trial_settings():
    """A trial's settings as the tiny profile gives them (as in tests/test_trials_trial.py)."""
    from dsq.config import load_params
    from dsq.trials.grasp_stage import GraspSettings
    from tests.conftest import ROOT

    return GraspSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")).trial(None)


def test_a_trials_carry_stays_within_the_cartesian_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    """A ground-truth trial on a box: the carry (the 2 s move over the bin) measured every
    physics step, and its plan's grip-site peaks, within the published Cartesian limits."""
    from dsq.objects.primitives import Primitive, primitive_dsq
    from dsq.shape.surface import dsq_mesh
    from dsq.sim.collision import geometry_from_parts
    from dsq.trials.trial import run_trial

    real = motion.follow_path
    moves: list[dict] = []

    def spy(model, data, path, duration, settle_time=0.0, observer=None):  # noqa: ANN001, ANN202
        plan = motion.arm_trajectory(model, data, path, duration)
        site = model.site(panda.GRIP_SITE).id
        poses: list[tuple[np.ndarray, np.ndarray]] = []

        def watch(d: mujoco.MjData) -> None:
            if observer is not None:
                observer(d)
            poses.append((d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()))

        reached = real(model, data, path, duration, settle_time, watch)
        moves.append({"duration": duration, "plan": motion.grip_peaks(model, plan), "poses": poses})
        return reached

    monkeypatch.setattr(motion, "follow_path", spy)
    part = primitive_dsq(Primitive("box", {"sx": 0.05, "sy": 0.06, "sz": 0.08}))
    vertices = np.asarray(dsq_mesh(part, 8).vertices)
    result = run_trial(geometry_from_parts([part]), vertices, [part], "gt", np.random.default_rng(3),
                       _trial_settings(), lambda scene, camera, rng: (np.zeros((0, 3)), np.zeros(3),
                                                                      np.array([0.0, 0.0, 1.0])), None)
    assert result.success, result.failure_stage
    (carry,) = [m for m in moves if m["duration"] == 2.0]
    assert np.all(carry["plan"] <= motion.CARTESIAN_LIMITS)
    position = np.array([p for p, _ in carry["poses"]])
    rotation = np.array([r for _, r in carry["poses"]])
    speed = np.linalg.norm(np.diff(position, axis=0), axis=1) / DT
    relative = np.einsum("nji,njk->nik", rotation[:-1], rotation[1:])
    spin = np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)) / DT
    acceleration = np.linalg.norm(np.diff(position, 2, axis=0), axis=1) / DT**2
    # docs/trials.md quotes this carry's peak: about 0.7 m/s, well under the 1.7 m/s limit.
    assert 0.5 < speed.max() < limits.TRANSLATION_VELOCITY
    assert spin.max() < limits.ROTATION_VELOCITY and acceleration.max() < limits.TRANSLATION_ACCELERATION


def test_the_free_fingers_close_at_the_hands_speed_without_chatter() -> None:
    from dsq.sim.scene import SceneConfig, build_scene

    scene = build_scene(config=SceneConfig())
    model, data = scene.model, scene.data
    panda.set_configuration(model, data, panda.HOME, 0.04)
    widths, forces = [], []

    def watch(d: mujoco.MjData) -> None:
        widths.append(panda.gripper_width(model, d))
        forces.append(float(d.actuator_force[panda.gripper_actuator_id(model)]))

    motion.close_gripper(model, data, max_time=0.6, observer=watch)
    # Mid-stroke, the pads close at the commanded speed (the servo lags the target by a
    # constant), not at the ~0.4 m/s a saturated servo reached, and the force never flips sign.
    rate = -np.diff(widths[100:250]) / model.opt.timestep
    assert rate.mean() == pytest.approx(motion.CLOSING_SPEED, rel=0.05)
    assert np.all(np.asarray(forces[5:]) <= 1e-9) and max(abs(f) for f in forces) < panda_force_limit(model)


def panda_force_limit(model: mujoco.MjModel) -> float:
    """The width servo's force limit (N)."""
    return float(model.actuator_forcerange[panda.gripper_actuator_id(model)][1])
