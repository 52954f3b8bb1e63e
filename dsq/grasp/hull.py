"""The ``hull`` baseline: the DSQ planner's antipodal pipeline run on the convex hull of the view.

Shape completion by the simplest geometric prior: the object is the convex hull of its
observed points **extruded to the support plane**. A single view never sees the object's
underside, and the object rests on the table, so every observed point p is joined by its
projection onto the table plane, p − ((p − t) · n) n; the hull of both closes the shape
downward (a prism-like "shadow" under what is seen) instead of cutting it off at the lowest
visible points. This is an explicit, documented completion choice (the standard "extrude to
the support plane" one), the only one made: no symmetry, no unseen-side guess. Observed
points that noise puts below the table are first lifted onto it, so the hull never pokes
through the support. Only the vertices of the 2-D hull of the projections are added (the
other projections are inside the hull anyway), so qhull gets n + h points, h that outline's
vertex count (tens).

On that convex polytope {x : N x <= b} (outward unit face normals N (f, 3), offsets b (f,))
the DSQ planner's steps run unchanged in substance (the skeleton :func:`dsq.grasp.planner.plan`,
with :class:`HullGeometry` supplying steps 1, 2 and the two collision tests):

1. area-weighted surface samples with their face normals (seeded by ``rng``);
2. antipodal pairs: the line p − t n leaves a convex polytope once, at the closed-form exit
   t* = min over the faces with N_i · d > 0 of (b_i − N_i · p) / (N_i · d) (one dense
   samples × faces array); same test as :func:`dsq.grasp.antipodal.antipodal_pairs`
   (normals within ``max_angle`` of anti-parallel, width in the hand's range, quality the
   smaller cosine to the contact line);
3. ``rotations`` poses per pair (:func:`dsq.grasp.antipodal.pair_grasps`), fingers opened
   to width + clearance (:func:`dsq.grasp.hand.grasp_openings`), the score
   (:func:`dsq.grasp.planner.grasp_scores`: top-down first, ties by quality);
4. walking the candidates by score: the exact table test
   (:func:`dsq.grasp.hand.table_collisions`) and the sound inscribed-box pre-filter on the
   surface samples (:func:`dsq.grasp.hand.certain_collisions`) until ``max_checked`` pass,
   then the exact hand/hull test (:class:`ConvexCollider`: fcl triangle BVHs plus the two
   containment tests that a convex pair needs).

For the weight-aware rankings (:mod:`dsq.grasp.planner`) the hull is also the estimated solid:
its volume and centre of mass at uniform density (:func:`dsq.grasp.mass.convex_properties`).

Only what is specific to a convex polytope is written here: the hull, its samples, the
closed-form exit search (fed to :func:`dsq.grasp.antipodal.pairs_from_exits`, the test of
:func:`~dsq.grasp.antipodal.antipodal_pairs`) and the containment half of the hand test
(:class:`ConvexCollider`, on :class:`dsq.grasp.hand.MeshCollider`'s broad and narrow
phases). The box baseline (:mod:`dsq.grasp.obb`) shares :class:`ConvexCollider`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from dsq.grasp.antipodal import MAX_ANGLE, MAX_WIDTH, MIN_WIDTH, AntipodalPairs, pair_grasps, pairs_from_exits
from dsq.grasp.frames import perpendicular
from dsq.grasp.hand import MeshCollider, PandaHand, certain_collisions
from dsq.grasp.mass import MassProperties, convex_properties
from dsq.grasp.planner import Grasp, PlannerGeometry, PlannerSettings, Proposal, plan, unit

#: Denominators N_i · d below this count as parallel to the face (no exit through it).
_PARALLEL = 1e-12


@dataclass(frozen=True)
class Polytope:
    """A convex polytope as a closed triangle mesh and its half-spaces.

    ``vertices`` (v, 3), ``faces`` (f, 3) int indices into them (winding arbitrary),
    ``normals`` (f, 3) unit outward normals of the faces, ``offsets`` (f,): the solid is
    {x : normals @ x <= offsets}. Coplanar triangles repeat their plane (harmless).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @property
    def triangles(self) -> np.ndarray:
        """(f, 3, 3) corner coordinates of every face."""
        return self.vertices[self.faces]

    @property
    def areas(self) -> np.ndarray:
        """(f,) face areas (m²)."""
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    def contains(self, points: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
        """(..., ) bool: ``points`` (..., 3) inside or on the solid, up to ``tolerance`` m."""
        return np.all(np.asarray(points) @ self.normals.T <= self.offsets + tolerance, axis=-1)


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(3, 3) rows e1, e2, n: a right-handed orthonormal frame whose third row is the unit
    ``normal`` (3,) and whose first two rows span the plane."""
    n = unit(normal)
    e1 = perpendicular(n[None])[0]
    return np.stack([e1, np.cross(n, e1), n])


def support_hull(points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray) -> Polytope | None:
    """The convex hull of ``points`` (n, 3) extruded to the table plane (module docstring).

    Points below the plane (``table_point`` (3,), unit-izable ``table_normal`` (3,) pointing
    up) are lifted onto it; their projections onto the plane close the hull downward. None
    when the result has no volume (fewer than 4 points, all of them on the table, or all on
    one vertical plane).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normal = unit(table_normal)
    point = np.asarray(table_point, dtype=np.float64).reshape(3)
    heights = (points - point) @ normal
    lifted = points - np.minimum(heights, 0.0)[:, None] * normal
    footprint = lifted - np.maximum(heights, 0.0)[:, None] * normal  # on the plane
    if len(points) < 3 or float(np.max(heights, initial=0.0)) <= 0.0:
        return None
    basis = plane_basis(normal)
    try:
        outline = ConvexHull(footprint @ basis[:2].T).vertices  # 2-D hull of the projections
        hull = ConvexHull(np.concatenate([lifted, footprint[outline]]))
    except (QhullError, ValueError):
        return None  # flat: collinear footprint or no volume
    if hull.volume <= 0.0:
        return None
    used = np.unique(hull.simplices)
    remap = np.zeros(len(hull.points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    normals = np.asarray(hull.equations[:, :3], dtype=np.float64)
    return Polytope(
        np.ascontiguousarray(hull.points[used]),
        remap[hull.simplices],
        normals,
        -np.asarray(hull.equations[:, 3], dtype=np.float64),
    )


def sample_polytope(
    polytope: Polytope, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` area-uniform surface samples: points (count, 3) and their faces' unit outward
    normals (count, 3). Faces drawn in proportion to area, then uniform barycentric points."""
    areas = polytope.areas
    face = rng.choice(len(areas), size=count, p=areas / areas.sum())
    u = rng.random((count, 2))
    flip = u.sum(axis=1) > 1.0
    u[flip] = 1.0 - u[flip]  # fold the unit square onto the triangle: uniform
    t = polytope.triangles[face]
    points = t[:, 0] + u[:, :1] * (t[:, 1] - t[:, 0]) + u[:, 1:] * (t[:, 2] - t[:, 0])
    return points, polytope.normals[face]


def exit_points(
    polytope: Polytope, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the lines o + t d (t > 0) leave the convex solid, closed form.

    ``origins`` (m, 3) inside or on the solid, ``directions`` (m, 3) unit. Exit
    t* = min over the faces with N_i · d > 0 of (b_i − N_i · o) / (N_i · d). Returns
    ``points`` (m, 3), the exit faces' unit outward ``normals`` (m, 3) and ``valid`` (m,)
    (False where no face lies ahead or t* <= 0; those rows hold NaN).
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    ahead = directions @ polytope.normals.T  # (m, f)
    slack = polytope.offsets - origins @ polytope.normals.T  # (m, f), >= 0 inside
    t = np.full(ahead.shape, np.inf)
    np.divide(slack, ahead, out=t, where=ahead > _PARALLEL)
    face = np.argmin(t, axis=1)
    t_exit = t[np.arange(len(t)), face]
    valid = np.isfinite(t_exit) & (t_exit > 0.0)
    points = np.where(valid[:, None], origins + t_exit[:, None] * directions, np.nan)
    normals = np.where(valid[:, None], polytope.normals[face], np.nan)
    return points, normals, valid


def polytope_pairs(
    polytope: Polytope,
    points: np.ndarray,
    normals: np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> AntipodalPairs:
    """Antipodal pairs from surface samples ``points`` (n, 3) with outward ``normals`` (n, 3)
    of a convex ``polytope``: q is where p − t n leaves it (:func:`exit_points`); the test and
    quality are :func:`dsq.grasp.antipodal.antipodal_pairs`' (n · n_q <= −cos max_angle,
    min_width <= |q − p| <= max_width, quality = min of the two contacts' cosines to the
    contact line)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    second, second_normals, valid = exit_points(polytope, points, -normals)
    return pairs_from_exits(points, normals, second, second_normals, valid, max_angle, min_width, max_width)


class ConvexCollider(MeshCollider):
    """Exact collision test of the Panda hand against a convex solid (:class:`Polytope`).

    Two convex solids meet iff their surfaces intersect or one contains the other, and then
    every vertex of the contained one is inside: so fcl's triangle-BVH surface test
    (:class:`dsq.grasp.hand.MeshCollider`) plus "the polytope's first vertex is inside a
    link" plus "a link's first vertex is inside the polytope" (both vectorised over
    candidates) is exact. Touching counts as a collision.
    """

    def __init__(self, polytope: Polytope, hand: PandaHand | None = None) -> None:
        super().__init__(polytope.vertices, polytope.faces, hand)
        self.polytope = polytope

    def _contained(self, transforms: np.ndarray, link_vertices: list[np.ndarray]) -> np.ndarray:
        """(g,) bool: the polytope inside a link or a link inside the polytope, for link
        transforms (g, 3, 4, 4) and the links' world vertices [(g, V, 3)]."""
        anchor = self.polytope.vertices[0]
        hit = np.zeros(len(transforms), dtype=bool)
        for i, (normals, offsets) in enumerate(self._planes):
            rot, trans = transforms[:, i, :3, :3], transforms[:, i, :3, 3]
            local = np.einsum("gji,gj->gi", rot, anchor - trans)  # polytope vertex in link frame (g, 3)
            hit |= np.all(local @ normals.T <= offsets, axis=1)
            hit |= self.polytope.contains(link_vertices[i][:, 0])
        return hit


class HullGeometry(PlannerGeometry):
    """The support-extruded convex hull of a view (:func:`support_hull`) as a planner geometry:
    area-uniform hull samples (:func:`sample_polytope`), closed-form exits
    (:func:`polytope_pairs`), the inscribed-box pre-filter on the samples as cheap test and
    :class:`ConvexCollider` as exact test.

    ``points`` (n, 3) the observed cloud (finite), ``table_point`` (3,), ``table_normal``
    (3,) (pointing up) the plane the hull is extruded to. ``polytope`` is None when the hull
    has no volume (then nothing is proposed).
    """

    def __init__(self, points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(points)):
            raise ValueError("plan_hull_grasps: the cloud has non-finite points")
        self.polytope = support_hull(points, table_point, unit(table_normal))

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        """``settings.samples`` hull samples (samples, 3), one pair each at most, ``rotations``
        poses per pair; the samples feed the cheap test."""
        if self.polytope is None:
            return Proposal.empty()
        surface, normals = sample_polytope(self.polytope, settings.samples, rng)
        pairs = polytope_pairs(
            self.polytope, surface, normals, settings.max_angle, settings.min_width, settings.max_width
        )
        return Proposal(pair_grasps(pairs, settings.rotations), surface)

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        """The extruded hull as a uniform solid (:func:`dsq.grasp.mass.convex_properties`)."""
        assert self.polytope is not None  # there are candidates only when there is a hull
        return convex_properties(self.polytope.vertices, self.polytope.faces)

    def cheap_collisions(
        self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """(c,) bool: a hull sample of ``points`` (n, 3) inside a link's inscribed box (sound)."""
        return certain_collisions(hand, poses, openings, points)

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(c,) bool: the hand meets the hull (:class:`ConvexCollider`, exact)."""
        assert self.polytope is not None  # there are candidates only when there is a hull
        return self.cached_collider(hand, lambda: ConvexCollider(self.polytope, hand)).collisions(poses, openings)


def plan_hull_grasps(
    points: np.ndarray,
    table_point: np.ndarray,
    table_normal: np.ndarray,
    rng: np.random.Generator,
    viewpoint: np.ndarray | None = None,
    settings: PlannerSettings | None = None,
    hand: PandaHand | None = None,
) -> list[Grasp]:
    """Collision-free antipodal grasps on the support-extruded convex hull of the view, best
    first (module docstring).

    ``points`` (n, 3) the object's observed cloud (world frame, table removed);
    ``table_point`` (3,), ``table_normal`` (3,) (pointing up) the support plane; ``rng``
    seeds the ``settings.samples`` hull surface samples; ``viewpoint`` (3,) the camera centre,
    unused (a convex hull needs no normal orientation; accepted for the planners' common
    signature). ``settings`` (default :class:`~dsq.grasp.planner.PlannerSettings`) as in
    :func:`dsq.grasp.selection.plan_grasps`. Empty list when the hull has no volume or
    nothing fits the hand.
    """
    del viewpoint
    geometry = HullGeometry(points, table_point, table_normal)
    return plan(geometry, table_point, table_normal, rng, settings, hand)
