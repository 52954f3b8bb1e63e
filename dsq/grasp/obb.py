"""The ``obb`` baseline: grasp the gravity-aligned oriented bounding box of the view.

A box-decomposition baseline with one box (Huebner, Ruthotto & Kragic, "Minimum volume
bounding box decomposition for shape approximation in robot grasping", ICRA 2008): bound the
observed points by a box and grasp the box across a face pair the hand can span.

The box (:func:`fit_support_box`) is **gravity-aligned**: one axis is the table normal n, the
object is taken to rest on the table, so the box's bottom is the table plane (a view never
sees the bottom; the lowest observed points are usually above it) and its top the highest
observed point. Its horizontal rectangle is the **minimum-area rectangle** of the points
projected onto the table plane (rotating calipers over the edges of their 2-D convex hull:
the optimal rectangle is flush with a hull edge, Freeman & Shapira 1975; near-ties go to the
rectangle with most points on its boundary, :func:`min_area_rectangle`), not PCA: PCA's axes
follow the density of the points, and in a partial view the faces are sampled unevenly
(foreshortening, occlusion), which tilts the axes by many degrees off a box's edges, whereas
the minimum-area rectangle of a box's footprint is that footprint exactly, whatever the
sampling. The box honestly underestimates what the camera did not see (e.g. the depth behind
a front face seen without the top); no information other than the points is used.

Grasps (:func:`box_grasps`), in the box frame (a, b horizontal with extents w_a <= w_b, n up):

- **top-down**: approach −n, closing along a (width w_a) and, if it fits, along b; the
  gripper origin (the pads' middle, DESIGN.md §6) as deep below the top as the palm allows
  (``PALM_GAP`` above the top) while the fingertips stay ``TABLE_GAP`` above the table, and
  half as deep; at the box's axis and shifted both ways along the pads' width direction
  (x: the long axis when closing across the short one) by a quarter of the box's extent
  there (less if a finger would overhang the box's end);
- **side**: approach horizontal along b, from either end, closing along a (and approach along
  a closing along b, if w_b fits), origin at mid-height (at least high enough for the
  palm, whose width is now vertical, to clear the table; skipped when the fingers would then
  overlap the box by less than ``MIN_OVERLAP``) and as deep past the near face as the palm
  allows.

Closing across the height is never offered: the bottom lies on the table, so a finger would
have to go through it. Each candidate has the box's width along its closing axis as width
and quality 1 (a box's opposite faces are exactly antipodal); candidates outside
[min_width, max_width], reaching the table (:func:`dsq.grasp.hand.table_collisions`) or
touching the box (:class:`dsq.grasp.hull.ConvexCollider`, fingers opened to width +
clearance) are dropped; the rest are ranked by the DSQ planner's score
(:func:`dsq.grasp.planner.grasp_scores`: top-down first), in the order above on ties
(narrow closing axis first, then deep, then centred). The box is as wide as the points'
extremes, so sensor noise widens it by about the noise amplitude (a few mm), which only
opens the fingers a little wider. For the weight-aware rankings the box is also the
estimated solid: its volume at its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from dsq.grasp.antipodal import MAX_WIDTH, MIN_WIDTH, GraspCandidates
from dsq.grasp.hand import PandaHand
from dsq.grasp.hull import ConvexCollider, Polytope, plane_basis
from dsq.grasp.mass import MassProperties, box_properties
from dsq.grasp.planner import Grasp, PlannerGeometry, PlannerSettings, Proposal, plan, unit

#: Gap (m) kept between the palm and the box's face it approaches.
PALM_GAP = 0.005
#: Gap (m) kept between the fingertips / finger sides and the table when placing the origin.
TABLE_GAP = 0.005
#: Rectangles within this relative area of the smallest compete on boundary support.
AREA_TIE = 0.02
#: A projected point within this distance (m) of a rectangle's side supports it.
BOUNDARY_BAND = 0.002
#: A side grasp needs the fingers to overlap the box's height by this much (m).
MIN_OVERLAP = 0.005

# The 12 triangles of the unit cube [0, 1]³ (corner index = 4x + 2y + z), and its 6 planes.
_CORNERS = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=np.float64)
_CUBE_FACES = np.array([
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # x = 0, x = 1
    [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # y = 0, y = 1
    [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # z = 0, z = 1
])
_CUBE_AXES = np.repeat(np.arange(3), 4)  # the axis each triangle is normal to
_CUBE_SIGNS = np.tile([-1.0, -1.0, 1.0, 1.0], 3)  # and its side


@dataclass(frozen=True)
class SupportBox:
    """A box resting on the table: ``centre`` (3,), ``axes`` (3, 3) whose columns are the
    unit axes a (short horizontal), b (long horizontal), n (table normal, up), forming a
    right-handed frame, and ``extents`` (3,) = (w_a, w_b, h), full side lengths (m)."""

    centre: np.ndarray
    axes: np.ndarray
    extents: np.ndarray

    @property
    def pose(self) -> np.ndarray:
        """(4, 4) box frame → world."""
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = self.axes, self.centre
        return pose

    @property
    def corners(self) -> np.ndarray:
        """(8, 3) corners; corner i = 4x + 2y + z picks low/high along a, b, n."""
        return self.centre + ((_CORNERS - 0.5) * self.extents) @ self.axes.T

    def polytope(self) -> Polytope:
        """The box as a :class:`dsq.grasp.hull.Polytope` (12 triangles, 6 planes)."""
        normals = _CUBE_SIGNS[:, None] * self.axes.T[_CUBE_AXES]
        offsets = normals @ self.centre + 0.5 * self.extents[_CUBE_AXES]
        return Polytope(self.corners, _CUBE_FACES.copy(), normals, offsets)


def min_area_rectangle(
    xy: np.ndarray, tie: float = AREA_TIE, band: float = BOUNDARY_BAND
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The minimum-area rectangle enclosing 2-D points ``xy`` (n, 2), n >= 3 not collinear.

    Rotating calipers, vectorised: for every edge direction u of the points' convex hull
    (h edges) the extents along u and its normal v over the hull vertices (one (h, h) array
    each). Among the rectangles within a factor 1 + ``tie`` of the smallest area, the one
    with the most points within ``band`` m of its boundary wins (seen faces lie on a box's
    boundary): this settles exact ties, e.g. a right-triangle footprint (two side faces seen,
    no top) whose leg-aligned and hypotenuse-aligned rectangles have the same area, and noise.
    Returns ``centre`` (2,), ``axes`` (2, 2) rows (short side's direction, long side's
    direction), ``sides`` (2,) (short, long). Raises :class:`scipy.spatial.QhullError` for
    degenerate (collinear) input.
    """
    hull = xy[ConvexHull(xy).vertices]  # (h, 2), counter-clockwise
    edges = np.roll(hull, -1, axis=0) - hull
    u = edges / np.linalg.norm(edges, axis=1, keepdims=True)  # (h, 2)
    v = np.stack([-u[:, 1], u[:, 0]], axis=1)
    along, across = u @ hull.T, v @ hull.T  # (h edges, h vertices)
    low_u, high_u, low_v, high_v = along.min(1), along.max(1), across.min(1), across.max(1)
    areas = (high_u - low_u) * (high_v - low_v)
    near = np.flatnonzero(areas <= (1.0 + tie) * areas.min())
    pu, pv = u[near] @ xy.T, v[near] @ xy.T  # (k, n)
    gap = np.minimum(
        np.minimum(pu - low_u[near, None], high_u[near, None] - pu),
        np.minimum(pv - low_v[near, None], high_v[near, None] - pv),
    )
    best = int(near[np.argmax((gap <= band).sum(axis=1))])  # first on ties: the smallest index
    sides = np.array([high_u[best] - low_u[best], high_v[best] - low_v[best]])
    axes = np.stack([u[best], v[best]])
    centre = 0.5 * (low_u[best] + high_u[best]) * u[best] + 0.5 * (low_v[best] + high_v[best]) * v[best]
    order = np.argsort(sides, kind="stable")
    return centre, axes[order], sides[order]


