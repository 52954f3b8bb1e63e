"""One simulated pick-and-place trial (thesis §4.4): place an object on the table, perceive
it with a depth camera, estimate its shape, plan a grasp, pick it up and drop it in the bin.

Sequence, with the failure stage recorded where it stops:

1. **Place.** A uniformly random orientation and a random position on the table, dropped
   from 5 mm and settled by the physics, then given a small random spin and settled again, so
   that it rests in a stable pose (no rest pose is ruled out).
2. **Perceive.** A ray-cast depth image of the live scene from the camera, with the sensor
   noise of stage ``render``; table removal by RANSAC and outlier removal (open3d).
3. **Estimate and plan.** ``dsqnet_vis``: recognition (segmentation + SDSFN + the
   visibility-consistent refinement) → antipodal grasps on the DSQs. ``seg_optim``: the same
   segmentation, one gradient-descent DSQ per segment → the same planner. ``gt``: the planner
   on the true parts at the settled pose (the upper bound). ``obb``: the gravity-aligned
   bounding box of the observed points, grasped across its narrowest axis; ``hull``: the
   antipodal planner on the convex hull of the observed points; ``raw`` (a diagnostic):
   antipodal pairs on the observed points alone. The methods and their meaning are the
   registry's (:mod:`dsq.methods`), the estimators those of stage ``evaluate``
   (:mod:`dsq.estimate.methods`).
   No candidate: ``no_grasp``.
4. **Reach.** The ranked grasps are tried in order (each also turned half a turn about its
   approach axis, the same grasp for a parallel gripper) until inverse kinematics (mink)
   reaches the pre-grasp and every waypoint of the straight-line moves that follow; none:
   ``unreachable``.
5. **Execute.** Open, move to the pre-grasp (``pregrasp`` m back along the approach),
   approach along a straight line (the object pushed more than ``push_tolerance``:
   ``collision_on_approach``), close, lift ``lift`` m straight up (not held by both fingers,
   or not lifted: ``slipped_on_lift``), rise until the object clears the bin's rim
   (:func:`carry_height`), carry straight across to over the bin (let go on the way:
   ``dropped_in_transit``), lower it into the bin — the known shape, carried with the hand
   from the executed grasp, centred over the bin with its lowest point
   :data:`RELEASE_CLEARANCE` above the floor (:mod:`dsq.trials.release`; the simulator's object
   pose is never read to plan it) — open and wait; success when the object rests inside
   the bin, else ``missed_bin``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import mujoco
import numpy as np

from dsq.cloud.frames import invert_transform
from dsq.grasp.hull import plan_hull_grasps
from dsq.grasp.obb import plan_obb_grasps
from dsq.grasp.planner import DEFAULT_RANKING, PlannerSettings
from dsq.grasp.raw import plan_raw_grasps
from dsq.grasp.selection import Grasp, plan_grasps
from dsq.methods import METHODS as REGISTRY
from dsq.methods import table_methods
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ
from dsq.sim import motion, panda
from dsq.sim.collision import ObjectGeometry
from dsq.sim.ik import pose_errors, solve_ik, straight_line_path
from dsq.sim.physics import TrialPhysics
from dsq.sim.scene import (
    FIXED_CAMERA,
    HAND_CAMERA,
    Scene,
    SceneConfig,
    build_scene,
    camera_pose,
    object_pose,
    set_object_pose,
    settle,
)
from dsq.trials.release import RELEASE_CLEARANCE, known_shape, release_grip_pose

#: Failure stages, in the order a trial meets them.
FAILURE_STAGES = ("no_grasp", "unreachable", "collision_on_approach", "slipped_on_lift",
                  "dropped_in_transit", "missed_bin")
#: The trials' methods (the registry's ``trials`` table, :mod:`dsq.methods`).
METHODS = table_methods("trials")
#: The methods that plan on the observed points alone (no shape estimate) → their planner.
POINT_PLANNERS: dict[str, Callable[..., list[Grasp]]] = {
    "hull": plan_hull_grasps, "obb": plan_obb_grasps, "raw": plan_raw_grasps}
#: The bin of the trials: a 40 × 30 cm tote, 10 cm deep, to the robot's right front.
BIN_CENTER = (0.3, -0.5)
BIN_HALF = (0.2, 0.15)
BIN_HEIGHT = 0.10


def trial_scene_config(density: float = 500.0, mass: float | None = None,
                       physics: TrialPhysics | None = None) -> SceneConfig:
    """The scene of the trials: the default table and cameras, the trials' bin, the object's
    ``mass`` (kg; None: ``density`` × volume) and the sourced ``physics`` (grip force,
    friction; :mod:`dsq.sim.physics`) with torsional and rolling friction on the object."""
    return SceneConfig(bin_center=BIN_CENTER, bin_half=BIN_HALF, bin_height=BIN_HEIGHT, density=density,
                       object_mass=mass, object_condim=6, physics=physics or TrialPhysics())


#: Largest step (m) between the IK waypoints of a straight-line move: near the object (approach,
#: lift) a joint-space move between two distant waypoints bows sideways by centimetres and
#: knocks over a slender object.
WAYPOINT_SPACING = 0.02
#: Largest step (m) between the waypoints of the carry, in free space above the table.
CARRY_SPACING = 0.08
#: Standard deviation (rad/s) of the spin that tests a resting pose for stability.
KICK_SPIN = 0.5




@dataclass(frozen=True)
class TrialSettings:
    """What a trial does; lengths in metres, times in seconds. The first four come from the
    ``grasp`` params (no defaults here: the profile is their one home); the rest are the
    trial's fixed geometry."""

    camera: str
    grasp_samples: int
    max_attempts: int
    log_rate: float
    scene: SceneConfig = field(default_factory=lambda: trial_scene_config())
    placement_x: tuple[float, float] = (0.45, 0.6)
    placement_y: tuple[float, float] = (-0.12, 0.12)
    pregrasp: float = 0.10
    lift: float = 0.10
    carry_height: float = 0.30
    push_tolerance: float = 0.02
    #: The planners' ranking (:data:`dsq.grasp.planner.RANKINGS`): the ``grasp.ranking`` param.
    ranking: str = DEFAULT_RANKING
    #: How far (m) a grasp may back off along its approach to clear the table
    #: (:func:`dsq.grasp.planner.back_off`): the ``grasp.standoff_mm`` param.
    standoff: float = 0.0
    #: Whether the DSQ planner keeps the observed points out of the hand for an estimated shape
    #: (:class:`dsq.grasp.selection.UnionGeometry`; never for ``gt``): the
    #: ``grasp.observed_points`` param.
    observed_points: bool = False


