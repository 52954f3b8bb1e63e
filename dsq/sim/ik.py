"""Inverse kinematics of the Panda's gripper frame with mink.

The solver places the site :data:`dsq.sim.panda.GRIP_SITE` at a target pose (DESIGN.md §6
gripper frame). It works on any model that contains the Panda (the robot alone or a
whole scene): only the seven arm joints move; every other degree of freedom (fingers, the
object's free joint) is frozen with a mink ``DofFreezingTask`` constraint. Each iteration
solves mink's QP (a frame task, a low-weight posture task pulling towards the start
configuration, and the URDF's joint limits as a ``ConfigurationLimit``) and integrates
the step; a start that converges within the tolerances is returned. Poses beyond the
arm's reach are rejected before any iteration by :func:`clearly_unreachable`.
:func:`straight_line_path` chains solves into waypoints along a Cartesian line (approach,
lift, carry).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import mink
import mujoco
import numpy as np
from mink.exceptions import NoSolutionFound

from dsq.sim import panda

#: Largest distance (m) from the shoulder (joint 2's axis, 0.333 m above the base) to the
#: flange (the hand frame's origin) over the joint ranges: 0.8579 m, found by maximising
#: the distance from many random starts within the limits. Targets whose flange would be
#: farther are unreachable whatever the orientation.
MAX_FLANGE_REACH = 0.86


class IKResult(NamedTuple):
    """``q`` (7,) arm configuration, or None when no start converged; the remaining
    ``position_error`` (m) and ``orientation_error`` (rad) of the best attempt (inf when the
    pose was rejected without trying)."""

    q: np.ndarray | None
    position_error: float
    orientation_error: float


def shoulder_position(model: mujoco.MjModel) -> np.ndarray:
    """(3,) world position of the shoulder: joint 2's anchor, fixed whatever joint 1 does."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return data.xanchor[model.joint(panda.ARM_JOINTS[1]).id].copy()


def clearly_unreachable(model: mujoco.MjModel, target: np.ndarray, margin: float = 0.0) -> bool:
    """True when the flange that ``target`` (4, 4) (grip-site pose) implies lies beyond
    :data:`MAX_FLANGE_REACH` (+ ``margin``, m) from the shoulder."""
    target = np.asarray(target, dtype=np.float64)
    flange = target[:3, 3] - panda.GRIP_OFFSET * target[:3, 2]
    return bool(np.linalg.norm(flange - shoulder_position(model)) > MAX_FLANGE_REACH + margin)


def default_seeds(target: np.ndarray) -> list[np.ndarray]:
    """A few start configurations (7,) for ``target`` (4, 4): :data:`~dsq.sim.panda.HOME`;
    HOME turned by joint 1 towards the target's azimuth; and that with the wrist (joint 7)
    turned by ±π/2, which covers gripper yaws that would otherwise hit joint 7's limits."""
    target = np.asarray(target, dtype=np.float64)
    home = panda.HOME.copy()
    facing = home.copy()
    facing[0] = np.clip(np.arctan2(target[1, 3], target[0, 3]), -2.8, 2.8)
    seeds = [home, facing]
    for turn in (np.pi / 2, -np.pi / 2):
        q = facing.copy()
        q[6] = q[6] + turn
        seeds.append(q)
    return seeds