def fit_support_box(
    points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray
) -> SupportBox | None:
    """The gravity-aligned bounding box of ``points`` (n, 3) resting on the table plane
    (``table_point`` (3,), ``table_normal`` (3,) up), module docstring: bottom on the plane,
    top at the highest point, the minimum-area rectangle of the points' projections onto
    the plane. None when there is no box (fewer than 3 points, a collinear footprint, or
    nothing above the table)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normal = unit(table_normal)
    origin = np.asarray(table_point, dtype=np.float64).reshape(3)
    basis = plane_basis(normal)  # rows e1, e2, n
    local = (points - origin) @ basis.T
    height = float(np.max(local[:, 2], initial=0.0))
    if len(points) < 3 or height <= 0.0:
        return None
    try:
        centre, axes, sides = min_area_rectangle(local[:, :2])
    except (QhullError, ValueError):
        return None
    a, b = axes @ basis[:2]  # world directions of the short and long sides
    if np.dot(np.cross(a, b), normal) < 0.0:
        b = -b  # right-handed (a, b, n)
    world_centre = origin + centre @ basis[:2] + 0.5 * height * normal
    return SupportBox(world_centre, np.stack([a, b, normal], axis=1), np.array([*sides, height]))


def _frames(closing: np.ndarray, approach: np.ndarray, origins: np.ndarray) -> np.ndarray:
    """Gripper poses (k, 4, 4) from unit ``closing`` (k, 3) (y), ``approach`` (k, 3) (z)
    and ``origins`` (k, 3); x = y × z."""
    poses = np.zeros((len(origins), 4, 4))
    poses[:, :3, 0] = np.cross(closing, approach)
    poses[:, :3, 1], poses[:, :3, 2], poses[:, :3, 3] = closing, approach, origins
    poses[:, 3, 3] = 1.0
    return poses


def box_grasps(
    box: SupportBox,
    hand: PandaHand,
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
    palm_gap: float = PALM_GAP,
    table_gap: float = TABLE_GAP,
    min_overlap: float = MIN_OVERLAP,
) -> GraspCandidates:
    """The candidate grasps of ``box`` (module docstring), in tie-break order, before the
    table and collision tests: poses (g, 4, 4), widths (g,) = the box's extent along the
    closing axis, quality 1, contacts (g, 2, 3) the points where the closing line through
    the origin meets the two faces, ``pair`` (g,) the candidate's family (0 top-down, 1 side).

    Offsets follow the hand (in the gripper frame): the palm starts ``palm_reach`` behind the
    origin, the fingertips reach ``tip_reach`` past it, the fingers are ``half_width`` wide
    either side along x, the palm ``hand_half_width``.
    """
    vertices = hand.link_vertices(np.eye(4)[None], np.array([0.0]))
    palm_reach = -float(vertices[0][0, :, 2].max())  # palm's nearest point behind the origin (m)
    tip_reach = float(max(v[0, :, 2].max() for v in vertices[1:]))
    half_width = float(max(np.abs(v[0, :, 0]).max() for v in vertices[1:]))
    hand_half_width = float(max(np.abs(v[0, :, 0]).max() for v in vertices))  # the palm's
    a, b, n = box.axes.T
    w_a, w_b, h = box.extents
    axes, extents = (a, b), (w_a, w_b)
    bottom = box.centre - 0.5 * h * n
    closings, approaches, origins, widths, family = [], [], [], [], []

    def add(closing: np.ndarray, approach: np.ndarray, origin: np.ndarray, width: float, kind: int) -> None:
        closings.append(closing)
        approaches.append(approach)
        origins.append(origin)
        widths.append(width)
        family.append(kind)

    # Top-down: as deep as the palm allows, the fingertips above the table; then half as deep.
    deep = min(palm_reach - palm_gap, h - tip_reach - table_gap)
    depths = [deep, 0.5 * deep] if deep > 0.0 else [0.5 * h]
    for k in (0, 1):
        width, closing, other, other_extent = extents[k], axes[k], axes[1 - k], extents[1 - k]
        if not min_width <= width <= max_width:
            continue
        shift = min(0.25 * other_extent, 0.5 * other_extent - half_width)
        shifts = [0.0, shift, -shift] if shift > 1e-3 else [0.0]
        for depth in depths:
            for s in shifts:
                for sign in (1.0, -1.0):
                    add(sign * closing, -n, bottom + (h - depth) * n + s * other, width, 0)
    # Side: approach along the other horizontal axis from either end, at mid-height, or
    # higher so that the hand (x vertical now) clears the table, if the fingers still
    # overlap the box by ``min_overlap``.
    height = max(0.5 * h, hand_half_width + table_gap)
    for k in (0, 1):
        width, closing, approach_axis, along = extents[k], axes[k], axes[1 - k], extents[1 - k]
        if not min_width <= width <= max_width or height - half_width > h - min_overlap:
            continue
        reach = min(palm_reach - palm_gap, 0.5 * along)  # origin this far past the near face
        for end in (1.0, -1.0):
            approach = -end * approach_axis  # from the +end side, towards the box
            origin = bottom + height * n + end * (0.5 * along - reach) * approach_axis
            for sign in (1.0, -1.0):
                add(sign * closing, approach, origin, width, 1)
    if not origins:
        return GraspCandidates.empty()
    y, z, o = np.array(closings), np.array(approaches), np.array(origins)
    w = np.array(widths)
    contacts = np.stack([o - 0.5 * w[:, None] * y, o + 0.5 * w[:, None] * y], axis=1)
    return GraspCandidates(_frames(y, z, o), w, np.ones(len(w)), contacts, np.array(family))


class BoxGeometry(PlannerGeometry):
    """The gravity-aligned bounding box of a view (:func:`fit_support_box`) as a planner
    geometry: its face-pair grasps (:func:`box_grasps`, deterministic: no samples, no spins)
    and :class:`dsq.grasp.hull.ConvexCollider` on the box as exact test (no cheap test: a
    box has a few dozen candidates at most).

    ``points`` (n, 3) the observed cloud (finite), ``table_point`` (3,), ``table_normal``
    (3,) (pointing up) the plane the box rests on; ``palm_gap``, ``table_gap`` as in
    :func:`box_grasps`. ``box`` is None when the view has no box (then nothing is proposed).
    """

    def __init__(
        self,
        points: np.ndarray,
        table_point: np.ndarray,
        table_normal: np.ndarray,
        palm_gap: float = PALM_GAP,
        table_gap: float = TABLE_GAP,
    ) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(points)):
            raise ValueError("plan_obb_grasps: the cloud has non-finite points")
        self.box = fit_support_box(points, table_point, unit(table_normal))
        self.palm_gap, self.table_gap = palm_gap, table_gap

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        """The box's candidates whose width is in [``min_width``, ``max_width``]; ``rng``,
        ``samples`` and ``rotations`` are unused."""
        if self.box is None:
            return Proposal.empty()
        return Proposal(
            box_grasps(self.box, hand, settings.min_width, settings.max_width, self.palm_gap, self.table_gap)
        )

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        """The box as a uniform solid: its volume at its centre (:func:`dsq.grasp.mass.box_properties`)."""
        assert self.box is not None  # there are candidates only when there is a box
        return box_properties(self.box.centre, self.box.extents, self.box.corners)

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(c,) bool: the hand meets the box (:class:`dsq.grasp.hull.ConvexCollider`, exact)."""
        assert self.box is not None  # there are candidates only when there is a box
        box = self.box
        return self.cached_collider(hand, lambda: ConvexCollider(box.polytope(), hand)).collisions(poses, openings)