@dataclass
class TrialResult:
    """Outcome of one trial: ``success``, ``failure_stage`` (None on success), timings
    (``plan_ms``: grasp planning; ``estimate_ms``: shape estimation; ``wall_s``: the whole
    trial), the count of planned grasps (at most ``max_attempts``), the chosen grasp (§6 JSON) and the estimate (world frame)."""

    success: bool
    failure_stage: str | None
    plan_ms: float
    estimate_ms: float
    wall_s: float
    candidates: int
    chosen: dict[str, Any] | None
    primitives: list[DSQ]
    observed_points: int
    settled_pose: np.ndarray


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    turn = np.eye(4)
    turn[:2, :2] = [[c, -s], [s, c]]
    return turn


#: The household set's size rule (:mod:`dsq.trials.household`): some axis-aligned resting pose
#: must offer the hand a horizontal width of at most this (m).
GRASPABLE_WIDTH = 0.07


def placement(rng: np.random.Generator, settings: TrialSettings, mesh_vertices: np.ndarray) -> np.ndarray:
    """The drop pose (4, 4) of an object: a uniformly random orientation (a unit quaternion
    from four normal draws), a random xy on the table, the lowest point 5 mm above the table
    (``mesh_vertices`` (v, 3), object frame). No orientation is ruled out: the physics settles
    the object into whichever rest pose a real one dropped there would reach, a lying hammer
    or a bottle on its side included."""
    from scipy.spatial.transform import Rotation

    quaternion = rng.normal(size=4)
    orient = np.eye(4)
    orient[:3, :3] = Rotation.from_quat(quaternion / np.linalg.norm(quaternion)).as_matrix()
    lowest = float((mesh_vertices @ orient[:3, :3].T)[:, 2].min())
    pose = orient.copy()
    pose[:3, 3] = [rng.uniform(*settings.placement_x), rng.uniform(*settings.placement_y),
                   settings.scene.table_top - lowest + 0.005]
    return pose


