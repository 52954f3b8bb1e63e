"""Antipodal grasp candidates on a union of DSQs (thesis §3.2.1).

Sample the union's outer surface area-uniformly (optionally with a floor of samples per part,
:func:`part_counts`, so that small parts get some), with analytic outward normals; from each
sample p (normal n) follow the line p − t n into the object to where it finally leaves the
union, q (normal n_q, :func:`~dsq.grasp.intersect.farthest_intersection`). The pair is
antipodal when the normals are within ``max_angle`` of anti-parallel (n · n_q <= −cos) and
the width |q − p| fits the hand. Each pair gives ``rotations`` gripper poses spun about the
closing axis (DESIGN.md §6 frame, :mod:`dsq.grasp.frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dsq.grasp.frames import gripper_poses
from dsq.grasp.intersect import farthest_intersection
from dsq.shape.implicit import log_implicit_posed
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh, sample_surface

#: Friction-cone half-angle of the antipodal test (thesis: 15°).
MAX_ANGLE = math.radians(15.0)
#: Widths the Panda hand can grasp (m): at most its 0.08 m stroke minus a clearance.
MIN_WIDTH, MAX_WIDTH = 0.005, 0.075
#: Spins about the closing axis per pair: 12 × 30°.
ROTATIONS = 12
#: A sample counts as inside another part only below this log F (so shared boundaries stay).
_INSIDE_LOG_F = -1e-6


@dataclass(frozen=True)
class AntipodalPairs:
    """k contact pairs: ``first`` (k, 3) the sampled contact p, ``second`` (k, 3) the opposite
    contact q, their unit outward normals ``first_normals``/``second_normals`` (k, 3),
    ``widths`` (k,) = |q − p| and ``quality`` (k,) in [cos max_angle, 1]."""

    first: np.ndarray
    second: np.ndarray
    first_normals: np.ndarray
    second_normals: np.ndarray
    widths: np.ndarray
    quality: np.ndarray

    def __len__(self) -> int:
        return len(self.widths)


@dataclass(frozen=True)
class GraspCandidates:
    """g gripper candidates: ``poses`` (g, 4, 4) in the DSQs' frame (§6 gripper frame),
    ``widths`` (g,) contact distance (m), ``quality`` (g,) antipodal quality, ``contacts``
    (g, 2, 3) the two contact points (p, q) and ``pair`` (g,) the index of their pair."""

    poses: np.ndarray
    widths: np.ndarray
    quality: np.ndarray
    contacts: np.ndarray
    pair: np.ndarray

    def __len__(self) -> int:
        return len(self.widths)

    @classmethod
    def empty(cls) -> "GraspCandidates":
        """No candidates: poses (0, 4, 4), widths and quality (0,), contacts (0, 2, 3), pair (0,)."""
        nothing = np.zeros(0)
        return cls(np.zeros((0, 4, 4)), nothing, nothing, np.zeros((0, 2, 3)), nothing.astype(np.int64))

    def subset(self, index: np.ndarray) -> "GraspCandidates":
        """The candidates selected by an integer or boolean ``index``."""
        return GraspCandidates(
            self.poses[index], self.widths[index], self.quality[index], self.contacts[index], self.pair[index]
        )


def part_areas(dsqs: Sequence[DSQ], resolution: int = 4) -> np.ndarray:
    """Approximate surface areas (P,) m² of the parts, from coarse meshes (a few % low:
    chords cut corners), used only to share samples between parts in proportion."""
    return np.array([dsq_mesh(d, resolution).area for d in dsqs])


def part_counts(areas: np.ndarray, count: int, rng: np.random.Generator, floor: float = 0.0) -> np.ndarray:
    """How many of ``count`` samples each of P parts of ``areas`` (P,) gets: first
    m = ⌊``floor`` · count / P⌋ each (none for a single part), then the other count − P · m in
    one multinomial draw from ``rng`` in proportion to area. Sums to ``count``; every part gets
    at least m; ``floor`` 0 is the plain area-proportional draw (the same draw from ``rng``)."""
    areas = np.asarray(areas, dtype=np.float64)
    if not 0.0 <= floor <= 1.0:
        raise ValueError(f"part_counts: floor must be in [0, 1], got {floor}")
    least = int(floor * count // len(areas)) if len(areas) > 1 else 0
    return least + rng.multinomial(count - least * len(areas), areas / areas.sum())


def union_surface_samples(
    dsqs: Sequence[DSQ],
    count: int,
    rng: np.random.Generator,
    resolution: int = 12,
    areas: np.ndarray | None = None,
    floor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform samples of the union's outer surface.

    Draws ``count`` points over all parts, shared by :func:`part_counts` (in proportion to
    their ``areas`` (P,), default :func:`part_areas`, after ``floor`` · count / P each) with
    :func:`~dsq.shape.surface.sample_surface`, then drops those strictly inside another part.
    Returns ``points`` (n, 3), unit outward ``normals`` (n, 3) and ``part`` (n,) index,
    n <= count.
    """
    areas = part_areas(dsqs) if areas is None else np.asarray(areas, dtype=np.float64)
    counts = part_counts(areas, count, rng, floor)
    samples = [sample_surface(d, int(c), rng, resolution) for d, c in zip(dsqs, counts)]
    points = np.concatenate([s[0] for s in samples])
    normals = np.concatenate([s[1] for s in samples])
    part = np.repeat(np.arange(len(dsqs)), counts)
    if len(dsqs) > 1:
        params = np.stack([d.params for d in dsqs])
        poses = np.stack([d.pose for d in dsqs])
        # (P, n): every sample against every part in one batched call.
        log_f = log_implicit_posed(np.broadcast_to(points, (len(dsqs), *points.shape)), params, poses)
        log_f[part, np.arange(len(points))] = np.inf  # a part never hides its own samples
        keep = (log_f >= _INSIDE_LOG_F).all(axis=0)
        points, normals, part = points[keep], normals[keep], part[keep]
    return points, normals, part