def plan_obb_grasps(
    points: np.ndarray,
    table_point: np.ndarray,
    table_normal: np.ndarray,
    rng: np.random.Generator,
    viewpoint: np.ndarray | None = None,
    settings: PlannerSettings | None = None,
    hand: PandaHand | None = None,
    palm_gap: float = PALM_GAP,
    table_gap: float = TABLE_GAP,
) -> list[Grasp]:
    """Collision-free grasps of the gravity-aligned bounding box of the view, best first
    (module docstring).

    ``points`` (n, 3) the object's observed cloud (world frame, table removed);
    ``table_point`` (3,), ``table_normal`` (3,) (pointing up) the support plane. ``rng`` and
    ``viewpoint`` are unused (the box and its grasps are deterministic; accepted for the
    planners' common signature). ``settings`` (default
    :class:`~dsq.grasp.planner.PlannerSettings`) as in :func:`dsq.grasp.selection.plan_grasps`,
    except ``samples`` and ``rotations``, which a box has no use for (it has at most 32
    candidates, so the default ``max_checked`` sends all that clear the table to the exact
    test). ``palm_gap``, ``table_gap``: where the origin is placed (:func:`box_grasps`).
    Empty list when no box face pair fits the hand.
    """
    del viewpoint
    geometry = BoxGeometry(points, table_point, table_normal, palm_gap, table_gap)
    return plan(geometry, table_point, table_normal, rng, settings, hand)
