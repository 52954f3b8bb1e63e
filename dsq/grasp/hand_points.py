"""Which gripper poses put one of a set of points inside the Panda hand: the point test of
every planner that meets observed points (the raw baseline's own cloud, a scene's other
objects, a cleared table's neighbours).

A point is inside a link when it is inside the link's convex hull shrunk by ``tolerance``:
every face plane n·p <= offset − tolerance (unit n), the closed hull. The test is exact for
points; what makes it fast is that it runs on cells first.

:class:`PointCells` buckets the points in cubes of side ``cell`` (:data:`CELL`), each with the ball
about its centre that holds its points. Per link and candidate pose, every cell centre goes
into the link frame in one GEMM; the largest plane value s of a centre decides its whole
cell when |s| exceeds the ball's radius (the planes' normals are unit, so no point of the
ball is on the other side): all its points are inside (s <= −radius: the pose is hit) or all
outside (s > radius: skipped). Only the cells that straddle the hull's boundary have their
points tested one by one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from dsq.grasp.hand import PandaHand, link_planes

__all__ = ["CELL", "POINT_TOLERANCE", "PointCells", "hand_reach", "points_in_hand", "within_reach"]

#: Side (m) of the cells the points are bucketed in. Any side gives the same answers; this
#: one, half a finger's width, was the fastest of 3–20 mm on the scene benchmark's frames
#: (tens of points per cell of a seen surface, and most cells decided whole).
CELL = 0.010
#: An observed point counts as a hand collision only when it lies deeper than this (m)
#: inside a link: about the axial noise of the default camera (1.2–1.7 mm at 0.6–0.9 m),
#: so that the noise of the very face being grasped does not reject every grasp.
POINT_TOLERANCE = 0.002
#: Candidates × cells (and candidates × boundary points) per chunk of the vectorised test.
_CHUNK_ELEMENTS = 1_000_000
#: Added to every cell's radius, so that rounding in the centre's plane values cannot decide a
#: cell that a point-by-point test would decide the other way.
_ROUNDING = 1e-9


@dataclass(frozen=True, eq=False)  # eq=False: arrays inside
class PointCells:
    """Points (m, 3) bucketed in cubes: ``points`` sorted by cell; per cell (c of them) its
    ``centres`` (c, 3), ``radii`` (c,) (the ball about the centre that holds its points, plus
    :data:`_ROUNDING`), ``starts`` (c,) and ``counts`` (c,), its run in ``points``."""

    points: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    starts: np.ndarray
    counts: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, cell: float = CELL) -> PointCells:
        """The cells of side ``cell`` (m) of ``points`` (m, 3), finite."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return cls(points, np.zeros((0, 3)), np.zeros(0), empty, empty)
        keys = np.floor(points / cell).astype(np.int64)
        low = keys.min(axis=0)
        shape = tuple(int(n) for n in keys.max(axis=0) - low + 1)
        flat = np.ravel_multi_index(tuple((keys - low).T), shape)  # one integer per cell: a 1-D unique
        unique, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        centres = (np.stack(np.unravel_index(unique, shape), axis=1) + low + 0.5) * cell
        radii = np.zeros(len(unique))
        np.maximum.at(radii, inverse, np.linalg.norm(points - centres[inverse], axis=1))
        order = np.argsort(inverse, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return cls(points[order], centres, radii + _ROUNDING, starts, counts)

    def __len__(self) -> int:
        return len(self.points)


@functools.cache
def hand_reach(hand: PandaHand) -> float:
    """How far (m) from the gripper origin any point of the hand can be, fingers fully open."""
    vertices = hand.link_vertices(np.eye(4)[None], np.array([hand.max_opening]))
    return float(max(np.linalg.norm(v[0], axis=1).max() for v in vertices))


def within_reach(points: np.ndarray, around: np.ndarray, hand: PandaHand) -> np.ndarray:
    """The rows of ``points`` (m, 3) inside the box of ``around`` (k, 3) grown by
    :func:`hand_reach`: the only ones the hand can touch while it grasps what ``around`` spans."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    around = np.asarray(around, dtype=np.float64).reshape(-1, 3)
    reach = hand_reach(hand)
    lo, hi = around.min(axis=0) - reach, around.max(axis=0) + reach
    return points[np.all((points >= lo) & (points <= hi), axis=1)]


def _ragged_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The concatenated ranges starts[i] .. starts[i] + counts[i] − 1 (sum(counts),)."""
    total = int(counts.sum())
    ends = np.cumsum(counts)
    return np.arange(total) + np.repeat(starts - (ends - counts), counts)


def points_in_hand(hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray | PointCells,
                   tolerance: float = 0.0) -> np.ndarray:
    """(g,) bool: some of ``points`` (m, 3), or their :class:`PointCells` (built once by a
    caller that tests the same points often), lies more than ``tolerance`` (m) inside the
    palm's or an open finger's convex hull, for gripper poses (g, 4, 4) and openings (g,)
    (module docstring)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    openings = np.asarray(openings, dtype=np.float64).reshape(-1)
    cells = points if isinstance(points, PointCells) else PointCells.of(points)
    hit = np.zeros(len(poses), dtype=bool)
    if len(cells) == 0 or len(poses) == 0:
        return hit
    centres_t = np.ascontiguousarray(cells.centres.T)  # (3, c)
    chunk = max(1, _CHUNK_ELEMENTS // len(cells.centres))
    for start in range(0, len(poses), chunk):
        transforms = hand.link_transforms(poses[start:start + chunk], openings[start:start + chunk])
        done = hit[start:start + len(transforms)]  # a view: filled in place
        for link in (1, 2, 0):  # the fingers hit most often; skip candidates already hit
            todo = np.flatnonzero(~done)
            if todo.size == 0:
                break
            normals, offsets = link_planes(hand)[link]
            offsets = offsets - tolerance
            bounds = hand.links[link].bounds
            rot_t = transforms[todo, link, :3, :3].transpose(0, 2, 1)  # (g, 3, 3) world → link
            shift = rot_t @ transforms[todo, link, :3, 3, None]  # (g, 3, 1)
            local = (rot_t.reshape(-1, 3) @ centres_t).reshape(len(todo), 3, -1) - shift  # (g, 3, c)
            near = np.ones(local.shape[::2], dtype=bool)
            for axis in range(3):  # the cell's ball meets the link's bounding box
                near &= (local[:, axis] >= bounds[0, axis] - cells.radii) & (local[:, axis] <= bounds[1, axis] + cells.radii)
            candidate, cell = np.nonzero(near)
            if candidate.size == 0:
                continue
            worst = (local[candidate, :, cell] @ normals.T - offsets).max(axis=1)  # (p,)
            radius = cells.radii[cell]
            done[todo[candidate[worst <= -radius]]] = True
            straddle = (worst <= radius) & ~done[todo[candidate]]  # the rest: every point outside
            candidate, cell = candidate[straddle], cell[straddle]
            if candidate.size == 0:
                continue
            counts = cells.counts[cell]
            pair = np.repeat(np.arange(len(cell)), counts)
            index = _ragged_ranges(cells.starts[cell], counts)
            for begin in range(0, len(index), _CHUNK_ELEMENTS):  # boundary points, one chunk at a time
                rows = candidate[pair[begin:begin + _CHUNK_ELEMENTS]]
                at = np.einsum("pij,pj->pi", rot_t[rows], cells.points[index[begin:begin + _CHUNK_ELEMENTS]]) - shift[rows, :, 0]
                inside = np.all(at @ normals.T <= offsets, axis=1)
                done[todo[rows[inside]]] = True
    return hit
