"""Executing motions in the simulation through the Panda's position servos.

**Arm motions** (:func:`move_arm`, :func:`follow_path`) command the seven arm servos along a
jerk-limited trajectory, one target per physics step:

- **Path.** The polygon through the waypoints q_0 (the present configuration), q_1 … q_k in
  joint space, parametrised by its arc length s ∈ [0, L] (joint-space distance, rad), with
  every corner smoothed (:class:`JointPath`): within d of corner i along both of its
  segments (d = :data:`BLEND_FRACTION` of the shorter one) the polygon is replaced by a
  quintic that leaves and joins the straight pieces with their direction and zero
  curvature, so the path is C² and the velocity never turns in an instant (at a bare
  corner any non-zero speed would need an unbounded acceleration). The blend passes the
  waypoint at 0.1875·d·|u_out − u_in| (u the segments' unit directions): nothing where the
  waypoints are nearly collinear, as IK waypoints along a Cartesian line
  (:func:`dsq.sim.ik.straight_line_path`) are, and a few millimetres at the hand where the
  carry turns from rising to crossing. Smoothing was chosen over interpolation through
  every waypoint: an interpolating cubic spline rings about a sharp corner (on a trial's
  carry the hand went 1.6 cm off the planned lines, against 6 mm with the blends). Waypoints within :data:`MERGE_DISTANCE` of
  the previous one are dropped (a near-zero segment is a kink). One waypoint
  (:func:`move_arm`) gives the straight line from q_0.
- **Time law.** s(t) = L·σ(t/T) with the minimum-jerk scaling σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵, from
  rest to rest over the whole path: no velocity step at any waypoint, and velocity and
  acceleration are zero at both ends. On a straight segment of joint length L the peaks are
  1.875·L/T (velocity), 5.7735·L/T² (acceleration) and 60·L/T³ (jerk) (:data:`QUINTIC_PEAKS`).
- **Limits.** Along the path q̇ = c′ṡ, q̈ = c″ṡ² + c′s̈, q⃛ = c‴ṡ³ + 3c″ṡs̈ + c′s⃛, so
  every joint's peak velocity, acceleration and jerk are V/T, A/T², J/T³ with V, A, J fixed by
  the path (:func:`unit_peaks`, evaluated on a fine grid of τ); the grip site's speed,
  acceleration and jerk of translation and rotation scale the same way
  (:func:`grip_unit_peaks`, forward kinematics on a grid of τ). The caller's duration is
  stretched to the shortest T that keeps every joint peak and every grip-site peak within
  :data:`LIMIT_FRACTION` of the Panda's published joint and Cartesian limits
  (:mod:`dsq.sim.limits`; the fraction covers the grid's sampling of the peaks), then
  rounded up to whole physics steps. The corners of the waypoint
  polygon thus cost time where they are sharp (c″ ∝ |u_out − u_in|/d) and none where the
  waypoints lie on a smooth curve. c‴ steps where a blend begins and ends, so the jerk is
  bounded but not continuous (the quintic's own jerk steps from 0 to 60·L/T³ at the start).

Everything here steps the physics with fixed 2 ms (``model.opt.timestep``) steps and no
randomness, so the same calls on the same state give the same result. Functions take a
``model`` and ``data`` containing the Panda (the robot alone or a scene).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import mujoco
import numpy as np

from dsq.sim import limits, panda

#: Closing speed (m/s of pad separation) of the width target: half the Franka Hand's 0.1 m/s
#: maximum (libfranka ``Gripper::grasp`` speed limit), the speed the servo's gains were sized for.
CLOSING_SPEED = 0.05
#: How far (m) the object may move in the hand since the close and still count as held: one
#: home for the trial's verdict, the clutter rounds' and the Bullet replay's.
HELD_DRIFT = 0.02
#: Called after every physics step (e.g. to record joint states); None: nothing.
Observer = Optional[Callable[[mujoco.MjData], None]]

#: Peaks of the minimum-jerk scaling σ on [0, 1]: max σ′ = 30/16 (τ = ½), max |σ″| = 10/√3
#: (τ = ½ ∓ √3/6), max |σ‴| = 60 (τ = 0 and 1).
QUINTIC_PEAKS = (1.875, 10.0 / math.sqrt(3.0), 60.0)
#: A planned motion's peaks stay within this fraction of the published limits.
LIMIT_FRACTION = 0.99
#: How far along each of its two segments a corner's blend reaches, as a fraction of the shorter.
BLEND_FRACTION = 0.5
#: Waypoints closer than this (rad, joint-space distance) to the previous kept one are dropped.
MERGE_DISTANCE = 1e-3
#: Grids of τ on which :func:`unit_peaks` (closed-form derivatives) and
#: :func:`grip_unit_peaks` (forward kinematics, differentiated numerically) find the peaks.
PEAK_SAMPLES = 4097
GRIP_SAMPLES = 1025


def min_jerk(tau: np.ndarray | float) -> np.ndarray:
    """(4, *shape): σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first three derivatives at ``tau``
    (clipped to [0, 1]: at rest before and after)."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    inside = (np.asarray(tau) >= 0.0) & (np.asarray(tau) <= 1.0)
    return np.stack([
        x**3 * (10.0 - 15.0 * x + 6.0 * x**2),
        np.where(inside, 30.0 * x**2 * (1.0 - x) ** 2, 0.0),
        np.where(inside, 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x), 0.0),
        np.where(inside, 60.0 - 360.0 * x + 360.0 * x**2, 0.0),
    ])


