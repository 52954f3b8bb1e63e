"""The clear-the-table loop of one scene and one method (VGN's protocol), and its records.

Each round (:func:`clear_table`):

1. **Perceive.** The arm is set exactly at home with the fingers open (the trials' initial
   arm state; the servos leave it millimetres off), then one depth image from the fixed
   camera (:func:`dsq.clutter.scene.render_depth`: the render stage's noise, cropped to the
   clearing area). The noise of round r is drawn from ``rng_for(seed, "clutter-view", r)``, so
   every method meets the same first image of a scene.
2. **Plan.** The method's ranked grasps over the whole scene (:mod:`dsq.clutter.planning`);
   none: ``no_grasp``, and the scene ends there (below).
3. **Reach.** The trials' reachability test (:func:`dsq.trials.trial.reachable`: IK for the
   pre-grasp, the straight-line approach, lift, rise and carry; the first
   ``max_attempts`` grasps of the ranking, each either way round); none: ``unreachable``.
4. **Execute** (:func:`execute_grasp`, the trial's ``_execute`` with the grasped body made
   explicit): open, pre-grasp, approach (the planned object pushed more than
   ``push_tolerance`` or turned by 20°: ``collision_on_approach``), close; the *grasped* object
   is the one both fingers touch (the planned one when it is among them; with none, the
   planned one is watched, as the trial does, and the record names none); lift (not held:
   ``slipped_on_lift``), carry (``dropped_in_transit``), release over the bin planned from the
   known shape (:mod:`dsq.trials.release`); success when the grasped object rests in the bin,
   else ``missed_bin``.
5. **Retreat and tidy.** Open the hand, back out along the approach when the hand is still
   among the objects, go home, let the scene settle; every object resting in the bin is taken
   out (cleared), every object that left the clearing area or the table is taken out too
   (lost: not cleared).

The loop stops when the table is clear (``cleared``), after ``max_failures`` failed grasps in
a row (``failures``), when the method finds no grasp (``no_grasp``) or after ``max_rounds``
rounds (``rounds``). As in VGN's ``clutter_removal.py`` ("no detections found, abort this
round"), a round without a grasp ends the scene and is no grasp tried; a round whose grasps
are all unreachable is a failed one (the method proposed grasps and none could be done).
Everything is seeded and the physics is deterministic, so the same scene, method and seed
give the same records.

A :class:`SceneRecord` holds the rounds (:class:`RoundRecord`: planned and grasped object,
success, failure stage, what was cleared and lost, timings); its ``grasps``, ``successes``,
``cleared`` and ``objects`` give the benchmark's two rates. With a
:class:`dsq.trial_log.TrialLogger` each round's cloud, estimates, grasps, events, the joint
states and the pose of the object in hand go to the scene's MCAP file, and the outcome (the
table cleared or not, the records) at the end (docs/clear_table.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import mujoco
import numpy as np

from dsq.clutter.layouts import LayoutSettings
from dsq.clutter.planning import Candidate, Planner, RoundPlan
from dsq.clutter.scene import ClutterScene, render_depth
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for
from dsq.sim import motion, panda
from dsq.sim.ik import pose_errors
from dsq.trials.trial import (
    FAILURE_STAGES,
    Plan,
    Recorder,
    TrialSettings,
    reachable,
    release_configuration,
)

__all__ = [
    "FAILURE_STAGES",
    "STOP_REASONS",
    "RoundRecord",
    "RoundSettings",
    "SceneRecord",
    "clear_table",
    "execute_grasp",
]

#: Why a scene's loop ended.
STOP_REASONS: tuple[str, ...] = ("cleared", "failures", "no_grasp", "rounds")


@dataclass(frozen=True)
class RoundSettings:
    """The loop's settings: ``trial`` (the trials' motion and reach settings and scene
    config), ``render`` (the camera), ``layout`` (its clearing area), at most ``max_rounds``
    rounds, stop after ``max_failures`` failed grasps in a row (and after a round without a
    grasp, :func:`clear_table`)."""

    trial: TrialSettings
    render: RenderSettings
    layout: LayoutSettings = LayoutSettings()
    max_rounds: int = 10
    max_failures: int = 2


@dataclass
class RoundRecord:
    """One round: its index, the ``planned`` and the ``grasped`` object (labels,
    :attr:`dsq.clutter.scene.ClutterObject.label`; None when there was none), ``success``,
    ``failure_stage`` (None on success), the objects ``cleared`` (in the bin) and ``lost``
    (out of the area) after it, the ranking's length (``candidates``),
    the objects ``perceived``, wall seconds of estimation, planning and the whole round, and
    the simulated time at its end."""

    round: int
    planned: str | None
    grasped: str | None
    success: bool
    failure_stage: str | None
    cleared: list[str]
    lost: list[str]
    candidates: int
    perceived: int
    estimate_s: float
    plan_s: float
    wall_s: float
    sim_time: float


@dataclass
class SceneRecord:
    """One scene cleared by one method: ``layout``, scene ``index``, ``seed``, ``method``, the
    ``objects`` on the table at the start (labels), the ``rounds``, why it ``stopped`` and the
    wall seconds."""

    layout: str
    index: int
    seed: int
    method: str
    objects: list[str]
    rounds: list[RoundRecord] = field(default_factory=list)
    stopped: str = ""
    wall_s: float = 0.0

    @property
    def grasps(self) -> int:
        """Grasps tried: every round but one that found no grasp (the scene's last, as in VGN);
        one whose grasps were all unreachable is a failed grasp."""
        return sum(r.failure_stage != "no_grasp" for r in self.rounds)

    @property
    def successes(self) -> int:
        return sum(r.success for r in self.rounds)

    @property
    def cleared(self) -> int:
        """Objects that ended in the bin."""
        return sum(len(r.cleared) for r in self.rounds)

    @property
    def first_success(self) -> bool | None:
        """The first round's outcome (None when there was none)."""
        return self.rounds[0].success if self.rounds else None

    def to_json(self) -> dict[str, Any]:
        return {"layout": self.layout, "index": self.index, "seed": self.seed, "method": self.method,
                "objects": list(self.objects), "stopped": self.stopped, "wall_s": self.wall_s,
                "grasps": self.grasps, "successes": self.successes, "cleared": self.cleared,
                "rounds": [asdict(r) for r in self.rounds]}


def _no_pose() -> None:
    """The recorder's object pose between grasps: none (the log's one object frame holds the
    object in the hand, from the close to the end of the round)."""
    return None


def _in_hand(scene: ClutterScene, i: int) -> np.ndarray:
    """Object ``i``'s pose (4, 4) in the grip frame."""
    from dsq.cloud.frames import invert_transform

    return invert_transform(panda.grip_pose(scene.data)) @ scene.pose(i)


def _grasped(scene: ClutterScene, planned: int) -> int:
    """The object both fingers touch: ``planned`` when it is one of them, else the first
    (−1: none)."""
    held = [int(i) for i in np.flatnonzero(scene.active)
            if motion.held_by_both_fingers(scene.model, scene.data, int(scene.bodies[i]))]
    if planned in held or not held:
        return planned if held else -1
    return held[0]


def execute_grasp(scene: ClutterScene, plan: Plan, candidate: Candidate, settings: TrialSettings,
                  recorder: Recorder, event: Callable[[str, str], None]) -> tuple[bool, str | None, int]:
    """Approach, close, lift, carry and release (module docstring, step 4); the success, the
    failure stage (None on success) and the grasped object's index (−1: none). From the close
    on, ``recorder`` (:class:`dsq.trials.trial.Recorder`) logs the pose of the object in the
    hand."""
    model, data = scene.model, scene.data
    planned = candidate.target
    motion.set_gripper(model, data, min(plan.grasp.opening + 0.01, panda.MAX_WIDTH), 0.3, recorder)
    motion.move_arm(model, data, plan.q_pre, 1.5, 0.2, recorder)
    before = scene.pose(planned) if planned >= 0 else None
    motion.follow_path(model, data, plan.approach_path, 0.8, 0.1, recorder)
    if before is not None:
        after = scene.pose(planned)
        if np.linalg.norm(after[:3, 3] - before[:3, 3]) > settings.push_tolerance or \
                pose_errors(before, after)[1] > math.radians(20.0):
            event("approach", "the hand pushed the object")
            return False, "collision_on_approach", -1
    width = motion.close_gripper(model, data, observer=recorder)
    touched = _grasped(scene, planned)
    event("close", f"fingers stopped at {width:.3f} m, "
                   f"{'on ' + scene.objects[touched].label if touched >= 0 else 'no object between both'}")
    # Nothing between both fingers: lift all the same (a single contact may hold it), watching
    # the planned object, as the trial does.
    body = touched if touched >= 0 else planned
    if body < 0:
        motion.follow_path(model, data, plan.lift_path, 1.0, 0.2, recorder)
        event("lift", "nothing in the hand")
        return False, "slipped_on_lift", -1
    recorder.pose = lambda: scene.pose(body)
    z0 = scene.pose(body)[2, 3]
    in_hand = _in_hand(scene, body)

    def held() -> bool:
        drift = float(np.linalg.norm(_in_hand(scene, body)[:3, 3] - in_hand[:3, 3]))
        return motion.held_by_both_fingers(model, data, int(scene.bodies[body])) or drift < motion.HELD_DRIFT

    motion.follow_path(model, data, plan.lift_path, 1.0, 0.2, recorder)
    lifted = scene.pose(body)[2, 3] - z0
    if not held() or lifted < 0.5 * settings.lift:
        event("lift", f"not held (raised {lifted:.3f} m)")
        return False, "slipped_on_lift", touched
    motion.follow_path(model, data, plan.carry_path, 2.0, 0.2, recorder)
    if not held() or scene.pose(body)[2, 3] < z0 + 0.5 * settings.lift:
        event("carry", "dropped on the way")
        return False, "dropped_in_transit", body
    q = release_configuration(model, data, plan, candidate.shape, scene.config)
    motion.move_arm(model, data, q, 0.8, 0.2, recorder)
    motion.set_gripper(model, data, panda.MAX_WIDTH, 0.4, recorder)
    motion.hold(model, data, 1.0, recorder)
    success = scene.in_bin(body)
    event("release", "in the bin" if success else "missed the bin")
    return success, None if success else "missed_bin", body


def _retreat(scene: ClutterScene, plan: Plan | None, stage: str | None, recorder: Recorder) -> None:
    """Open the hand, back out along the approach when the hand stopped among the objects,
    and go home."""
    model, data = scene.model, scene.data
    if plan is not None:  # else the arm never left home
        motion.set_gripper(model, data, panda.MAX_WIDTH, 0.3, recorder)
        if stage == "collision_on_approach":
            motion.follow_path(model, data, [*plan.approach_path[::-1][1:], plan.q_pre], 0.8, 0.1, recorder)
        motion.move_arm(model, data, panda.HOME, 1.5, 0.2, recorder)


def _name(scene: ClutterScene, i: int) -> str | None:
    return scene.objects[i].label if i >= 0 else None


def _tidy(scene: ClutterScene, area: np.ndarray) -> tuple[list[int], list[int]]:
    """Let the scene settle, then take out every object in the bin (cleared) and every one
    outside the clearing ``area`` (2, 3) (lost); their indices."""
    scene.settle(max_time=2.0)
    cleared = [int(i) for i in np.flatnonzero(scene.active) if scene.in_bin(int(i))]
    for i in cleared:
        scene.park(i)
    lost = [int(i) for i in np.flatnonzero(scene.active) if not scene.on_table(int(i), area)]
    for i in lost:
        scene.park(i)
    mujoco.mj_forward(scene.model, scene.data)
    return cleared, lost


def _round(scene: ClutterScene, planner: Planner, settings: RoundSettings, seed: int, r: int, area: np.ndarray,
           recorder: Recorder, log: Any) -> RoundRecord:
    """Round ``r`` of :func:`clear_table` (module docstring, steps 1–5)."""
    began = time.perf_counter()

    def event(stage: str, message: str) -> None:
        if log is not None:
            log.event(scene.data.time, stage, message)

    # Exactly home, fingers exactly open (the servos leave millimetres, and push the fingers
    # a hair past their limit, which the IK's frozen joints cannot start from): every round
    # starts from the trials' initial arm state.
    panda.set_configuration(scene.model, scene.data, panda.HOME, panda.MAX_WIDTH)
    t = scene.data.time
    view = render_depth(scene, settings.render, rng_for(seed, "clutter-view", r), area)
    event("perceive", f"round {r}: {int((view.depth > 0).sum())} returns, {int(scene.active.sum())} objects")
    result: RoundPlan = planner(scene, view, int(rng_for(seed, "clutter-plan", r).integers(2**31)))
    if log is not None:
        log.cloud(t, result.points)
        estimates = [d for dsqs in result.estimates for d in dsqs]
        if estimates:
            log.primitives(t, estimates)
    success, stage, grasped, planned, plan = False, "no_grasp", -1, -1, None
    if result.candidates:
        plan = reachable(scene, [c.grasp for c in result.candidates], settings.trial)  # type: ignore[arg-type]
        chosen = None
        if plan is not None:
            candidate = next(c for c in result.candidates if c.grasp is plan.grasp)  # identity: arrays inside
            planned = candidate.target
            chosen = {**plan.grasp.to_json(), "pose": plan.pose.tolist()}
        if log is not None:
            log.grasps(t, [c.grasp.to_json() for c in result.candidates[:20]], chosen)
        if plan is None:
            stage = "unreachable"
            event("plan", f"none of {min(len(result.candidates), settings.trial.max_attempts)} grasps reachable")
        else:
            event("plan", f"grasp on {_name(scene, planned)}, width {plan.grasp.width:.3f} m")
            success, stage, grasped = execute_grasp(scene, plan, candidate, settings.trial, recorder, event)
    else:
        event("plan", result.note or "no grasp found")
    _retreat(scene, plan, stage, recorder)
    recorder.pose = _no_pose
    cleared, lost = _tidy(scene, area)
    names = [o.label for o in scene.objects]
    return RoundRecord(r, _name(scene, planned), _name(scene, grasped), bool(success), stage,
                       [names[i] for i in cleared], [names[i] for i in lost], len(result.candidates),
                       len(result.targets), float(result.estimate_s), float(result.plan_s),
                       time.perf_counter() - began, float(scene.data.time))


def clear_table(scene: ClutterScene, planner: Planner, method: str, settings: RoundSettings, seed: int,
                layout: str = "", index: int = 0, log: Any = None) -> SceneRecord:
    """Clear ``scene`` (its objects laid out, :mod:`dsq.clutter.layouts`) with ``planner`` (the
    method ``method``) round by round (module docstring); ``seed`` keys every draw;
    ``layout`` and ``index`` only label the record; ``log`` a
    :class:`dsq.trial_log.TrialLogger` or None."""
    started = time.perf_counter()
    area = settings.layout.area_box(scene.config.table_top)
    record = SceneRecord(layout, index, int(seed), method, [o.label for o, on in zip(scene.objects, scene.active) if on])
    recorder = Recorder(scene, log, settings.trial.log_rate, _no_pose)
    in_row = 0
    for r in range(settings.max_rounds):
        if not scene.active.any() or in_row >= settings.max_failures:
            break
        record.rounds.append(_round(scene, planner, settings, seed, r, area, recorder, log))
        if record.rounds[-1].failure_stage == "no_grasp":
            break  # VGN: no grasp found, the scene ends (module docstring)
        in_row = 0 if record.rounds[-1].success else in_row + 1
    if not scene.active.any():
        record.stopped = "cleared"
    elif record.rounds and record.rounds[-1].failure_stage == "no_grasp":
        record.stopped = "no_grasp"
    else:
        record.stopped = "failures" if in_row >= settings.max_failures else "rounds"
    record.wall_s = time.perf_counter() - started
    if log is not None:
        done = record.stopped == "cleared"
        log.outcome(scene.data.time, done, None if done else f"not_cleared_{record.stopped}", None,
                    {"record": record.to_json()})
    return record