def antipodal_pairs(
    dsqs: Sequence[DSQ],
    points: np.ndarray,
    normals: np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> AntipodalPairs:
    """Antipodal pairs from surface samples ``points`` (n, 3) with outward ``normals`` (n, 3).

    The opposite contact q is where p − t n leaves the union; the pair is kept when
    n · n_q <= −cos(max_angle) and min_width <= |q − p| <= max_width. ``quality`` is the
    smaller of the two contacts' cosines between the normal and the contact line (1 is
    perfectly antipodal; friction coefficient needed: tan(arccos quality)).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    hit = farthest_intersection(points, -normals, dsqs)
    return pairs_from_exits(points, normals, hit.points, hit.normals, hit.valid, max_angle, min_width, max_width)


def pairs_from_exits(
    points: np.ndarray,
    normals: np.ndarray,
    exits: np.ndarray,
    exit_normals: np.ndarray,
    valid: np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> AntipodalPairs:
    """The antipodal test of :func:`antipodal_pairs` on given opposite contacts: samples
    ``points`` (n, 3) with outward ``normals`` (n, 3), where their inward lines leave the
    solid, ``exits`` (n, 3) with outward ``exit_normals`` (n, 3), and ``valid`` (n,) bool
    (rows with an exit). Any solid's exit search can feed it (DSQ unions, convex polytopes)."""
    v = np.flatnonzero(valid)
    p, n, q, n_q = points[v], normals[v], exits[v], exit_normals[v]
    offset = q - p
    width = np.linalg.norm(offset, axis=1)
    closing = offset / np.maximum(width, 1e-12)[:, None]
    cos_p = -np.einsum("ki,ki->k", n, closing)
    cos_q = np.einsum("ki,ki->k", n_q, closing)
    keep = (
        (np.einsum("ki,ki->k", n, n_q) <= -math.cos(max_angle))
        & (width >= min_width)
        & (width <= max_width)
    )
    return AntipodalPairs(
        p[keep], q[keep], n[keep], n_q[keep], width[keep], np.minimum(cos_p, cos_q)[keep]
    )


def pair_grasps(pairs: AntipodalPairs, rotations: int = ROTATIONS) -> GraspCandidates:
    """``rotations`` gripper poses per pair, spun about the closing axis in steps of
    2π / rotations: g = k · rotations candidates, pair-major."""
    k = len(pairs)
    closing = (pairs.second - pairs.first) / np.maximum(pairs.widths, 1e-12)[:, None]
    angles = np.arange(rotations) * (2.0 * math.pi / rotations)
    poses = gripper_poses(0.5 * (pairs.first + pairs.second), closing, angles).reshape(-1, 4, 4)
    contacts = np.repeat(np.stack([pairs.first, pairs.second], axis=1), rotations, axis=0)
    return GraspCandidates(
        poses,
        np.repeat(pairs.widths, rotations),
        np.repeat(pairs.quality, rotations),
        contacts,
        np.repeat(np.arange(k), rotations),
    )


def grasp_candidates(
    dsqs: Sequence[DSQ],
    rng: np.random.Generator,
    samples: int = 400,
    rotations: int = ROTATIONS,
    max_angle: float = MAX_ANGLE,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
    resolution: int = 12,
) -> GraspCandidates:
    """Sampling → antipodal pairs → gripper poses on the union of ``dsqs`` (thesis §3.2.1).

    ``samples`` surface points are drawn (fewer survive on the outer surface); returns up to
    ``samples · rotations`` candidates.
    """
    if len(dsqs) == 0:
        raise ValueError("grasp_candidates needs at least one DSQ")
    points, normals, _ = union_surface_samples(dsqs, samples, rng, resolution)
    pairs = antipodal_pairs(dsqs, points, normals, max_angle, min_width, max_width)
    return pair_grasps(pairs, rotations)