class Recorder:
    """Samples joint states and an object pose at ``rate`` Hz of simulated time into the
    trial log (or nowhere when ``log`` is None).

    ``scene``: anything with the MuJoCo ``model`` (a trial's :class:`~dsq.sim.scene.Scene`, a
    clutter scene); ``pose``: what is recorded as the object pose, a function returning the
    pose (4, 4) of the moment or None for no pose at this sample (default: the trial object's
    pose, every sample). The clutter rounds set :attr:`pose` to the object in the hand."""

    def __init__(self, scene: Any, log: Any, rate: float, pose: Callable[[], np.ndarray | None] | None = None) -> None:
        self.scene, self.log = scene, log
        self.pose: Callable[[], np.ndarray | None] = pose if pose is not None else (lambda: object_pose(scene))
        self.every = max(1, int(round(1.0 / (rate * scene.model.opt.timestep))))
        self.count = 0
        # The model is the scene's for good: its joints' addresses are looked up once.
        self._arm = panda.arm_qpos_indices(scene.model)
        self._fingers = panda.finger_qpos_indices(scene.model)

    def __call__(self, data: mujoco.MjData) -> None:
        self.count += 1
        if self.log is None or self.count % self.every:
            return
        # The finger width as panda.gripper_width gives it: q_finger1 + q_finger2.
        self.log.joint_state(data.time, data.qpos[self._arm], float(data.qpos[self._fingers].sum()))
        pose = self.pose()
        if pose is not None:
            self.log.object_pose(data.time, pose)


def _shifted(pose: np.ndarray, offset: np.ndarray) -> np.ndarray:
    out = pose.copy()
    out[:3, 3] = out[:3, 3] + offset
    return out


@dataclass
class Plan:
    """A reachable grasp: its pose (as executed) and the IK waypoints (each (7,)) of every move."""

    grasp: Grasp
    pose: np.ndarray
    q_pre: np.ndarray
    approach_path: list[np.ndarray]
    lift_path: list[np.ndarray]
    carry_path: list[np.ndarray]

    @property
    def q_lift(self) -> np.ndarray:
        return self.lift_path[-1]

    @property
    def q_carry(self) -> np.ndarray:
        return self.carry_path[-1]


def carry_height(grasp_z: float, scene_config: SceneConfig, settings: TrialSettings) -> float:
    """Height (m) of the grip site over the bin during the carry: ``settings.carry_height``
    above the table, or higher when the object would otherwise clip the rim. The object rests
    on the table when it is grasped, so it reaches ``grasp_z`` − table top below the grip; its
    lowest point is kept :data:`RELEASE_CLEARANCE` above the rim."""
    table = scene_config.table_top
    return max(table + settings.carry_height, grasp_z + scene_config.bin_height + RELEASE_CLEARANCE)


def reachable(scene: Scene, grasps: Sequence[Grasp], settings: TrialSettings) -> Plan | None:
    """The first grasp (either way round about its approach axis) whose pre-grasp pose and
    straight-line approach, lift, rise and carry all have IK solutions; each solve is seeded by
    the previous one so the motions between them are short."""
    model, cfg = scene.model, settings.scene
    base = scene.data.qpos.copy()
    bin_xy = np.asarray(cfg.bin_center, dtype=np.float64)
    for grasp in grasps[: settings.max_attempts]:
        for turn in (0.0, math.pi):
            pose = grasp.pose @ _about_z(turn)
            pre = _shifted(pose, -settings.pregrasp * pose[:3, 2])
            first = solve_ik(model, pre, base_qpos=base)
            if first.q is None:
                continue
            approach = straight_line_path(model, pre, pose, first.q, WAYPOINT_SPACING, base)
            if approach is None:
                continue
            lifted = _shifted(pose, np.array([0.0, 0.0, settings.lift]))
            lift = straight_line_path(model, pose, lifted, approach[-1], WAYPOINT_SPACING, base)
            if lift is None:
                continue
            # Up, then across at a constant orientation: a long object hanging from the hand
            # clears the bin's rim, and one joint-space move could swing it out of the hand.
            height = carry_height(float(pose[2, 3]), cfg, settings)
            risen = lifted.copy()
            risen[2, 3] = max(height, lifted[2, 3])
            over_bin = risen.copy()
            over_bin[:2, 3] = bin_xy
            rise: list[np.ndarray] | None = []
            if risen[2, 3] > lifted[2, 3]:
                rise = straight_line_path(model, lifted, risen, lift[-1], CARRY_SPACING, base)
            if rise is None:
                continue
            across = straight_line_path(model, risen, over_bin, (rise or lift)[-1], CARRY_SPACING, base)
            if across is None:
                continue
            return Plan(grasp, pose, first.q, approach, lift, rise + across)
    return None