def _blend_basis(x: np.ndarray) -> np.ndarray:
    """(3, 4, n): the quintic Hermite basis functions H0 (start point), H1 (start tangent) and
    H4 (end tangent) with zero second derivatives at both ends, and their first three
    derivatives, at ``x`` (n,) in [0, 1]; the end point's is 1 − H0."""
    x2, x3, x4, x5 = x**2, x**3, x**4, x**5
    one = np.ones_like(x)
    return np.array([
        [1 - 10 * x3 + 15 * x4 - 6 * x5, -30 * x2 + 60 * x3 - 30 * x4, -60 * x + 180 * x2 - 120 * x3,
         -60 * one + 360 * x - 360 * x2],
        [x - 6 * x3 + 8 * x4 - 3 * x5, 1 - 18 * x2 + 32 * x3 - 15 * x4, -36 * x + 96 * x2 - 60 * x3,
         -36 * one + 192 * x - 180 * x2],
        [-4 * x3 + 7 * x4 - 3 * x5, -12 * x2 + 28 * x3 - 15 * x4, -24 * x + 84 * x2 - 60 * x3,
         -24 * one + 168 * x - 180 * x2],
    ])


@dataclass(frozen=True)
class JointPath:
    """The geometric path c(s): the polygon through ``waypoints`` (m, 7), parametrised by its
    arc length s (``knots`` (m,): the waypoints' s, rad of joint-space distance), with each
    interior corner i replaced, for |s − knots[i]| < ``blends[i]``, by a quintic that leaves
    and joins the two straight pieces with the same direction and zero curvature (C²).

    Corner i's blend reaches :data:`BLEND_FRACTION` of the shorter of its two segments along
    each (no two blends overlap); it passes the waypoint at 0.1875·d·|u_out − u_in| (d its
    reach, u the unit directions of the segments), and its curvature grows as 1/d, which
    :func:`shortest_duration` pays for in time.
    """

    waypoints: np.ndarray
    knots: np.ndarray
    blends: np.ndarray

    @staticmethod
    def through(waypoints: np.ndarray) -> "JointPath":
        """The path through ``waypoints`` (m, 7), the first the start, each kept only when it
        is :data:`MERGE_DISTANCE` or more from the one kept before it (the last is always kept;
        the kept point before it gives way when the two are closer)."""
        points = np.asarray(waypoints, dtype=np.float64).reshape(-1, 7)
        kept = [points[0]]
        for q in points[1:-1]:
            if np.linalg.norm(q - kept[-1]) >= MERGE_DISTANCE:
                kept.append(q)
        if len(points) > 1:
            if len(kept) > 1 and np.linalg.norm(points[-1] - kept[-1]) < MERGE_DISTANCE:
                kept.pop()
            kept.append(points[-1])
        kept_array = np.array(kept)
        chords = np.linalg.norm(np.diff(kept_array, axis=0), axis=1)
        blends = np.zeros(len(kept_array))
        blends[1:-1] = BLEND_FRACTION * np.minimum(chords[:-1], chords[1:])
        return JointPath(kept_array, np.concatenate([[0.0], np.cumsum(chords)]), blends)

    @property
    def length(self) -> float:
        return float(self.knots[-1])

    def derivatives(self, s: np.ndarray) -> np.ndarray:
        """(4, n, 7): c, c′, c″, c‴ (derivatives in s) at the path parameters ``s`` (n,),
        clipped to [0, :attr:`length`]."""
        s = np.clip(np.asarray(s, dtype=np.float64).reshape(-1), 0.0, self.length)
        out = np.zeros((4, len(s), 7))
        if len(self.waypoints) < 2 or self.length <= 0.0:
            out[0] = self.waypoints[-1]
            return out
        points, knots = self.waypoints, self.knots
        directions = np.diff(points, axis=0) / np.diff(knots)[:, None]  # (m-1, 7) unit vectors
        segment = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(points) - 2)
        out[0] = points[segment] + (s - knots[segment])[:, None] * directions[segment]
        out[1] = directions[segment]
        # The corner nearest to s (its segment's start or end), where s falls inside its blend.
        corner = np.where(s - knots[segment] < knots[segment + 1] - s, segment, segment + 1)
        reach = self.blends[corner]
        inside = np.flatnonzero(np.abs(s - knots[corner]) < reach)
        if len(inside):
            i, d = corner[inside], reach[inside][:, None]
            u_in, u_out = directions[i - 1], directions[i]
            # x ∈ [0, 1] across the blend, from a = q_i − d·u_in to b = q_i + d·u_out; the
            # quintic H0·a + (1 − H0)·b + 2d·(H1·u_in + H4·u_out) and its s-derivatives.
            x = (s[inside] - knots[i] + d[:, 0]) / (2.0 * d[:, 0])
            h = _blend_basis(x)[:, :, :, None]  # (3, 4, k, 1)
            mean = 0.5 * (u_in + u_out)
            out[0, inside] = points[i] + d * (-u_in + 2.0 * mean * (1.0 - h[0, 0])
                                              + 2.0 * (h[1, 0] * u_in + h[2, 0] * u_out))
            for order in (1, 2, 3):
                tangent = -mean * h[0, order] + h[1, order] * u_in + h[2, order] * u_out
                out[order, inside] = tangent / (2.0 * d) ** (order - 1)
        return out


