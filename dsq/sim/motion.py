"""Executing motions in the simulation through the Panda's position servos.

Everything here steps the physics with fixed 2 ms (``model.opt.timestep``) steps and no
randomness, so the same calls on the same state give the same result. Functions take a
``model`` and ``data`` containing the Panda (the robot alone or a scene).
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import mujoco
import numpy as np

from dsq.sim import panda

#: Called after every physics step (e.g. to record joint states); None: nothing.
Observer = Optional[Callable[[mujoco.MjData], None]]


def _steps(model: mujoco.MjModel, seconds: float) -> int:
    return max(1, int(round(seconds / model.opt.timestep)))


def _step(model: mujoco.MjModel, data: mujoco.MjData, observer: Observer) -> None:
    mujoco.mj_step(model, data)
    if observer is not None:
        observer(data)


def hold(model: mujoco.MjModel, data: mujoco.MjData, seconds: float, observer: Observer = None) -> None:
    """Step for ``seconds`` with the current commands (the servos hold their targets)."""
    if observer is None:
        mujoco.mj_step(model, data, nstep=_steps(model, seconds))
        return
    for _ in range(_steps(model, seconds)):
        _step(model, data, observer)


def arm_configuration(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(7,) current arm joint angles (rad)."""
    return data.qpos[panda.arm_qpos_indices(model)].copy()


def move_arm(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q_target: np.ndarray,
    duration: float = 2.0,
    settle_time: float = 0.5,
    observer: Observer = None,
) -> np.ndarray:
    """Drive the arm to ``q_target`` (7,) along the straight joint-space line from the
    present configuration, over ``duration`` s (the servo targets move linearly in time,
    updated every physics step), then hold for ``settle_time`` s. Targets are clipped to
    the joint limits. Returns the reached configuration (7,)."""
    act = panda.arm_actuator_ids(model)
    lower, upper = panda.arm_joint_limits(model).T
    q1 = np.clip(np.asarray(q_target, dtype=np.float64).reshape(7), lower, upper)
    q0 = arm_configuration(model, data)
    n = _steps(model, duration)
    for s in np.arange(1, n + 1) / n:
        data.ctrl[act] = q0 + s * (q1 - q0)
        _step(model, data, observer)
    hold(model, data, settle_time, observer)
    return arm_configuration(model, data)


def follow_path(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    path: Sequence[np.ndarray],
    duration: float,
    settle_time: float = 0.0,
    observer: Observer = None,
) -> np.ndarray:
    """Drive the arm through the waypoints ``path`` (each (7,)) one after the other
    (:func:`move_arm`), in ``duration`` s shared equally, then hold the last for
    ``settle_time`` s. Returns the reached configuration (7,)."""
    if len(path) == 0:
        raise ValueError("follow_path needs at least one waypoint")
    for q in path:
        move_arm(model, data, q, duration / len(path), 0.0, observer)
    hold(model, data, settle_time, observer)
    return arm_configuration(model, data)


def set_gripper(model: mujoco.MjModel, data: mujoco.MjData, width: float, duration: float = 0.5,
                observer: Observer = None) -> float:
    """Command the finger-pad distance ``width`` (m, clipped to 0–0.08) and step for
    ``duration`` s. Returns the width reached (m)."""
    data.ctrl[panda.gripper_actuator_id(model)] = float(np.clip(width, 0.0, panda.MAX_WIDTH))
    hold(model, data, duration, observer)
    return panda.gripper_width(model, data)


def close_gripper(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    max_time: float = 1.5,
    stall_speed: float = 2e-3,
    stall_time: float = 0.05,
    min_time: float = 0.1,
    observer: Observer = None,
) -> float:
    """Command the gripper fully closed and step until the fingers stall: the width changes
    slower than ``stall_speed`` (m/s) for ``stall_time`` s (after at least ``min_time`` s),
    or ``max_time`` s pass. The servo keeps squeezing (up to its 20 N) afterwards. Returns
    the final width (m): about the object's width when something is held, ~0 when not."""
    data.ctrl[panda.gripper_actuator_id(model)] = 0.0
    dof = panda.finger_dof_indices(model)
    dt = model.opt.timestep
    need = _steps(model, stall_time)
    quiet, t = 0, 0.0
    while t < max_time:
        _step(model, data, observer)
        t += dt
        quiet = quiet + 1 if abs(float(data.qvel[dof].sum())) < stall_speed else 0
        if t >= min_time and quiet >= need:
            break
    return panda.gripper_width(model, data)


def finger_contacts(model: mujoco.MjModel, data: mujoco.MjData, body: int | str) -> tuple[bool, bool]:
    """Whether the left and the right finger touch ``body`` (id or name) now."""
    body_id = model.body(body).id if isinstance(body, str) else int(body)
    n = data.ncon
    if n == 0:
        return False, False
    geoms = np.stack([data.contact.geom1[:n], data.contact.geom2[:n]], axis=1)
    bodies = model.geom_bodyid[geoms]  # (n, 2): the bodies of each contact's two geoms
    with_body = (bodies == body_id).any(axis=1)
    partner = np.where(bodies[:, 0] == body_id, bodies[:, 1], bodies[:, 0])[with_body]
    left, right = (bool(np.any(partner == model.body(f).id)) for f in panda.FINGER_BODIES)
    return left, right


def held_by_both_fingers(model: mujoco.MjModel, data: mujoco.MjData, body: int | str) -> bool:
    """True when both fingers are in contact with ``body``."""
    left, right = finger_contacts(model, data, body)
    return left and right