def release_configuration(model: mujoco.MjModel, data: mujoco.MjData, plan: Plan, shape: np.ndarray,
                          cfg: SceneConfig) -> np.ndarray:
    """Arm configuration (7,) that opens the hand over the bin (:func:`release_grip_pose`),
    from the robot's own state (``model``, ``data``: the hand's pose), the executed grasp
    and the known ``shape`` (m, 3) alone, never the object's simulated pose; the planned
    carry configuration if IK cannot reach it."""
    target = release_grip_pose(panda.grip_pose(data), plan.pose, shape, cfg.bin_center,
                               cfg.table_top + cfg.bin_wall, cfg.table_top + cfg.bin_height)
    q = solve_ik(model, target, [plan.q_carry, plan.q_lift], base_qpos=data.qpos.copy()).q
    return plan.q_carry if q is None else q


def _in_hand(scene: Scene) -> np.ndarray:
    """The object's pose (4, 4) in the grip frame."""
    grip = panda.grip_pose(scene.data)
    return invert_transform(grip) @ object_pose(scene)


def _in_bin(scene: Scene, mesh_vertices: np.ndarray) -> bool:
    """The object rests in the bin: its centre is over the bin's inner floor and its lowest
    point is below the rim (a tall object may stand up out of the bin; one lying across the
    wall has its lowest point on the rim)."""
    cfg = scene.config
    pose = object_pose(scene)
    world = mesh_vertices @ pose[:3, :3].T + pose[:3, 3]
    centre = 0.5 * (world.min(axis=0) + world.max(axis=0))
    over_floor = np.all(np.abs(centre[:2] - np.asarray(cfg.bin_center)) <= np.asarray(cfg.bin_half))
    return bool(over_floor and world[:, 2].min() < cfg.table_top + cfg.bin_height)


Estimator = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], list[DSQ]]


@dataclass
class _Outcome:
    """What a trial has established so far (times, grasp candidates, the chosen grasp, the
    estimate, the observed point count); :meth:`result` logs the outcome and returns it."""

    started: float
    settled: np.ndarray
    log: Any
    plan_ms: float = float("nan")
    estimate_ms: float = float("nan")
    candidates: int = 0
    chosen: dict | None = None
    dsqs: list[DSQ] = field(default_factory=list)
    observed: int = 0

    def result(self, t: float, success: bool, stage: str | None) -> TrialResult:
        """The :class:`TrialResult` of a trial that ended at simulated time ``t``."""
        wall = time.perf_counter() - self.started
        if self.log is not None:
            self.log.outcome(t, success, stage, self.plan_ms,
                             {"estimate_ms": self.estimate_ms, "wall_s": wall, "candidates": self.candidates})
        return TrialResult(success, stage, self.plan_ms, self.estimate_ms, wall, self.candidates, self.chosen,
                           self.dsqs, self.observed, self.settled)


