"""The ``raw`` baseline: antipodal grasps on the observed points themselves, no shape estimate.

What a planner without shape completion can do with one partial view: estimate normals on the
observed cloud (open3d ``estimate_normals``, oriented towards the camera), pair observed
points whose normals both lie within ``max_angle`` (15°) of the line joining them and are
within ``max_angle`` of anti-parallel, keep the widths the Panda can grasp (the DSQ planner's
limits, :mod:`dsq.grasp.antipodal`), spin 12 gripper poses about each closing line
(:func:`dsq.grasp.antipodal.pair_grasps`), drop the poses where the hand or its open
fingers reach the table or contain an observed point, and rank them with the DSQ planner's
score (:func:`dsq.grasp.planner.grasp_scores`: top-down first, ties by quality).

Honest by construction: a pair needs *both* contacts observed. From a single view the far
side of an object is usually unseen, so there are few pairs or none: a box seen from one side
has none, and even a cylinder seen from the side rarely has any (only its last few visible
millimetres before the silhouette face within 15° of anti-parallel, and there the pixels are
sparse and the estimated normals lean towards the camera). An empty list is a valid result
and means "no grasp found"; no contact is invented on unseen surfaces.

The weight-aware rankings (:mod:`dsq.grasp.planner`) need the object's centre of mass and
volume, which the observed points alone do not give: the raw planner takes the hull baseline's
completion for them (the points' hull extruded to the table, :func:`dsq.grasp.hull.support_hull`),
and nothing else from it; with no such hull, the points' centroid and zero weight.

Everything is vectorised: candidate pairs are screened as dense samples × points matrices
(normals facing each other, width in range: two GEMMs per chunk of samples), the contact-line
test and the best partner per sample are array operations on the survivors, and the
point test runs on cells of the cloud (:mod:`dsq.grasp.hand_points`).
"""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d

from dsq.grasp.antipodal import MAX_ANGLE, MAX_WIDTH, MIN_WIDTH, AntipodalPairs, pair_grasps
from dsq.grasp.hand import PandaHand
from dsq.grasp.hand_points import POINT_TOLERANCE, PointCells, points_in_hand
from dsq.grasp.hull import support_hull
from dsq.grasp.mass import MassProperties, convex_properties
from dsq.grasp.planner import Grasp, PlannerGeometry, PlannerSettings, Proposal, plan

#: Neighbourhood of the normal estimate: radius (m) and at most this many neighbours.
NORMAL_RADIUS = 0.01
NORMAL_NEIGHBOURS = 30
#: Work per chunk of the vectorised pair screen: samples × points.
_CHUNK_ELEMENTS = 1_000_000