def unit_peaks(path: JointPath) -> np.ndarray:
    """(3, 7): each joint's largest |q̇|, |q̈|, |q⃛| along ``path`` under the minimum-jerk time
    law of duration 1 s; for a duration T they are these divided by T, T², T³."""
    tau = np.linspace(0.0, 1.0, PEAK_SAMPLES)
    sigma = min_jerk(tau)[:, :, None]
    length = path.length
    c = path.derivatives(length * sigma[0, :, 0])
    sd, sdd, sddd = length * sigma[1], length * sigma[2], length * sigma[3]
    velocity = c[1] * sd
    acceleration = c[2] * sd**2 + c[1] * sdd
    jerk = c[3] * sd**3 + 3.0 * c[2] * sd * sdd + c[1] * sddd
    return np.abs(np.stack([velocity, acceleration, jerk])).max(axis=1)


def grip_unit_peaks(model: mujoco.MjModel, path: JointPath) -> np.ndarray:
    """(3, 2): the grip site's largest speed, acceleration and jerk (rows) of translation
    (m/s, m/s², m/s³) and rotation (rad/s, …) (columns) along ``path`` under the minimum-jerk
    law of duration 1 s; for a duration T they are these divided by T, T², T³. Forward
    kinematics of ``model`` (the Panda alone or a scene; only the arm joints matter) on the
    grid of :data:`GRIP_SAMPLES` values of τ, differentiated by central differences in τ."""
    tau = np.linspace(0.0, 1.0, GRIP_SAMPLES)
    configurations = path.derivatives(path.length * min_jerk(tau)[0])[0]
    data = mujoco.MjData(model)
    qadr, site = panda.arm_qpos_indices(model), model.site(panda.GRIP_SITE).id
    position, rotation = np.empty((len(tau), 3)), np.empty((len(tau), 3, 3))
    for i, q in enumerate(configurations):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        position[i], rotation[i] = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
    velocity = np.gradient(position, tau, axis=0, edge_order=2)
    spin = np.gradient(rotation, tau, axis=0, edge_order=2) @ rotation.transpose(0, 2, 1)  # Ṙ Rᵀ = [ω]×
    omega = 0.5 * np.stack([spin[:, 2, 1] - spin[:, 1, 2], spin[:, 0, 2] - spin[:, 2, 0],
                            spin[:, 1, 0] - spin[:, 0, 1]], axis=1)
    out = np.empty((3, 2))
    for column, rate in enumerate((velocity, omega)):
        acceleration = np.gradient(rate, tau, axis=0, edge_order=2)
        jerk = np.gradient(acceleration, tau, axis=0, edge_order=2)
        out[:, column] = [np.linalg.norm(x, axis=1).max() for x in (rate, acceleration, jerk)]
    return out


