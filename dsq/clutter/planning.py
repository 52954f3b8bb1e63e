"""Each method's ranked grasps on one depth image of a clutter scene, all with the hand kept
clear of the other objects.

- ``dsqnet_vis`` (the issue's "sdsfn"): :func:`dsq.scene.pipeline.run_scene` on the depth
  image with the camera's intrinsics and pose — segmentation, recognition, the DSQ planner
  with the other objects' estimates and every other point above the table as obstacles
  (:class:`dsq.scene.obstacles.SceneGeometry`), the scene-wide ranking.
- ``hull`` and ``obb`` (the issue's "box"): the same segmentation
  (:func:`dsq.scene.segmentation.segment_depth`), then each object's observed points go to the
  baseline's geometry (:class:`dsq.grasp.hull.HullGeometry`,
  :class:`dsq.grasp.obb.BoxGeometry`), wrapped in :class:`ObstacleGeometry` so that the
  other objects' observed points (the points above the table in groups of
  :data:`dsq.scene.pipeline.OBSTACLE_MIN_POINTS` or more, not this object's) are obstacles of
  the hand's cheap test, exactly as :class:`~dsq.scene.obstacles.SceneGeometry` uses them.
  What they do not check: the unseen parts of the other objects (the DSQ pipeline has the
  neighbours' estimated DSQs for that; a baseline has nothing but points).
- ``gt``: every object on the table at its true pose. An object with parts (a Table 4.3
  object) is planned on its true DSQs (:class:`dsq.grasp.selection.UnionGeometry`); a
  household mesh has none, so its best available truth is its full true surface: the hull
  planner on the true mesh's points (the convex hull of the whole mesh, not of a view; it
  fills a mug's inside and handle hole). The other objects are obstacles by their true
  surfaces (:meth:`dsq.clutter.scene.ClutterObject.surface_points`, the cheap test) and, those
  with parts, by their true DSQs (:class:`dsq.grasp.hand.ObjectCollider`, the exact test).
  The table is the true one.

Every object gets at most :data:`dsq.scene.pipeline.DEFAULT_MAX_GRASPS` grasps; the grasps of
all objects are ranked together by the planner's score (top-down first), ties in object then
grasp order, as :func:`dsq.scene.pipeline.run_scene` ranks them. Each grasp carries what the
robot knows of its object's shape (:func:`dsq.trials.release.known_shape`: the DSQs when there
are, else the observed points and their shadow on the table), for the release over the bin,
and the object it lands on (``target``: the true owner of most of the mask's pixels, for the
records; the planners never read it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from dsq.clutter.scene import ClutterScene, DepthView
from dsq.grasp.planner import Grasp, PlannerGeometry, PlannerSettings, Proposal, plan, tabletop_settings
from dsq.scene.pipeline import DEFAULT_MAX_GRASPS, OBSTACLE_MIN_POINTS
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ

__all__ = [
    "CLUTTER_METHODS",
    "Candidate",
    "ObstacleGeometry",
    "Planner",
    "RoundPlan",
    "method_planner",
    "plan_dsqnet",
    "plan_points",
    "plan_truth",
]

#: The methods of the benchmark (:mod:`dsq.methods` names): the issue's sdsfn, hull, box, gt.
CLUTTER_METHODS: tuple[str, ...] = ("dsqnet_vis", "gt", "hull", "obb")


@dataclass
class Candidate:
    """One grasp of the scene's ranking: ``grasp`` (world frame), the object index it lands on
    (``target``, −1 when the mask is no object's), the known ``shape`` (m, 3) of its object
    (world, at perception) and its mask's index among the ``perceived`` objects (``seen``)."""

    grasp: Grasp
    target: int
    shape: np.ndarray
    seen: int


@dataclass
class RoundPlan:
    """A method's answer to one image: ``candidates`` best first; per perceived object its
    ``estimates`` (DSQs, world; empty for the point baselines) and ``targets``; ``points`` (n, 3)
    every perceived object's observed points (world, for the log); ``estimate_s`` and
    ``plan_s`` (wall seconds) and a ``note`` when the image gave nothing."""

    candidates: list[Candidate]
    estimates: list[list[DSQ]] = field(default_factory=list)
    targets: list[int] = field(default_factory=list)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    estimate_s: float = 0.0
    plan_s: float = 0.0
    note: str | None = None


#: A method: (scene, view, seed) → its plan for the view.
Planner = Callable[[ClutterScene, DepthView, int], RoundPlan]


class ObstacleGeometry(PlannerGeometry):
    """Another planner geometry ``base`` (one object) among ``obstacle_points`` (m, 3), the
    rest of the scene, and ``colliders`` (exact tests of other objects,
    :class:`dsq.grasp.hand.ObjectCollider`) — :class:`dsq.scene.obstacles.SceneGeometry`'s two
    additions for any geometry (its samples and mass properties are the base's). Only the
    obstacle points within the hand's reach of ``own_points`` (k, 3), the object's, are kept."""

    def __init__(self, base: PlannerGeometry, own_points: np.ndarray, obstacle_points: np.ndarray, hand: Any,
                 colliders: Sequence[Any] = ()) -> None:
        from dsq.grasp.hand_points import PointCells, within_reach

        self.base = base
        self.obstacle_points = within_reach(obstacle_points, own_points, hand)
        self._cells = PointCells.of(self.obstacle_points)
        self.colliders = list(colliders)

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: Any) -> Proposal:
        return self.base.propose(rng, settings, hand)

    def cheap_collisions(self, hand: Any, poses: np.ndarray, openings: np.ndarray, points: np.ndarray) -> np.ndarray:
        from dsq.grasp.hand_points import points_in_hand

        hit = self.base.cheap_collisions(hand, poses, openings, points)
        free = ~hit
        hit[free] = points_in_hand(hand, poses[free], openings[free], self._cells)
        return hit

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> Any:
        """The object's estimated solid: the base geometry's (the weight-aware rankings)."""
        return self.base.mass_properties(table_point, table_normal)

    def exact_collisions(self, hand: Any, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        hit = self.base.exact_collisions(hand, poses, openings)
        for collider in self.colliders:
            free = np.flatnonzero(~hit)
            if free.size == 0:
                break
            hit[free] = collider.collisions(poses[free], openings[free])
        return hit


def _ranked(grasps: list[list[Grasp]], targets: list[int], shapes: list[np.ndarray]) -> list[Candidate]:
    """Every object's grasps in one list, best score first (ties: object, then grasp order)."""
    entries = [Candidate(g, targets[k], shapes[k], k) for k, found in enumerate(grasps) for g in found]
    order = np.argsort(-np.array([c.grasp.score for c in entries]), kind="stable") if entries else []
    return [entries[i] for i in order]


def _majority_owner(owner: np.ndarray) -> int:
    """The object index most of ``owner`` (m,) is (−1 when none is an object's)."""
    owner = owner[owner >= 0]
    return int(np.bincount(owner).argmax()) if owner.size else -1


def plan_dsqnet(view: DepthView, recogniser: Any, seed: int, samples: int = 300,
                ranking: str | None = None) -> RoundPlan:
    """``dsqnet_vis`` (module docstring), ranked by the planner's ``ranking`` (None: the
    library's default). ``samples`` is the planner's (run_scene's,
    :func:`~dsq.grasp.planner.tabletop_settings`, is 300 as well)."""
    from dsq.errors import DsqError
    from dsq.scene.pipeline import run_scene
    from dsq.trials.release import known_shape

    del samples  # run_scene plans with tabletop_settings' samples (300)
    try:
        result = run_scene(view.depth, view.intrinsics, recogniser, view.camera_pose, DEFAULT_MAX_GRASPS, seed,
                           ranking)
    except DsqError as exc:  # no table or nothing on it
        return RoundPlan([], note=str(exc))
    targets, shapes, estimates, clouds = [], [], [], []
    table = result.table
    for obj in result.objects:
        targets.append(_majority_owner(view.owner[obj.mask]))
        shapes.append(known_shape(obj.dsqs, obj.points, table.point, table.normal))
        estimates.append(list(obj.dsqs))
        clouds.append(obj.points)
    candidates = []
    for entry in result.ranking:
        k = entry.object
        candidates.append(Candidate(result.objects[k].grasps[entry.grasp], targets[k], shapes[k], k))
    timings = result.timings
    return RoundPlan(candidates, estimates, targets, np.concatenate(clouds) if clouds else np.zeros((0, 3)),
                     timings.get("segment", 0.0) + timings.get("recognise", 0.0), timings.get("grasp", 0.0))


def _segmented(view: DepthView, seed: int) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, Any]:
    """The view's segmentation (:func:`dsq.scene.segmentation.segment_depth`) in the world:
    the segmentation, its points (n, 3) in the world, each point's object (n,) (−1: none),
    the obstacle mask (n,) and the table (a world :class:`~dsq.estimate.table.TablePlane`)."""
    from dsq.cloud.frames import apply_transform
    from dsq.estimate.table import TablePlane
    from dsq.scene.segmentation import segment_depth

    segmentation = segment_depth(view.depth, view.intrinsics, seed)
    pose = view.camera_pose
    points = apply_transform(pose, segmentation.points)
    normal = pose[:3, :3] @ segmentation.table.plane.normal
    table = TablePlane(normal, segmentation.table.plane.offset - float(normal @ pose[:3, 3]))
    owners = np.full(len(points), -1, dtype=np.int64)
    for k, component in enumerate(segmentation.objects):
        owners[segmentation.components == component] = k
    components = segmentation.components
    counts = np.bincount(components[components >= 0], minlength=1)
    obstacle = (components >= 0) & (counts[np.maximum(components, 0)] >= OBSTACLE_MIN_POINTS)
    return segmentation, points, owners, obstacle, table