def estimate_normals(
    points: np.ndarray,
    viewpoint: np.ndarray | None = None,
    radius: float = NORMAL_RADIUS,
    max_nn: int = NORMAL_NEIGHBOURS,
) -> np.ndarray:
    """Unit outward normals (n, 3) of an observed cloud ``points`` (n, 3).

    open3d ``estimate_normals`` (PCA of at most ``max_nn`` neighbours within ``radius`` m).
    With ``viewpoint`` (3,), the camera position, they are turned towards it
    (``orient_normals_towards_camera_location``): every surface a camera sees faces it, so
    this is right for a single view. Without one they are turned away from the cloud's
    centroid, which is right for convex objects seen all round (a merged or synthetic cloud).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    if viewpoint is not None:
        cloud.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=np.float64).reshape(3))
        return np.asarray(cloud.normals, dtype=np.float64)
    normals = np.asarray(cloud.normals, dtype=np.float64)
    flip = np.einsum("ni,ni->n", normals, points - points.mean(axis=0)) < 0.0
    normals[flip] = -normals[flip]
    return normals


def observed_pairs(
    points: np.ndarray,
    normals: np.ndarray,
    samples: np.ndarray,
    max_angle: float = MAX_ANGLE,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> AntipodalPairs:
    """Antipodal pairs between observed points: for each index in ``samples`` (s,) into
    ``points`` (n, 3) (outward unit ``normals`` (n, 3)), the best partner q among all
    observed points with min_width <= |q − p| <= max_width such that, with c = (q − p)/|q − p|,
    −n_p · c >= cos(max_angle), n_q · c >= cos(max_angle) (both normals inside the friction
    cone about the contact line) and n_p · n_q <= −cos(max_angle) (as the DSQ planner's
    test). Quality = min(−n_p · c, n_q · c), in [cos max_angle, 1]; the partner with the
    highest quality is kept (ties: the lower index). At most one pair per sample, in the
    order of ``samples``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    samples = np.asarray(samples, dtype=np.int64).reshape(-1)
    empty = np.zeros((0, 3))
    if len(samples) == 0 or len(points) < 2:
        return AntipodalPairs(empty, empty, empty, empty, np.zeros(0), np.zeros(0))
    floor = math.cos(max_angle)
    # Most selective test first, as dense (samples × points) GEMMs in chunks of samples:
    # facing normals, then the width; the contact-line tests only on what is left.
    rows, cols = [], []
    step = max(1, _CHUNK_ELEMENTS // len(points))
    squared = np.einsum("ni,ni->n", points, points)
    for start in range(0, len(samples), step):
        s = samples[start : start + step]
        facing = normals[s] @ normals.T <= -floor  # (s, n)
        dist2 = squared[s, None] + squared[None, :] - 2.0 * (points[s] @ points.T)
        facing &= (dist2 >= min_width**2 * 0.99) & (dist2 <= max_width**2 * 1.01)
        r, c = np.nonzero(facing)
        rows.append(r + start)
        cols.append(c)
    row, col = np.concatenate(rows), np.concatenate(cols)
    p_index = samples[row]
    offset = points[col] - points[p_index]
    dist = np.linalg.norm(offset, axis=1)
    closing = offset / np.maximum(dist, 1e-12)[:, None]
    cos_p = -np.einsum("ki,ki->k", normals[p_index], closing)
    cos_q = np.einsum("ki,ki->k", normals[col], closing)
    ok = (cos_p >= floor) & (cos_q >= floor) & (dist >= min_width) & (dist <= max_width)
    row, col, dist, quality = row[ok], col[ok], dist[ok], np.minimum(cos_p, cos_q)[ok]
    # Best partner per sample: sort by sample, then quality descending, then partner index.
    order = np.lexsort((col, -quality, row))
    row, col, dist, quality = row[order], col[order], dist[order], quality[order]
    first = np.ones(len(row), dtype=bool)
    first[1:] = row[1:] != row[:-1]
    row, col, dist, quality = row[first], col[first], dist[first], quality[first]
    p = samples[row]
    return AntipodalPairs(points[p], points[col], normals[p], normals[col], dist, quality)


class RawGeometry(PlannerGeometry):
    """The observed points themselves as a planner geometry: normals estimated on the cloud
    (:func:`estimate_normals`), pairs between observed points (:func:`observed_pairs`) and,
    as the first pass's test, observed points deeper than ``point_tolerance`` inside a link
    (:func:`dsq.grasp.hand_points.points_in_hand`: exact for point samples, so there is no later
    exact test).

    ``points`` (n, 3) the observed cloud (finite); ``viewpoint`` (3,) the camera position
    the normals are turned to (None: away from the centroid); ``normal_radius`` (m),
    ``normal_neighbours``: the normal estimate's neighbourhood.
    """

    def __init__(
        self,
        points: np.ndarray,
        viewpoint: np.ndarray | None = None,
        normal_radius: float = NORMAL_RADIUS,
        normal_neighbours: int = NORMAL_NEIGHBOURS,
        point_tolerance: float = POINT_TOLERANCE,
    ) -> None:
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(self.points)):
            raise ValueError("plan_raw_grasps: the cloud has non-finite points")
        self.viewpoint = viewpoint
        self.normal_radius, self.normal_neighbours = normal_radius, normal_neighbours
        self.point_tolerance = point_tolerance
        self._cells: PointCells | None = None

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        """``settings.samples`` observed points (all when fewer), drawn from ``rng`` without
        replacement, each with its best observed partner and ``rotations`` poses; the whole
        cloud feeds the point test. Nothing for fewer than 3 points."""
        if len(self.points) < 3:
            return Proposal.empty()
        normals = estimate_normals(self.points, self.viewpoint, self.normal_radius, self.normal_neighbours)
        chosen = rng.choice(len(self.points), size=min(settings.samples, len(self.points)), replace=False)
        pairs = observed_pairs(
            self.points, normals, chosen, settings.max_angle, settings.min_width, settings.max_width
        )
        return Proposal(pair_grasps(pairs, settings.rotations), self.points)

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        """The observed points' solid: their hull extruded to the table (the hull baseline's
        completion, :func:`dsq.grasp.hull.support_hull`) at uniform density; the points'
        centroid and zero volume when that hull has none (module docstring)."""
        polytope = support_hull(self.points, table_point, table_normal)
        if polytope is None:
            return MassProperties.of(0.0, self.points.mean(axis=0), self.points)
        return convex_properties(polytope.vertices, polytope.faces)

    def cheap_collisions(
        self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """(c,) bool: an observed point of ``points`` (n, 3) more than ``point_tolerance``
        inside the palm or a finger (:func:`dsq.grasp.hand_points.points_in_hand`; the cloud's
        cells are built once)."""
        if points is self.points:
            if self._cells is None:
                self._cells = PointCells.of(self.points)
            points = self._cells
        return points_in_hand(hand, poses, openings, points, self.point_tolerance)


def plan_raw_grasps(
    points: np.ndarray,
    table_point: np.ndarray,
    table_normal: np.ndarray,
    rng: np.random.Generator,
    viewpoint: np.ndarray | None = None,
    settings: PlannerSettings | None = None,
    hand: PandaHand | None = None,
    normal_radius: float = NORMAL_RADIUS,
    normal_neighbours: int = NORMAL_NEIGHBOURS,
    point_tolerance: float = POINT_TOLERANCE,
) -> list[Grasp]:
    """Collision-free antipodal grasps on the observed object points, best first.

    ``points`` (n, 3): the object's observed cloud (table removed, e.g. by
    :func:`dsq.sim.perception.segment_object`); ``table_point`` (3,) and ``table_normal``
    (3,) (pointing up) the support plane; ``viewpoint`` (3,) the camera position, to orient
    the normals (:func:`estimate_normals`, within ``normal_radius`` m and at most
    ``normal_neighbours`` neighbours; without it they point away from the centroid).
    ``settings`` (default :class:`~dsq.grasp.planner.PlannerSettings`): ``samples``
    observed points, drawn from ``rng`` without replacement, each get their best observed
    partner (:func:`observed_pairs`) and ``rotations`` poses about the closing line
    (DESIGN.md §6 frame, origin at the contacts' midpoint). Walking the candidates by score
    (:func:`dsq.grasp.planner.grasp_scores`), those whose hand reaches the table
    (:func:`dsq.grasp.hand.table_collisions`, fingers open to width + ``clearance``) or
    contains an observed point deeper than ``point_tolerance``
    (:func:`dsq.grasp.hand_points.points_in_hand`) are
    dropped, until ``max_checked`` pass; at most ``max_grasps`` are returned. An empty list
    means no grasp was found (e.g. no antipodal pair is observed).
    """
    geometry = RawGeometry(points, viewpoint, normal_radius, normal_neighbours, point_tolerance)
    return plan(geometry, table_point, table_normal, rng, settings, hand)