#: (3, 2): the published Cartesian limits in the layout of :func:`grip_unit_peaks`.
CARTESIAN_LIMITS = np.array([[limits.TRANSLATION_VELOCITY, limits.ROTATION_VELOCITY],
                             [limits.TRANSLATION_ACCELERATION, limits.ROTATION_ACCELERATION],
                             [limits.TRANSLATION_JERK, limits.ROTATION_JERK]])
#: (3, 7): the published joint limits in the layout of :func:`unit_peaks`.
JOINT_LIMITS = np.stack([limits.JOINT_VELOCITY, limits.JOINT_ACCELERATION, limits.JOINT_JERK])


def grip_peaks(model: mujoco.MjModel, trajectory: "Trajectory") -> np.ndarray:
    """(3, 2): :func:`grip_unit_peaks` of ``trajectory``'s path at its duration."""
    T = trajectory.duration
    return grip_unit_peaks(model, trajectory.path) / np.array([T, T**2, T**3])[:, None]


def _duration_for(unit: np.ndarray, bound: np.ndarray) -> float:
    """The shortest T with unit[0]/T, unit[1]/T², unit[2]/T³ within ``bound`` (both (3, …))."""
    ratio = (unit / (LIMIT_FRACTION * bound)).reshape(3, -1).max(axis=1)
    return float(max(ratio[0], np.sqrt(ratio[1]), np.cbrt(ratio[2])))


def shortest_duration(path: JointPath, model: mujoco.MjModel | None = None) -> float:
    """The shortest duration (s) in which the minimum-jerk law along ``path`` keeps every
    joint's velocity, acceleration and jerk within :data:`LIMIT_FRACTION` of
    :mod:`dsq.sim.limits`, and, given the ``model``, the grip site's Cartesian ones too."""
    shortest = _duration_for(unit_peaks(path), JOINT_LIMITS)
    if model is not None:
        shortest = max(shortest, _duration_for(grip_unit_peaks(model, path), CARTESIAN_LIMITS))
    return shortest


@dataclass(frozen=True)
class Trajectory:
    """The minimum-jerk traversal of ``path`` in ``steps`` physics steps of ``dt`` s
    (:func:`plan_trajectory`); ``requested``: the caller's duration (s) before the stretch."""

    path: JointPath
    steps: int
    dt: float
    requested: float

    @property
    def duration(self) -> float:
        """The executed duration (s): whole steps, at least the requested one (to the step)."""
        return self.steps * self.dt

    @property
    def stretched(self) -> bool:
        """Whether the limits lengthened the requested duration."""
        return self.steps > _steps_for(self.requested, self.dt)

    def state(self, t: np.ndarray) -> np.ndarray:
        """(4, n, 7): positions, velocities, accelerations and jerks at times ``t`` (n,) s
        from the start (at rest at the ends before 0 and after :attr:`duration`)."""
        T, length = self.duration, self.path.length
        sigma = min_jerk(np.asarray(t, dtype=np.float64).reshape(-1) / T)[:, :, None]
        c = self.path.derivatives(length * sigma[0, :, 0])
        sd, sdd, sddd = length * sigma[1] / T, length * sigma[2] / T**2, length * sigma[3] / T**3
        return np.stack([c[0], c[1] * sd, c[2] * sd**2 + c[1] * sdd,
                         c[3] * sd**3 + 3.0 * c[2] * sd * sdd + c[1] * sddd])

    def peaks(self) -> np.ndarray:
        """(3, 7): each joint's peak |q̇|, |q̈|, |q⃛| (:func:`unit_peaks` scaled to the duration)."""
        return unit_peaks(self.path) / np.array([self.duration, self.duration**2, self.duration**3])[:, None]

    def targets(self) -> np.ndarray:
        """(steps, 7): the servo targets after each physics step, the last exactly the path's end."""
        out = self.state(self.dt * np.arange(1, self.steps + 1))[0]
        out[-1] = self.path.waypoints[-1]
        return out


def _steps_for(seconds: float, dt: float) -> int:
    return max(1, int(round(seconds / dt)))