def run_trial(
    geometry: ObjectGeometry,
    mesh_vertices: np.ndarray,
    true_parts: Sequence[DSQ],
    method: str,
    seed_rng: np.random.Generator,
    settings: TrialSettings,
    perceive: Callable[[Scene, np.ndarray, np.random.Generator], tuple[np.ndarray, np.ndarray, np.ndarray]],
    estimate: Estimator | None,
    log: Any = None,
) -> TrialResult:
    """Run one trial of ``method`` (one of :data:`METHODS`).

    ``geometry``: the object's collision pieces and volume (object frame); ``mesh_vertices``
    (v, 3) its surface, for the drop height; ``true_parts``: its DSQs (object frame; used by
    ``gt``). ``seed_rng`` draws the placement first, so every method meets the same placement
    for the same generator seed. ``perceive(scene, camera_pose, rng)`` returns the object's
    observed points (n, 3), the table point (3,) and normal (3,), world frame;
    ``estimate(points, table_point, table_normal, viewpoint)`` the DSQs (world frame) for
    an ``estimate`` method of the registry, ``viewpoint`` (3,) the camera's optical centre;
    a method in :data:`POINT_PLANNERS` plans on the points with its planner. The carry and the
    release are planned from the executed grasp, the hand's pose and the known shape
    (:func:`dsq.trials.release.known_shape`);
    the simulated object pose only decides the outcome. ``log``: a
    :class:`dsq.trial_log.TrialLogger` or None.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    started = time.perf_counter()
    drop = placement(seed_rng, settings, mesh_vertices)
    rng = rng_for(int(seed_rng.integers(2**63)))
    # Perception draws from its own stream, so a perception shared by the methods of one
    # placement leaves every later draw as it would be without sharing.
    perceive_rng = rng_for(int(seed_rng.integers(2**63)))
    scene, settled = settle_dropped(geometry, settings, drop, rng)
    recorder = Recorder(scene, log, settings.log_rate)
    t = scene.data.time

    def event(stage: str, message: str) -> None:
        if log is not None:
            log.event(scene.data.time, stage, message)

    outcome = _Outcome(started, settled, log)
    event("place", f"settled at {np.round(settled[:3, 3], 3).tolist()}")
    cam = camera_pose(scene, FIXED_CAMERA if settings.camera == "fixed" else HAND_CAMERA)
    points, table_point, table_normal = perceive(scene, cam, perceive_rng)
    if log is not None:
        log.cloud(t, points)
    event("perceive", f"{len(points)} object points")

    view = _View(points, table_point, table_normal, cam[:3, 3])
    view, grasps = _estimate_and_plan(method, view, true_parts, settled, settings, estimate, rng, outcome, t)
    if not grasps:
        event("plan", "no grasp found")
        return outcome.result(scene.data.time, False, "no_grasp")

    plan = reachable(scene, grasps, settings)
    # As executed (turned half a turn when that one was reachable), with the fingers' opening.
    chosen = None if plan is None else {**plan.grasp.to_json(), "pose": plan.pose.tolist(),
                                        "opening": float(plan.grasp.opening)}
    outcome.chosen = chosen
    if log is not None:
        log.grasps(t, [g.to_json() for g in grasps[:20]], chosen)
    if plan is None:
        event("plan", f"none of {min(len(grasps), settings.max_attempts)} grasps reachable")
        return outcome.result(scene.data.time, False, "unreachable")
    rank = next(i for i, g in enumerate(grasps) if g is plan.grasp)  # identity: a Grasp holds arrays
    event("plan", f"grasp {rank} of {len(grasps)}, width {plan.grasp.width:.3f} m")
    success, stage = _execute(scene, plan, view, outcome.dsqs, mesh_vertices, settings, recorder, event)
    return outcome.result(scene.data.time, success, stage)


@dataclass(frozen=True)
class _View:
    """What the robot saw: the object's points (n, 3), the table point (3,) and normal (3,)
    (the true table for ``gt``) and the camera's optical centre (3,), world frame."""

    points: np.ndarray
    table_point: np.ndarray
    table_normal: np.ndarray
    viewpoint: np.ndarray


def settle_dropped(geometry: ObjectGeometry, settings: TrialSettings, drop: np.ndarray,
                   rng: np.random.Generator) -> tuple[Scene, np.ndarray]:
    """The scene with the object dropped at ``drop`` (4, 4) (:func:`placement`) and settled,
    and its settled pose (4, 4): the trial's first step (``benchmarks.rest_poses`` tallies it)."""
    scene = build_scene(geometry, settings.scene, drop)
    set_object_pose(scene, drop)
    settle(scene, max_time=4.0)
    # A small random spin, then settle again: an object balanced in an unstable equilibrium
    # (an ellipsoid on its tip) falls into a stable resting pose, as a real one would.
    scene.data.qvel[scene.object_dof_adr + 3 : scene.object_dof_adr + 6] = rng.normal(scale=KICK_SPIN, size=3)
    return scene, settle(scene, max_time=4.0).pose


