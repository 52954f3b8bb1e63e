"""From one depth frame of a table with objects on it to every object's DSQs and grasps.

:func:`run_scene` = :func:`check_frame` → :func:`dsq.scene.segmentation.segment_depth` (the
table and one mask per object, camera frame) → :func:`complete_scene`: each object's points
in the output frame (the robot's when a camera pose is given, else the camera's) recognised
by :meth:`dsq.estimate.recognition.Recogniser.recognise` with the camera as viewpoint and the
table as support, then grasped by the DSQ planner with the hand kept clear of the table, of
the other objects' estimates and of every other point the camera saw above the table
(:class:`dsq.scene.obstacles.SceneGeometry`), and of the object's own seen points. The grasps
of all objects are ranked together by the planner's score (top-down first, then antipodal
quality).

An object no grasp fits (wider than the hand everywhere, or boxed in) keeps its DSQs, gets no
grasps and a note; a scene is not refused for it (its shapes are still an answer).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dsq.cloud.frames import apply_transform
from dsq.estimate.table import TablePlane
from dsq.render.camera import Intrinsics
from dsq.scene.calibration import pose_from_array
from dsq.scene.frame_io import check_depth
from dsq.scene.segmentation import FrameSegmentation, segment_depth
from dsq.seeding import rng_for

if TYPE_CHECKING:  # the planner and the networks load fcl and torch: imported where used
    from dsq.estimate.recognition import Recogniser
    from dsq.grasp.planner import Grasp
    from dsq.shape.primitive import DSQ

__all__ = [
    "DEFAULT_MAX_GRASPS",
    "OBSTACLE_MIN_POINTS",
    "RankedGrasp",
    "SceneObject",
    "SceneResult",
    "check_frame",
    "complete_scene",
    "run_scene",
]

#: Grasps kept per object when the caller does not say.
DEFAULT_MAX_GRASPS = 20
#: Groups of points above the table with fewer points than this are sensor noise, not
#: obstacles (4σ of the table's noise lets a few isolated pixels through).
OBSTACLE_MIN_POINTS = 10


@dataclass(frozen=True, eq=False)  # eq=False: arrays inside, compared by identity
class SceneObject:
    """One object of the frame: ``mask`` (H, W) bool its pixels; ``bbox`` (u0, v0, u1, v1)
    the mask's pixel box, half-open (u0 <= u < u1, v0 <= v < v1); ``points`` (n, 3) its
    observed points in the output frame; ``dsqs`` its estimate there; ``grasps`` its
    collision-free grasps, best first (:class:`dsq.grasp.planner.Grasp`); ``note`` why it has
    none (None when it has some)."""

    mask: np.ndarray
    bbox: tuple[int, int, int, int]
    points: np.ndarray
    dsqs: list[DSQ]
    grasps: list[Grasp]
    note: str | None = None


@dataclass(frozen=True)
class RankedGrasp:
    """One entry of the scene's ranking: grasp ``grasp`` of object ``object`` (indices into
    :attr:`SceneResult.objects` and its ``grasps``) and its ``score``."""

    object: int
    grasp: int
    score: float


@dataclass(frozen=True, eq=False)
class SceneResult:
    """What :func:`run_scene` found: ``table`` (output frame, normal up towards the camera);
    ``objects`` largest first; ``ranking`` every grasp of the scene, best first; ``timings``
    seconds per step (``segment``, ``recognise``, ``grasp``, ``total``); ``camera_pose``
    (4, 4) camera-to-output transform (the identity in the camera frame); ``frame``
    ``"robot"`` or ``"camera"``; ``intrinsics``; ``table_points`` how many returns lie on
    the table; ``notes`` what was left out and why."""

    table: TablePlane
    objects: list[SceneObject]
    ranking: list[RankedGrasp]
    timings: dict[str, float]
    camera_pose: np.ndarray
    frame: str
    intrinsics: Intrinsics
    table_points: int
    notes: list[str] = field(default_factory=list)

    def best(self) -> tuple[SceneObject, Grasp] | None:
        """The best grasp of the scene with its object, or None when nothing can be grasped."""
        if not self.ranking:
            return None
        top = self.ranking[0]
        return self.objects[top.object], self.objects[top.object].grasps[top.grasp]


def check_frame(depth: np.ndarray, intrinsics: Intrinsics, camera_pose: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """``depth`` (H, W) checked against ``intrinsics`` (:func:`dsq.scene.frame_io.check_depth`)
    and ``camera_pose`` (4, 4) or None checked as a rigid transform; the one-line errors of
    those checks otherwise."""
    depth = check_depth(depth, intrinsics)
    return depth, None if camera_pose is None else pose_from_array(camera_pose, "camera pose")


def _table_out(table: TablePlane, pose: np.ndarray) -> TablePlane:
    """``table`` (camera frame) in the frame ``pose`` (4, 4) maps the camera frame into."""
    normal = pose[:3, :3] @ table.normal
    return TablePlane(normal, table.offset - float(normal @ pose[:3, 3]))


def _bbox(pixels: np.ndarray) -> tuple[int, int, int, int]:
    """Half-open pixel box (u0, v0, u1, v1) of ``pixels`` (n, 2) (u, v)."""
    lo, hi = pixels.min(axis=0), pixels.max(axis=0) + 1
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def _obstacle_points(segmentation: FrameSegmentation) -> np.ndarray:
    """(n,) bool: the points above the table in groups of :data:`OBSTACLE_MIN_POINTS` or more."""
    components = segmentation.components
    counts = np.bincount(components[components >= 0], minlength=1)
    return (components >= 0) & (counts[np.maximum(components, 0)] >= OBSTACLE_MIN_POINTS)


def _plan(dsqs_per_object: list[list[DSQ]], points: np.ndarray, owners: np.ndarray, obstacle: np.ndarray,
          table: TablePlane, max_grasps: int, seed: int, ranking: str | None) -> list[list[Grasp]]:
    """Each object's grasps (best first) among the others (:class:`SceneGeometry`)."""
    from dsq.grasp.hand import ObjectCollider, load_panda_hand
    from dsq.grasp.planner import plan, tabletop_settings
    from dsq.scene.obstacles import SceneGeometry

    hand = load_panda_hand()
    settings = tabletop_settings(max_grasps, ranking=ranking)  # backing off from the table as the trials do
    colliders = [ObjectCollider(dsqs, hand) for dsqs in dsqs_per_object]
    grasps = []
    for k, dsqs in enumerate(dsqs_per_object):  # a few objects; each plan is vectorised
        others = [c for j, c in enumerate(colliders) if j != k]
        geometry = SceneGeometry(dsqs, points[obstacle & (owners != k)], hand, others, observed=points[owners == k])
        grasps.append(plan(geometry, table.point, table.normal, rng_for(seed, "scene-grasps", k), settings, hand))
    return grasps