def plan_trajectory(waypoints: np.ndarray, duration: float, dt: float,
                    model: mujoco.MjModel | None = None) -> Trajectory:
    """The minimum-jerk trajectory along the smoothed polygon (:class:`JointPath`) through
    ``waypoints`` (m, 7; the first is the start) in ``duration`` s, lengthened where the
    joint limits (and, given the Panda's ``model``, the grip site's Cartesian limits) need it
    (:func:`shortest_duration`), in whole steps of ``dt`` s."""
    path = JointPath.through(waypoints)
    steps = _steps_for(duration, dt)
    if path.length > 0.0:
        steps = max(steps, math.ceil(shortest_duration(path, model) / dt - 1e-9))
    return Trajectory(path, steps, dt, float(duration))


def _steps(model: mujoco.MjModel, seconds: float) -> int:
    return _steps_for(seconds, model.opt.timestep)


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


def arm_trajectory(model: mujoco.MjModel, data: mujoco.MjData, path: Sequence[np.ndarray],
                   duration: float) -> Trajectory:
    """The trajectory :func:`follow_path` would run from the present configuration through
    ``path`` (each (7,), clipped to the joint limits) in ``duration`` s, or longer where the
    joint limits or the grip site's Cartesian limits need it."""
    lower, upper = panda.arm_joint_limits(model).T
    points = np.clip(np.asarray(path, dtype=np.float64).reshape(-1, 7), lower, upper)
    start = arm_configuration(model, data)
    return plan_trajectory(np.vstack([start, points]), duration, model.opt.timestep, model)


def move_arm(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q_target: np.ndarray,
    duration: float = 2.0,
    settle_time: float = 0.5,
    observer: Observer = None,
) -> np.ndarray:
    """Drive the arm to ``q_target`` (7,) along the straight joint-space line from the
    present configuration, with the minimum-jerk time law over ``duration`` s (longer where
    the joint limits need it), the servo targets updated every physics step, then hold for
    ``settle_time`` s. The target is clipped to the joint limits. Returns the reached
    configuration (7,)."""
    return follow_path(model, data, [np.asarray(q_target, dtype=np.float64).reshape(7)], duration,
                       settle_time, observer)


def follow_path(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    path: Sequence[np.ndarray],
    duration: float,
    settle_time: float = 0.0,
    observer: Observer = None,
) -> np.ndarray:
    """Drive the arm through the waypoints ``path`` (each (7,), clipped to the joint limits)
    in one motion from rest to rest: the spline through the present configuration and them,
    with the minimum-jerk time law over ``duration`` s (longer where the joint limits need
    it; module docstring), then hold the last for ``settle_time`` s. Returns the reached
    configuration (7,)."""
    if len(path) == 0:
        raise ValueError("follow_path needs at least one waypoint")
    act = panda.arm_actuator_ids(model)
    lower, upper = panda.arm_joint_limits(model).T
    # The spline can pass a waypoint on a joint limit by a hair: the servo range ends there.
    targets = np.clip(arm_trajectory(model, data, path, duration).targets(), lower, upper)
    for target in targets:
        data.ctrl[act] = target
        _step(model, data, observer)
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
    """Close the gripper: the width target moves towards 0 at :data:`CLOSING_SPEED` and the
    physics steps until the fingers stall (the width changes slower than ``stall_speed`` (m/s)
    for ``stall_time`` s, after at least ``min_time`` s) or ``max_time`` s pass; then the target
    is 0, so the servo squeezes with its full force (the grip force) afterwards. Returns the
    final width (m): about the object's width when something is held, ~0 when not."""
    grip = panda.gripper_actuator_id(model)
    dof = panda.finger_dof_indices(model)
    dt = model.opt.timestep
    need = _steps(model, stall_time)
    quiet, t = 0, 0.0
    target = panda.gripper_width(model, data)
    while t < max_time:
        # The width target closes at the hand's speed: the servo tracks it without saturating
        # until the fingers meet the object, where the growing error squeezes up to the limit.
        target = max(0.0, target - CLOSING_SPEED * dt)
        data.ctrl[grip] = target
        _step(model, data, observer)
        t += dt
        quiet = quiet + 1 if abs(float(data.qvel[dof].sum())) < stall_speed else 0
        if t >= min_time and quiet >= need:
            break
    data.ctrl[grip] = 0.0  # then squeeze with the full force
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
