"""Grasps on one object of a scene that keep the Panda hand clear of everything else.

:class:`SceneGeometry` is the DSQ planner's geometry (:class:`dsq.grasp.selection.UnionGeometry`)
with the rest of the scene added to its two collision tests:

- cheap test (every chunk of the planner's first pass): the object's own surface samples in
  the links' inscribed boxes, then the scene's other observed points inside the links' convex
  hulls (:func:`dsq.grasp.hand_points.points_in_hand`, exact for points, on cells built once;
  only points within the hand's reach of the object are kept);
- exact test (the candidates that passed): fcl against the object's parts, then against the
  other objects' estimated DSQs (:class:`dsq.grasp.hand.ObjectCollider`, one per object), which
  stand in for what of them the camera did not see.

The table is the planner's own test. All frames are the scene's output frame.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dsq.grasp.hand import ObjectCollider, PandaHand
from dsq.grasp.hand_points import PointCells, points_in_hand, within_reach
from dsq.grasp.selection import UnionGeometry
from dsq.shape.primitive import DSQ

__all__ = ["SceneGeometry"]


class SceneGeometry(UnionGeometry):
    """The union of ``dsqs`` (one object) among ``obstacle_points`` (m, 3), the scene's other
    observed points, and ``obstacles``, colliders of the other objects' estimates (module
    docstring), for ``hand`` (the one the planner is given); ``mesh_resolution`` and
    ``observed`` (the object's own points) as for :func:`dsq.grasp.selection.plan_grasps`."""

    def __init__(self, dsqs: Sequence[DSQ], obstacle_points: np.ndarray, hand: PandaHand,
                 obstacles: Sequence[ObjectCollider] = (), mesh_resolution: int = 4,
                 observed: np.ndarray | None = None) -> None:
        super().__init__(dsqs, mesh_resolution, observed)
        # Only the points within the hand's reach of the object's box can touch the hand.
        vertices = np.concatenate([np.asarray(m.vertices) for m in self.meshes])
        self.obstacle_points = within_reach(obstacle_points, vertices, hand)
        self._cells = PointCells.of(self.obstacle_points)
        self.obstacles = list(obstacles)

    def cheap_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray,
                         points: np.ndarray) -> np.ndarray:
        """(c,) bool: the object's own samples in an inscribed box, or another point of the
        scene inside a link."""
        hit = super().cheap_collisions(hand, poses, openings, points)
        free = ~hit
        hit[free] = points_in_hand(hand, poses[free], openings[free], self._cells)
        return hit

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(c,) bool: fcl against the object, then against each other object's estimate."""
        hit = super().exact_collisions(hand, poses, openings)
        for collider in self.obstacles:
            free = np.flatnonzero(~hit)
            if free.size == 0:
                break
            hit[free] = collider.collisions(poses[free], openings[free])
        return hit