def plan_points(view: DepthView, method: str, seed: int, samples: int = 300, ranking: str | None = None) -> RoundPlan:
    """``hull`` or ``obb`` (module docstring) with ``samples`` hull samples (``hull`` only),
    ranked by the planner's ``ranking`` (None: the library's default)."""
    from dsq.errors import DsqError
    from dsq.grasp.hand import load_panda_hand
    from dsq.grasp.hull import HullGeometry
    from dsq.grasp.obb import BoxGeometry
    from dsq.trials.release import known_shape

    began = time.perf_counter()
    try:
        segmentation, points, owners, obstacle, table = _segmented(view, seed)
    except DsqError as exc:
        return RoundPlan([], note=str(exc))
    segment_s = time.perf_counter() - began
    began = time.perf_counter()
    hand = load_panda_hand()
    settings = tabletop_settings(DEFAULT_MAX_GRASPS, samples, ranking)
    grasps, targets, shapes, clouds = [], [], [], []
    for k in range(len(segmentation.objects)):
        mine = owners == k
        own = points[mine]
        u, v = segmentation.pixels[mine].T
        targets.append(_majority_owner(view.owner[v, u]))
        shapes.append(known_shape([], own, table.point, table.normal))
        clouds.append(own)
        base = HullGeometry(own, table.point, table.normal) if method == "hull" else \
            BoxGeometry(own, table.point, table.normal)
        geometry = ObstacleGeometry(base, own, points[obstacle & ~mine], hand)
        grasps.append(plan(geometry, table.point, table.normal, rng_for(seed, "clutter-grasps", k), settings, hand))
    return RoundPlan(_ranked(grasps, targets, shapes), [[] for _ in targets], targets,
                     np.concatenate(clouds) if clouds else np.zeros((0, 3)), segment_s, time.perf_counter() - began)