def _rank(grasps: list[list[Grasp]]) -> list[RankedGrasp]:
    """Every grasp of every object, best score first (ties: object order, then grasp order)."""
    entries = [RankedGrasp(k, i, float(g.score)) for k, found in enumerate(grasps) for i, g in enumerate(found)]
    order = np.argsort(-np.array([e.score for e in entries]), kind="stable") if entries else []
    return [entries[i] for i in order]


def complete_scene(segmentation: FrameSegmentation, intrinsics: Intrinsics, recogniser: Recogniser,
                   camera_pose: np.ndarray | None = None, max_grasps: int = DEFAULT_MAX_GRASPS, seed: int = 0,
                   timings: dict[str, float] | None = None, ranking: str | None = None) -> SceneResult:
    """Recognise and grasp every object of ``segmentation`` (module docstring) with the loaded
    ``recogniser`` (:class:`dsq.estimate.recognition.Recogniser`); ``camera_pose`` (4, 4)
    camera-to-robot or None (camera frame); at most ``max_grasps`` grasps per object, scored
    by the planner's ``ranking`` (:data:`dsq.grasp.planner.RANKINGS`; None: the library's
    default); ``seed`` keys the planner's samples; ``timings`` the steps already timed."""
    from dsq.grasp.antipodal import MAX_WIDTH

    timings = dict(timings or {})
    began = time.perf_counter()
    pose = np.eye(4) if camera_pose is None else np.asarray(camera_pose, dtype=np.float64)
    points = apply_transform(pose, segmentation.points)
    table = _table_out(segmentation.table.plane, pose)
    viewpoint = pose[:3, 3].copy()
    owners = np.full(len(points), -1, dtype=np.int64)
    for k, component in enumerate(segmentation.objects):
        owners[segmentation.components == component] = k
    count = len(segmentation.objects)
    dsqs = recogniser.recognise_many([points[owners == k] for k in range(count)], [viewpoint] * count, [table] * count)
    timings["recognise"] = time.perf_counter() - began
    began = time.perf_counter()
    grasps = _plan(dsqs, points, owners, _obstacle_points(segmentation), table, max_grasps, seed, ranking)
    timings["grasp"] = time.perf_counter() - began
    objects = []
    for k in range(len(segmentation.objects)):
        mine = owners == k
        note = None if grasps[k] else (f"no collision-free grasp: wider than the Panda hand's {1000 * MAX_WIDTH:.0f} mm "
                                        "wherever it can be reached, or hemmed in by the table and its neighbours")
        objects.append(SceneObject(segmentation.mask(k), _bbox(segmentation.pixels[mine]), points[mine], dsqs[k],
                                   grasps[k], note))
    timings["total"] = sum(v for key, v in timings.items() if key != "total")
    return SceneResult(table, objects, _rank(grasps), timings, pose, "camera" if camera_pose is None else "robot",
                       intrinsics, int(segmentation.table.inliers.sum()), list(segmentation.notes))


def run_scene(depth: np.ndarray, intrinsics: Intrinsics, recogniser: Recogniser, camera_pose: np.ndarray | None = None,
              max_grasps: int = DEFAULT_MAX_GRASPS, seed: int = 0, ranking: str | None = None,
              creases: bool = True) -> SceneResult:
    """Table, objects, DSQs and ranked grasps of one depth frame.

    ``depth`` (H, W) float metres, camera-frame z (0, NaN or inf: no return), with the
    camera's ``intrinsics`` (width W, height H); ``recogniser`` a loaded
    :class:`dsq.estimate.recognition.Recogniser`; ``camera_pose`` (4, 4) camera-to-robot
    (OpenCV camera axes) or None: the results are in the robot's frame, else the camera's;
    at most ``max_grasps`` grasps per object, scored by the planner's ``ranking``
    (:data:`dsq.grasp.planner.RANKINGS`; None: the library's default); ``seed`` seeds the
    table's RANSAC and the planner (the recogniser draws from its own seed); ``creases`` False
    parts objects at depth jumps only (:func:`dsq.scene.segmentation.segment_depth`). A
    :class:`dsq.errors.DsqError` (one line) for a frame that does not match the intrinsics, has no return, no table or nothing
    on the table.
    """
    began = time.perf_counter()
    depth, pose = check_frame(depth, intrinsics, camera_pose)
    segmentation = segment_depth(depth, intrinsics, seed, creases)
    return complete_scene(segmentation, intrinsics, recogniser, pose, max_grasps, seed,
                          {"segment": time.perf_counter() - began}, ranking)