def pose_errors(current: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle (rad) between two (4, 4) poses."""
    dp = float(np.linalg.norm(current[:3, 3] - target[:3, 3]))
    cos = (np.trace(current[:3, :3].T @ target[:3, :3]) - 1.0) / 2.0
    return dp, float(np.arccos(np.clip(cos, -1.0, 1.0)))


def solve_ik(
    model: mujoco.MjModel,
    target: np.ndarray,
    initial_configurations: Sequence[np.ndarray] | None = None,
    position_tolerance: float = 2e-3,
    orientation_tolerance: float = np.deg2rad(1.0),
    max_iterations: int = 60,
    posture_cost: float = 1e-3,
    base_qpos: np.ndarray | None = None,
    solver: str = "daqp",
) -> IKResult:
    """Arm configuration (7,) that puts the grip site at ``target`` (4, 4, world frame).

    ``initial_configurations``: starts (each (7,)) tried in order (default
    :func:`default_seeds`); the first whose error drops within ``position_tolerance`` (m)
    and ``orientation_tolerance`` (rad) in ``max_iterations`` QP steps is returned.
    ``base_qpos`` (nq,) gives the non-arm joints (default ``model.qpos0``); they are held.
    The frame task weighs 1 m of position error like 1 rad of orientation error; the
    posture task (``posture_cost`` per rad) only steers redundancy. The solution is within
    the URDF's joint limits (mink's ``ConfigurationLimit``).
    """
    target = np.asarray(target, dtype=np.float64)
    if clearly_unreachable(model, target):
        return IKResult(None, float("inf"), float("inf"))
    seeds = default_seeds(target) if initial_configurations is None else list(initial_configurations)
    q_base = model.qpos0.copy() if base_qpos is None else np.asarray(base_qpos, dtype=np.float64).copy()
    qadr, dadr = panda.arm_qpos_indices(model), panda.arm_dof_indices(model)
    lower, upper = panda.arm_joint_limits(model).T

    frame = mink.FrameTask(panda.GRIP_SITE, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-3)
    frame.set_target(mink.SE3.from_matrix(target))
    cost = np.zeros(model.nv)
    cost[dadr] = posture_cost
    posture = mink.PostureTask(model, cost=cost)
    frozen = [i for i in range(model.nv) if i not in set(dadr.tolist())]
    constraints = [mink.DofFreezingTask(model, dof_indices=frozen)] if frozen else []
    limits = [mink.ConfigurationLimit(model)]

    best = IKResult(None, float("inf"), float("inf"))
    for seed in seeds:
        q = q_base.copy()
        q[qadr] = np.clip(np.asarray(seed, dtype=np.float64), lower, upper)
        configuration = mink.Configuration(model, q)
        posture.set_target(q)
        dp = dr = float("inf")
        for _ in range(max_iterations):
            # dt = 1: the QP's velocity is directly the configuration step.
            try:
                velocity = mink.solve_ik(
                    configuration, [frame, posture], dt=1.0, solver=solver, damping=1e-6,
                    limits=limits, constraints=constraints,
                )
            except NoSolutionFound:
                # Infeasible from here: a frozen joint (a finger pressed past its limit by a
                # grasp, say) already violates its bound, so no step satisfies the limits.
                break
            configuration.integrate_inplace(velocity, 1.0)
            grip = configuration.get_transform_frame_to_world(panda.GRIP_SITE, "site").as_matrix()
            dp, dr = pose_errors(grip, target)
            if dp <= position_tolerance and dr <= orientation_tolerance:
                return IKResult(configuration.q[qadr].copy(), dp, dr)
        if dp + dr < best.position_error + best.orientation_error:
            best = IKResult(None, dp, dr)
    return best


def straight_line_path(model: mujoco.MjModel, start: np.ndarray, end: np.ndarray, q_start: np.ndarray,
                       spacing: float, base_qpos: np.ndarray | None = None) -> list[np.ndarray] | None:
    """IK waypoints (each (7,)) that move the grip site from ``start`` (4, 4) to the position of
    ``end`` (4, 4) along a straight line at ``start``'s orientation, at most ``spacing`` m
    apart, each solve seeded by the previous one (from ``q_start``); the last reaches ``end``.
    None when a waypoint is out of reach. Executed one after the other
    (:func:`dsq.sim.motion.follow_path`), they keep the hand within millimetres of the line;
    one joint-space move between the ends can bow away from it by centimetres."""
    if not spacing > 0.0:
        raise ValueError(f"waypoint spacing must be positive, got {spacing}")
    length = float(np.linalg.norm(end[:3, 3] - start[:3, 3]))
    count = max(1, math.ceil(length / spacing))
    path, q = [], q_start
    for f in np.arange(1, count + 1) / count:
        waypoint = start.copy()
        waypoint[:3, 3] = (1.0 - f) * start[:3, 3] + f * end[:3, 3]
        q = solve_ik(model, waypoint, [q], base_qpos=base_qpos).q
        if q is None:
            return None
        path.append(q)
    return path