def plan_truth(scene: ClutterScene, view: DepthView, seed: int, samples: int = 300,
               ranking: str | None = None) -> RoundPlan:
    """``gt`` (module docstring): every object on the table at its true pose, ranked by the
    planner's ``ranking`` (None: the library's default)."""
    from dsq.grasp.hand import ObjectCollider, load_panda_hand
    from dsq.grasp.hull import HullGeometry
    from dsq.grasp.selection import UnionGeometry
    from dsq.trials.release import known_shape

    began = time.perf_counter()
    hand = load_panda_hand()
    settings = tabletop_settings(DEFAULT_MAX_GRASPS, samples, ranking)
    table_point = np.array([0.0, 0.0, scene.config.table_top])
    normal = np.array([0.0, 0.0, 1.0])
    active = [int(i) for i in np.flatnonzero(scene.active)]
    poses = {i: scene.pose(i) for i in active}
    dsqs = {i: [d.transformed(poses[i]) for d in scene.objects[i].parts] for i in active}
    surfaces = {i: scene.objects[i].surface_points() @ poses[i][:3, :3].T + poses[i][:3, 3] for i in active}
    colliders = {i: ObjectCollider(dsqs[i], hand) for i in active if dsqs[i]}
    grasps, shapes = [], []
    for i in active:
        others = [j for j in active if j != i]
        obstacles = np.concatenate([surfaces[j] for j in others]) if others else np.zeros((0, 3))
        if dsqs[i]:
            base: PlannerGeometry = UnionGeometry(dsqs[i])
            shapes.append(known_shape(dsqs[i], surfaces[i], table_point, normal))
        else:
            base = HullGeometry(surfaces[i], table_point, normal)
            shapes.append(surfaces[i])
        geometry = ObstacleGeometry(base, surfaces[i], obstacles, hand, [colliders[j] for j in others if j in colliders])
        grasps.append(plan(geometry, table_point, normal, rng_for(seed, "clutter-grasps", i), settings, hand))
    estimates = [dsqs[i] for i in active]
    return RoundPlan(_ranked(grasps, active, shapes), estimates, active, view.points[view.point_owner >= 0], 0.0,
                     time.perf_counter() - began)


def method_planner(method: str, recogniser: Callable[[], Any] | None = None, samples: int = 300,
                   ranking: str | None = None) -> Planner:
    """The :data:`Planner` of ``method`` (one of :data:`CLUTTER_METHODS`), ranking its grasps
    by ``ranking`` (:data:`dsq.grasp.planner.RANKINGS`; None: the library's default);
    ``recogniser`` returns the loaded :class:`dsq.estimate.recognition.Recogniser` (called only
    by ``dsqnet_vis``, so it may load it on first use)."""
    if method == "dsqnet_vis":
        if recogniser is None:
            raise ValueError("dsqnet_vis needs a recogniser")
        load = recogniser
        return lambda scene, view, seed: plan_dsqnet(view, load(), seed, samples, ranking)
    if method in ("hull", "obb"):
        return lambda scene, view, seed: plan_points(view, method, seed, samples, ranking)
    if method == "gt":
        return lambda scene, view, seed: plan_truth(scene, view, seed, samples, ranking)
    raise ValueError(f"unknown clear-the-table method {method!r}; expected one of {', '.join(CLUTTER_METHODS)}")