def _estimate_and_plan(method: str, view: _View, true_parts: Sequence[DSQ], settled: np.ndarray,
                       settings: TrialSettings, estimate: Estimator | None, rng: np.random.Generator,
                       outcome: "_Outcome", t: float) -> tuple[_View, list[Grasp]]:
    """The method's shape (recorded in ``outcome`` and the log) and its ranked grasps."""
    points = view.points
    began = time.perf_counter()
    if REGISTRY[method].kind == "truth":
        dsqs = [d.transformed(settled) for d in true_parts]
        view = _View(points, np.array([0.0, 0.0, settings.scene.table_top]), np.array([0.0, 0.0, 1.0]),
                     view.viewpoint)
    elif method in POINT_PLANNERS:
        dsqs = []
    else:
        assert estimate is not None
        dsqs = estimate(points, view.table_point, view.table_normal, view.viewpoint) if len(points) else []
    outcome.estimate_ms, outcome.dsqs, outcome.observed = 1000.0 * (time.perf_counter() - began), dsqs, len(points)
    if outcome.log is not None and dsqs:
        outcome.log.primitives(t, dsqs)

    began = time.perf_counter()
    # The trial tries at most max_attempts grasps: the planner stops looking once it has them.
    planner = PlannerSettings(samples=settings.grasp_samples, ranking=settings.ranking, max_grasps=settings.max_attempts,
                              standoff=settings.standoff)
    if method in POINT_PLANNERS:
        grasps = POINT_PLANNERS[method](points, view.table_point, view.table_normal, rng, viewpoint=view.viewpoint,
                                        settings=planner) if len(points) else []
    else:
        observed = points if settings.observed_points and REGISTRY[method].kind != "truth" else None
        grasps = plan_grasps(dsqs, view.table_point, view.table_normal, rng, settings=planner,
                             observed=observed) if dsqs else []
    outcome.plan_ms, outcome.candidates = 1000.0 * (time.perf_counter() - began), len(grasps)
    return view, grasps


def _execute(scene: Scene, plan: "Plan", view: _View, dsqs: list[DSQ], mesh_vertices: np.ndarray,
             settings: TrialSettings, recorder: "Recorder", event: Callable[[str, str], None]
             ) -> tuple[bool, str | None]:
    """Approach, close, lift, carry and release; the success and the failure stage (None on
    success)."""
    model, data, body = scene.model, scene.data, scene.object_body_id
    motion.set_gripper(model, data, min(plan.grasp.opening + 0.01, panda.MAX_WIDTH), 0.3, recorder)
    motion.move_arm(model, data, plan.q_pre, 1.5, 0.2, recorder)
    before = object_pose(scene)
    motion.follow_path(model, data, plan.approach_path, 0.8, 0.1, recorder)
    after = object_pose(scene)
    pushed = np.linalg.norm(after[:3, 3] - before[:3, 3]) > settings.push_tolerance or \
        pose_errors(before, after)[1] > math.radians(20.0)
    if pushed:
        event("approach", "the hand pushed the object")
        return False, "collision_on_approach"
    width = motion.close_gripper(model, data, observer=recorder)
    event("close", f"fingers stopped at {width:.3f} m")
    z0 = object_pose(scene)[2, 3]
    in_hand = _in_hand(scene)  # where the object sits in the hand once it is squeezed

    def held() -> bool:
        # Held: both fingers touch it, or it has not moved in the hand (a single contact
        # point can flicker out for a step while the object is carried).
        drift = float(np.linalg.norm(_in_hand(scene)[:3, 3] - in_hand[:3, 3]))
        return motion.held_by_both_fingers(model, data, body) or drift < motion.HELD_DRIFT

    motion.follow_path(model, data, plan.lift_path, 1.0, 0.2, recorder)
    lifted = object_pose(scene)[2, 3] - z0
    if not held() or lifted < 0.5 * settings.lift:
        event("lift", f"not held (raised {lifted:.3f} m)")
        return False, "slipped_on_lift"
    motion.follow_path(model, data, plan.carry_path, 2.0, 0.2, recorder)
    if not held() or object_pose(scene)[2, 3] < z0 + 0.5 * settings.lift:
        event("carry", "dropped on the way")
        return False, "dropped_in_transit"
    # Down into the bin from above it: a short move, so the hand stays clear of the walls.
    shape = known_shape(dsqs, view.points, view.table_point, view.table_normal)
    motion.move_arm(model, data, release_configuration(model, data, plan, shape, scene.config), 0.8, 0.2, recorder)
    motion.set_gripper(model, data, panda.MAX_WIDTH, 0.4, recorder)
    motion.hold(model, data, 1.0, recorder)
    success = _in_bin(scene, mesh_vertices)
    event("release", "in the bin" if success else "missed the bin")
    return success, None if success else "missed_bin"
