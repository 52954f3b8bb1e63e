"""The DSQ planner: antipodal grasps on a union of DSQs (thesis §3.2).

:class:`UnionGeometry` is the union's part of the planner skeleton
(:func:`dsq.grasp.planner.plan`): area-weighted samples of the union's outer surface with
analytic normals, antipodal pairs along the normals to the union's farthest exit
(:mod:`dsq.grasp.antipodal`; a floor of samples per part with ``part_floor``); its solid for
the weight-aware rankings from the parts' meshes less their overlaps (:mod:`dsq.grasp.mass`);
as cheap test the sound pre-filter (surface samples inside boxes
inscribed in the links, :func:`dsq.grasp.hand.certain_collisions`), as exact test fcl on the
parts' meshes (:class:`dsq.grasp.hand.ObjectCollider`), after, where the caller gives the
points the estimate was made from, those points inside a link
(:func:`dsq.grasp.hand_points.points_in_hand`, deeper than ``point_tolerance``): what the
camera saw is certainly there, so the hand may not pass through it where the estimate falls
short of it. :func:`plan_grasps` builds it and
runs the skeleton. The score, ranking and :class:`Grasp` live in :mod:`dsq.grasp.planner`
and are re-exported here.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dsq.grasp.antipodal import antipodal_pairs, pair_grasps, union_surface_samples
from dsq.grasp.hand import ObjectCollider, PandaHand, certain_collisions
from dsq.grasp.hand_points import POINT_TOLERANCE, PointCells, points_in_hand
from dsq.grasp.mass import MassProperties, union_properties
from dsq.grasp.planner import (
    TIE_WEIGHT,
    Grasp,
    PlannerGeometry,
    PlannerSettings,
    Proposal,
    first_passing,
    grasp_scores,
    grasps_from,
    plan,
    rank,
    unit,
)
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh

__all__ = [
    "TIE_WEIGHT",
    "Grasp",
    "UnionGeometry",
    "first_passing",
    "grasp_scores",
    "grasps_from",
    "plan_grasps",
    "rank",
    "unit",
]


class UnionGeometry(PlannerGeometry):
    """A union of ``dsqs`` (at least one), meshed at ``mesh_resolution`` (``dsq_mesh``) once:
    the meshes share the samples between the parts (by area) and are the exact test's.
    ``observed`` (m, 3): the points the estimate was made from, kept out of the hand deeper
    than ``point_tolerance`` (m) by the exact test (None: not tested)."""

    def __init__(self, dsqs: Sequence[DSQ], mesh_resolution: int = 4, observed: np.ndarray | None = None,
                 point_tolerance: float = POINT_TOLERANCE) -> None:
        if len(dsqs) == 0:
            raise ValueError("plan_grasps needs at least one DSQ")
        self.dsqs = list(dsqs)
        self.meshes = [dsq_mesh(d, mesh_resolution) for d in self.dsqs]
        self._mass: MassProperties | None = None
        self.observed = None if observed is None else PointCells.of(np.asarray(observed, dtype=np.float64))
        self.point_tolerance = point_tolerance

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        """``settings.samples`` outer-surface samples (n, 3), n <= samples, their pairs to the
        farthest exit and ``rotations`` poses each; the samples feed the cheap test."""
        areas = np.array([m.area for m in self.meshes])
        points, normals, _ = union_surface_samples(self.dsqs, settings.samples, rng, areas=areas,
                                                   floor=settings.sample_floor)
        pairs = antipodal_pairs(
            self.dsqs, points, normals, settings.max_angle, settings.min_width, settings.max_width
        )
        return Proposal(pair_grasps(pairs, settings.rotations), points)

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        """The union's solid from the parts' meshes less their overlaps
        (:func:`dsq.grasp.mass.union_properties`); the table is not needed."""
        if self._mass is None:
            self._mass = union_properties(self.dsqs, self.meshes)
        return self._mass

    def cheap_collisions(
        self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """(c,) bool: a surface sample of ``points`` (n, 3) inside a link's inscribed box (sound)."""
        return certain_collisions(hand, poses, openings, points)

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(c,) bool: an observed point deeper than ``point_tolerance`` inside a link (when
        there are observed points; in the exact stage, which sees a few dozen candidates rather
        than the first pass's hundreds), then fcl's hand/union test on the parts' meshes plus
        containment."""
        hit = np.zeros(len(poses), dtype=bool)
        if self.observed is not None and len(self.observed):
            hit = points_in_hand(hand, poses, openings, self.observed, self.point_tolerance)
        free = ~hit
        if free.any():
            collider = self.cached_collider(hand, lambda: ObjectCollider(self.dsqs, hand, meshes=self.meshes))
            hit[free] = collider.collisions(poses[free], openings[free])
        return hit


def plan_grasps(
    dsqs: Sequence[DSQ],
    table_point: np.ndarray,
    table_normal: np.ndarray,
    rng: np.random.Generator,
    settings: PlannerSettings | None = None,
    hand: PandaHand | None = None,
    mesh_resolution: int = 4,
    observed: np.ndarray | None = None,
) -> list[Grasp]:
    """Collision-free antipodal grasps on the union of ``dsqs``, best first.

    ``table_point`` (3,) and ``table_normal`` (3,) (pointing up) give the support plane;
    ``rng`` seeds the surface samples; ``settings`` (default :class:`PlannerSettings`):
    ``samples`` surface points seed the pairs (each gives ``rotations`` poses); by score, the
    best ``max_checked`` candidates that clear the table and the inscribed-box pre-filter go
    through the exact (costlier) object collision test; at most ``max_grasps`` are returned
    (all that pass when None). Fingers are opened to width + ``clearance`` (at most 0.08 m),
    so the check leaves ``clearance / 2`` between each pad and its contact.
    ``mesh_resolution``: the collision meshes' ``dsq_mesh`` resolution. ``observed`` (m, 3):
    the points the estimate was made from, which the hand may not contain deeper than
    :data:`~dsq.grasp.hand_points.POINT_TOLERANCE` (None: not tested). Empty list when
    nothing fits the hand.
    """
    geometry = UnionGeometry(dsqs, mesh_resolution, observed)
    return plan(geometry, table_point, table_normal, rng, settings, hand)
