"""Grasps on one object of a scene that keep the Panda hand clear of everything else.

:class:`SceneGeometry` is the DSQ planner's geometry (:class:`dsq.grasp.selection.UnionGeometry`)
with the rest of the scene added to its two collision tests:

- cheap test (every chunk of the planner's first pass): the object's own surface samples in
  the links' inscribed boxes, then the scene's other observed points inside the links' convex
  hulls (:func:`points_in_hand`, exact for points; only points within the hand's reach of the
  object are kept);
- exact test (the candidates that passed): fcl against the object's parts, then against the
  other objects' estimated DSQs (:class:`dsq.grasp.hand.ObjectCollider`, one per object), which
  stand in for what of them the camera did not see.

The table is the planner's own test. All frames are the scene's output frame.
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

from dsq.grasp.hand import ObjectCollider, PandaHand
from dsq.grasp.selection import UnionGeometry
from dsq.shape.primitive import DSQ

__all__ = ["SceneGeometry", "hand_reach", "points_in_hand"]


@functools.cache
def _hull_planes(hand: PandaHand) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], ...]:
    """Per link (palm, left, right), in the link's frame: face normals (f, 3) and offsets (f,)
    of its convex hull (inside: normals · p <= offsets), its bounding box and its inscribed
    box (2, 3 each), and the radius of the sphere about the bounding box's centre that holds it."""
    out = []
    for mesh, inner in zip(hand.links, (hand.palm_box, hand.finger_box, hand.finger_box)):
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        normals = np.asarray(mesh.face_normals, dtype=np.float64)
        offsets = np.einsum("fi,fi->f", normals, vertices[np.asarray(mesh.faces)[:, 0]])
        bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)])
        radius = float(np.linalg.norm(vertices - bounds.mean(axis=0), axis=1).max())
        out.append((normals, offsets, bounds, np.asarray(inner, dtype=np.float64), radius))
    return tuple(out)


@functools.cache
def hand_reach(hand: PandaHand) -> float:
    """How far (m) from the gripper origin any point of the hand can be, fingers fully open."""
    vertices = hand.link_vertices(np.eye(4)[None], np.array([hand.max_opening]))
    return float(max(np.linalg.norm(v[0], axis=1).max() for v in vertices))


def points_in_hand(hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray,
                   tree: cKDTree | None = None) -> np.ndarray:
    """(g,) bool: some of ``points`` (m, 3) lies inside the palm's or an open finger's convex
    hull, for gripper poses (g, 4, 4) and openings (g,). Exact for points. Broad phase: the
    points within each link's bounding sphere, from ``tree`` (a ``cKDTree`` of ``points``,
    built here when None), then the link's bounding box; the hull's planes test what is left."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    hit = np.zeros(len(poses), dtype=bool)
    if len(points) == 0 or len(poses) == 0:
        return hit
    tree = cKDTree(points) if tree is None else tree
    transforms = hand.link_transforms(poses, openings)  # (g, 3, 4, 4)
    for link in (1, 2, 0):  # the fingers first: they touch neighbours most, and have the fewest points near
        normals, offsets, bounds, inner, radius = _hull_planes(hand)[link]
        rot, trans = transforms[:, link, :3, :3], transforms[:, link, :3, 3]
        free = np.flatnonzero(~hit)
        near = tree.query_ball_point(rot[free] @ bounds.mean(axis=0) + trans[free], radius)  # a list per candidate
        # One vectorised test per candidate and link (a few hundred per planner chunk): the
        # palm's sphere holds thousands of points, and one batched product over every
        # candidate-point pair would gather a rotation per pair.
        for i, indices in zip(free, near):
            if indices:
                hit[i] = _inside((points[indices] - trans[i]) @ rot[i], normals, offsets, bounds, inner)
    return hit


def _inside(local: np.ndarray, normals: np.ndarray, offsets: np.ndarray, bounds: np.ndarray,
            inner: np.ndarray) -> bool:
    """Whether a point of ``local`` (n, 3), link frame, is inside the link's hull: a point in
    its inscribed box ``inner`` (2, 3) is; the planes test only those in the bounding box
    ``bounds`` (2, 3) but not in the inscribed one."""
    boxed = np.all((local >= bounds[0]) & (local <= bounds[1]), axis=1)
    if not boxed.any():
        return False
    local = local[boxed]
    surely = np.all((local >= inner[0]) & (local <= inner[1]), axis=1)
    if surely.any():
        return True
    return bool(np.any(np.all(local @ normals.T <= offsets, axis=1)))


class SceneGeometry(UnionGeometry):
    """The union of ``dsqs`` (one object) among ``obstacle_points`` (m, 3), the scene's other
    observed points, and ``obstacles``, colliders of the other objects' estimates (module
    docstring), for ``hand`` (the one the planner is given); ``mesh_resolution`` as for
    :func:`dsq.grasp.selection.plan_grasps`."""

    def __init__(self, dsqs: Sequence[DSQ], obstacle_points: np.ndarray, hand: PandaHand,
                 obstacles: Sequence[ObjectCollider] = (), mesh_resolution: int = 4) -> None:
        super().__init__(dsqs, mesh_resolution)
        # Only the points within the hand's reach of the object's box can touch the hand.
        vertices = np.concatenate([np.asarray(m.vertices) for m in self.meshes])
        reach = hand_reach(hand)
        lo, hi = vertices.min(axis=0) - reach, vertices.max(axis=0) + reach
        points = np.asarray(obstacle_points, dtype=np.float64).reshape(-1, 3)
        self.obstacle_points = points[np.all((points >= lo) & (points <= hi), axis=1)]
        self._tree = cKDTree(self.obstacle_points)
        self.obstacles = list(obstacles)

    def cheap_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray,
                         points: np.ndarray) -> np.ndarray:
        """(c,) bool: the object's own samples in an inscribed box, or another point of the
        scene inside a link."""
        hit = super().cheap_collisions(hand, poses, openings, points)
        free = ~hit
        hit[free] = points_in_hand(hand, poses[free], openings[free], self.obstacle_points, self._tree)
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
