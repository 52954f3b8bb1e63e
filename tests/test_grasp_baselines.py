"""Tests for the shape-free grasp baselines ``obb`` (dsq/grasp/obb.py: the gravity-aligned
bounding box of the view) and ``hull`` (dsq/grasp/hull.py: the convex hull of the view,
extruded to the table, through the antipodal pipeline)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsq.grasp import hull, obb
from dsq.grasp.antipodal import MAX_ANGLE, pair_grasps
from dsq.grasp.hand import TABLE_MARGIN, grasp_openings, load_panda_hand, table_collisions
from dsq.grasp.hand_points import points_in_hand
from dsq.grasp.planner import Grasp, PlannerSettings

UP = np.array([0.0, 0.0, 1.0])
TABLE = np.zeros(3)
EYE = np.array([1.0, 0.5, 0.6])
#: The 5 × 8 × 12 cm box of the brief, standing at (0.5, 0) and turned 30° about the vertical.
SIDES = np.array([0.05, 0.08, 0.12])
YAW = math.radians(30.0)


def box_pose(centre_xy: tuple[float, float], height: float, yaw: float) -> np.ndarray:
    """(4, 4) pose of a box resting on the table (z = 0): centre at half its height."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [*centre_xy, 0.5 * height]
    return pose


def visible_box_points(
    sides: np.ndarray, pose: np.ndarray, count: int, rng: np.random.Generator, eye: np.ndarray = EYE,
    noise: float = 0.0,
) -> np.ndarray:
    """(≈count, 3) area-uniform samples of the faces of a box (full ``sides`` (3,), ``pose``)
    that face the camera at ``eye``: a convex body has no self-occlusion, so a face is seen
    iff its outward normal points towards the camera."""
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = sign * pose[:3, axis]
            centre = pose[:3, 3] + 0.5 * sides[axis] * normal
            if normal @ (eye - centre) > 0.0:
                faces.append((axis, sign))
    areas = np.array([np.prod(np.delete(sides, axis)) for axis, _ in faces])
    counts = rng.multinomial(count, areas / areas.sum())
    local = []
    for (axis, sign), n in zip(faces, counts):
        p = rng.uniform(-0.5, 0.5, (n, 3)) * sides
        p[:, axis] = 0.5 * sign * sides[axis]
        local.append(p)
    points = np.concatenate(local) @ pose[:3, :3].T + pose[:3, 3]
    return points + rng.normal(0.0, noise, points.shape) if noise else points


@pytest.fixture(scope="module")
def box_view() -> tuple[np.ndarray, np.ndarray]:
    """The brief's box seen from (1, 0.5, 0.6): its top and two side faces."""
    pose = box_pose((0.5, 0.0), SIDES[2], YAW)
    return pose, visible_box_points(SIDES, pose, 2000, np.random.default_rng(0))


def lowest_heights(poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
    """(g,) the lowest point of the hand over the table z = 0, from the link vertices."""
    vertices = load_panda_hand().link_vertices(poses, openings)
    return np.min([v[..., 2].min(axis=1) for v in vertices], axis=0)


def stacked(grasps: list[Grasp]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.stack([g.pose for g in grasps]),
        np.array([g.opening for g in grasps]),
        np.array([g.score for g in grasps]),
    )


# --- the box --------------------------------------------------------------------------------


def test_min_area_rectangle_recovers_a_rotated_rectangle() -> None:
    rng = np.random.default_rng(1)
    angle = 0.7
    axes = np.array([[math.cos(angle), math.sin(angle)], [-math.sin(angle), math.cos(angle)]])
    sides = np.array([0.03, 0.11])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * 0.5 * sides
    inner = rng.uniform(-0.5, 0.5, (500, 2)) * sides
    xy = np.concatenate([corners, inner]) @ axes + [0.2, -0.1]
    centre, found, lengths = obb.min_area_rectangle(xy)
    np.testing.assert_allclose(lengths, sides, atol=1e-12)
    np.testing.assert_allclose(centre, [0.2, -0.1], atol=1e-12)
    np.testing.assert_allclose(np.abs(found @ axes.T), np.eye(2), atol=1e-12)


def test_the_box_of_a_view_recovers_the_seen_extents_and_rests_on_the_table(box_view) -> None:
    pose, points = box_view
    box = obb.fit_support_box(points, TABLE, UP)
    assert box is not None
    # the top is seen, so the footprint is the whole rectangle: extents within a few mm
    np.testing.assert_allclose(box.extents, SIDES, atol=3e-3)
    assert abs(box.axes[:, 0] @ pose[:3, 0]) > math.cos(math.radians(2.0))  # a = the 5 cm axis
    assert abs(box.axes[:, 1] @ pose[:3, 1]) > math.cos(math.radians(2.0))
    np.testing.assert_array_equal(box.axes[:, 2], UP)
    assert np.linalg.det(box.axes) == pytest.approx(1.0)
    assert box.centre[2] - 0.5 * box.extents[2] == pytest.approx(0.0, abs=1e-12)  # bottom on table
    assert box.extents[2] == pytest.approx(points[:, 2].max(), abs=1e-12)
    np.testing.assert_allclose(box.centre[:2], pose[:2, 3], atol=3e-3)
    polytope = box.polytope()
    assert polytope.contains(points, 1e-9).all()
    assert polytope.contains(box.centre) and not polytope.contains(box.centre + 0.1 * UP)


def test_a_view_without_the_top_underestimates_the_unseen_depth() -> None:
    """Camera level with the box: only the front and one side are seen, their footprint is
    an L (a right triangle's hull, whose hypotenuse-aligned rectangle has the same area); the
    box is the L's rectangle. Only the front: a plane, no box (nothing invented)."""
    pose = box_pose((0.5, 0.0), SIDES[2], 0.0)
    eye = np.array([1.5, 0.9, 0.06])  # sees the +x and +y faces, not the top
    points = visible_box_points(SIDES, pose, 1500, np.random.default_rng(2), eye)
    assert points[:, 2].max() < SIDES[2] + 1e-9 and not np.any(np.isclose(points[:, 2], SIDES[2]))
    box = obb.fit_support_box(points, TABLE, UP)
    np.testing.assert_allclose(box.extents[:2], SIDES[:2], atol=2e-3)
    assert abs(box.axes[:, 0] @ pose[:3, 0]) > math.cos(math.radians(2.0))
    front = visible_box_points(SIDES, pose, 1500, np.random.default_rng(2), np.array([1.5, 0.0, 0.06]))
    assert obb.fit_support_box(front, TABLE, UP) is None
    assert obb.plan_obb_grasps(front, TABLE, UP, np.random.default_rng(0)) == []


def test_obb_grasps_close_across_the_narrowest_axis(box_view) -> None:
    pose, points = box_view
    grasps = obb.plan_obb_grasps(points, TABLE, UP, np.random.default_rng(0), viewpoint=EYE)
    assert len(grasps) >= 4
    poses, openings, scores = stacked(grasps)
    assert np.all(np.diff(scores) <= 0) and scores[0] > 1.0  # top-down first
    assert (scores < 0.5).any()  # side grasps too, ranked after
    for g in grasps:
        assert abs(g.pose[:3, 1] @ pose[:3, 0]) > math.cos(math.radians(2.0))  # closes across 5 cm
        assert SIDES[0] - 1e-3 <= g.width <= g.opening
        assert g.opening == pytest.approx(g.width + 0.005)
        np.testing.assert_allclose(g.contacts.mean(axis=0), g.pose[:3, 3], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(g.contacts[1] - g.contacts[0]), g.width)
        np.testing.assert_allclose(g.pose[:3, :3].T @ g.pose[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(g.pose[:3, :3]) == pytest.approx(1.0)
    hand = load_panda_hand()
    assert not table_collisions(hand, poses, openings, TABLE, UP).any()
    assert np.all(lowest_heights(poses, openings) >= TABLE_MARGIN)
    # the hand clears the real box (the fitted one contains it) and every observed point
    true_box = obb.SupportBox(pose[:3, 3], pose[:3, :3], SIDES)
    assert not hull.ConvexCollider(true_box.polytope(), hand).collisions(poses, openings).any()
    assert not points_in_hand(hand, poses, openings, points, tolerance=0.0).any()


def test_obb_table_test_rejects_fingers_below_the_table() -> None:
    """A low box (4 cm): placing the fingertips 1 cm *below* the table (table_gap −0.01)
    makes the deep top-down and the side candidates reach into it; exactly those are
    rejected, the shallow top-down ones stay."""
    sides = np.array([0.05, 0.08, 0.04])
    pose = box_pose((0.5, 0.1), sides[2], -0.4)
    points = visible_box_points(sides, pose, 1500, np.random.default_rng(3))
    box = obb.fit_support_box(points, TABLE, UP)
    hand = load_panda_hand()
    candidates = obb.box_grasps(box, hand, table_gap=-0.01)
    openings = grasp_openings(candidates.widths, hand)
    low = lowest_heights(candidates.poses, openings) < TABLE_MARGIN
    assert low.any() and (~low).any()
    grasps = obb.plan_obb_grasps(points, TABLE, UP, np.random.default_rng(0), table_gap=-0.01)
    assert grasps
    poses, openings, _ = stacked(grasps)
    assert np.all(lowest_heights(poses, openings) >= TABLE_MARGIN)
    kept = {g.pose.tobytes() for g in grasps}
    assert not any(p.tobytes() in kept for p in candidates.poses[low])
    # a margin taller than any hand placement rejects everything
    high = PlannerSettings(table_margin=0.2)
    assert obb.plan_obb_grasps(points, TABLE, UP, np.random.default_rng(0), settings=high) == []


# --- the hull -------------------------------------------------------------------------------


def test_support_hull_closes_the_view_down_to_the_table(box_view) -> None:
    pose, points = box_view
    polytope = hull.support_hull(points, TABLE, UP)
    assert polytope is not None
    assert polytope.contains(points, 1e-9).all()
    low = polytope.vertices[:, 2]
    assert low.min() == pytest.approx(0.0, abs=1e-12) and low.max() == pytest.approx(points[:, 2].max())
    # top seen: the extruded hull is the box, up to the sampling of its edges
    local = (polytope.vertices - pose[:3, 3]) @ pose[:3, :3]
    np.testing.assert_allclose(local.max(axis=0) - local.min(axis=0), SIDES, atol=3e-3)
    assert np.all(np.linalg.norm(polytope.normals, axis=1) == pytest.approx(1.0))
    # outward: the centroid is strictly inside every face plane
    assert np.all(polytope.normals @ polytope.vertices.mean(axis=0) < polytope.offsets)
    # points below the table (noise) are lifted onto it
    below = np.concatenate([points, [[0.5, 0.0, -0.004]]])
    assert hull.support_hull(below, TABLE, UP).vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12)


def test_exit_points_on_a_cube() -> None:
    rng = np.random.default_rng(4)
    cube = obb.SupportBox(np.zeros(3), np.eye(3), np.full(3, 2.0)).polytope()  # [−1, 1]³
    origins = rng.uniform(-0.9, 0.9, (200, 3))
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points, normals, valid = hull.exit_points(cube, origins, directions)
    assert valid.all()
    t_axes = (np.sign(directions) - origins) / directions  # per-axis exit, closed form
    t = t_axes.min(axis=1)
    np.testing.assert_allclose(points, origins + t[:, None] * directions, atol=1e-12)
    axis = t_axes.argmin(axis=1)
    expected = np.zeros_like(normals)
    expected[np.arange(200), axis] = np.sign(directions[np.arange(200), axis])
    np.testing.assert_array_equal(normals, expected)
    # from a face, along its inward normal: straight across to the opposite face
    p, n, ok = hull.exit_points(cube, [[1.0, 0.3, -0.2]], [[-1.0, 0.0, 0.0]])
    assert ok.all()
    np.testing.assert_allclose(p, [[-1.0, 0.3, -0.2]])
    np.testing.assert_allclose(n, [[-1.0, 0.0, 0.0]])


def test_surface_samples_lie_on_the_hull_with_its_face_normals(box_view) -> None:
    _, points = box_view
    polytope = hull.support_hull(points, TABLE, UP)
    surface, normals = hull.sample_polytope(polytope, 500, np.random.default_rng(5))
    slack = surface @ polytope.normals.T - polytope.offsets
    assert np.all(slack <= 1e-12) and np.allclose(slack.max(axis=1), 0.0, atol=1e-12)
    on_own = np.abs(np.einsum("ni,ni->n", surface, normals)[:, None] - polytope.offsets) < 1e-12
    assert on_own.any(axis=1).all()
    # area-uniform: the share of samples on the top face is its share of the area
    top = np.abs(normals[:, 2] - 1.0) < 1e-9
    area = polytope.areas
    top_share = area[np.abs(polytope.normals[:, 2] - 1.0) < 1e-9].sum() / area.sum()
    assert top.mean() == pytest.approx(top_share, abs=0.06)


def test_hull_grasps_match_the_hulls_width_along_the_closing_axis(box_view) -> None:
    pose, points = box_view
    grasps = hull.plan_hull_grasps(points, TABLE, UP, np.random.default_rng(0), viewpoint=EYE)
    assert len(grasps) > 20
    polytope = hull.support_hull(points, TABLE, UP)
    poses, openings, scores = stacked(grasps)
    assert np.all(np.diff(scores) <= 0) and scores[0] > 0.99
    closing = poses[:, :3, 1]
    centres = poses[:, :3, 3]
    forward, _, ok_f = hull.exit_points(polytope, centres, closing)
    backward, _, ok_b = hull.exit_points(polytope, centres, -closing)
    assert ok_f.all() and ok_b.all()
    chord = np.linalg.norm(forward - backward, axis=1)
    widths = np.array([g.width for g in grasps])
    np.testing.assert_allclose(widths, chord, atol=1e-9)
    assert np.all(openings >= widths)
    contacts = np.stack([g.contacts for g in grasps])
    slack = contacts @ polytope.normals.T - polytope.offsets
    np.testing.assert_allclose(slack.max(axis=2), 0.0, atol=1e-9)  # contacts on the hull
    # only the 5 cm pair fits the hand: widths from 5 cm up to its 15° cone
    across = np.abs(closing @ pose[:3, 0])
    assert np.all(across > math.cos(MAX_ANGLE) - 1e-9)
    assert np.all(widths >= SIDES[0] - 3e-3) and np.all(widths <= SIDES[0] / math.cos(MAX_ANGLE) + 3e-3)
    hand = load_panda_hand()
    assert not table_collisions(hand, poses, openings, TABLE, UP).any()
    assert np.all(lowest_heights(poses, openings) >= TABLE_MARGIN)
    assert not hull.ConvexCollider(polytope, hand).collisions(poses, openings).any()
    assert not points_in_hand(hand, poses, openings, points, tolerance=0.0).any()


def test_hull_table_test_rejects_fingers_below_the_table(box_view) -> None:
    _, points = box_view
    polytope = hull.support_hull(points, TABLE, UP)
    surface, normals = hull.sample_polytope(polytope, 300, np.random.default_rng(0))
    candidates = pair_grasps(hull.polytope_pairs(polytope, surface, normals))
    hand = load_panda_hand()
    openings = grasp_openings(candidates.widths, hand)
    low = lowest_heights(candidates.poses, openings) < TABLE_MARGIN
    assert low.any()  # e.g. grasps spun so a finger points down, near the bottom
    np.testing.assert_array_equal(table_collisions(hand, candidates.poses, openings, TABLE, UP), low)
    grasps = hull.plan_hull_grasps(points, TABLE, UP, np.random.default_rng(0))  # same samples
    kept = {g.pose.tobytes() for g in grasps}
    assert kept and not any(p.tobytes() in kept for p in candidates.poses[low])
    high = PlannerSettings(table_margin=0.2)
    assert hull.plan_hull_grasps(points, TABLE, UP, np.random.default_rng(0), settings=high) == []


def test_convex_collider_is_exact_against_dense_samples(box_view) -> None:
    pose, _ = box_view
    hand = load_panda_hand()
    true_box = obb.SupportBox(pose[:3, 3], pose[:3, :3], SIDES)
    collider = hull.ConvexCollider(true_box.polytope(), hand)
    rng = np.random.default_rng(6)
    # random poses around the box, random openings
    q, r = np.linalg.qr(rng.normal(size=(300, 3, 3)))
    q *= np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1.0
    poses = np.broadcast_to(np.eye(4), (300, 4, 4)).copy()
    poses[:, :3, :3] = q
    poses[:, :3, 3] = pose[:3, 3] + rng.uniform(-0.12, 0.12, (300, 3))
    openings = rng.uniform(0.0, 0.08, 300)
    hit = collider.collisions(poses, openings)
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 26)] * 3, indexing="ij"), -1).reshape(-1, 3)
    solid = (grid * SIDES) @ pose[:3, :3].T + pose[:3, 3]  # the solid box on a 2–5 mm grid
    reference = points_in_hand(hand, poses, openings, solid, tolerance=0.0)
    assert hit.any() and (~hit).any()
    assert not np.any(reference & ~hit)  # no missed collision
    assert np.mean(hit & ~reference) < 0.05  # the grid misses only grazing contacts


def test_convex_collider_sees_containment_both_ways() -> None:
    hand = load_panda_hand()
    pose = np.eye(4)
    opening = np.array([0.06])
    # a 4 mm cube inside the palm: no surface crosses, the object is inside a link
    palm = hand.link_vertices(pose[None], opening)[0][0]
    inside_palm = obb.SupportBox(palm.mean(axis=0), np.eye(3), np.full(3, 0.004)).polytope()
    assert hull.ConvexCollider(inside_palm, hand).collisions(pose[None], opening).all()
    # a 1 m cube around the whole hand: every link is inside the object
    around = obb.SupportBox(np.zeros(3), np.eye(3), np.full(3, 1.0)).polytope()
    assert hull.ConvexCollider(around, hand).collisions(pose[None], opening).all()
    far = obb.SupportBox(np.array([1.0, 1.0, 1.0]), np.eye(3), np.full(3, 0.05)).polytope()
    assert not hull.ConvexCollider(far, hand).collisions(pose[None], opening).any()


# --- both -----------------------------------------------------------------------------------

PLANNERS = [obb.plan_obb_grasps, hull.plan_hull_grasps]


@pytest.mark.parametrize("planner", PLANNERS)
def test_an_object_wider_than_the_hand_every_way_has_no_grasp(planner) -> None:
    sides = np.full(3, 0.15)
    points = visible_box_points(sides, box_pose((0.5, 0.0), 0.15, 0.3), 2000, np.random.default_rng(7))
    assert planner(points, TABLE, UP, np.random.default_rng(0), viewpoint=EYE) == []


@pytest.mark.parametrize("planner", PLANNERS)
def test_planners_are_deterministic(planner, box_view) -> None:
    _, points = box_view
    noisy = points + np.random.default_rng(8).normal(0.0, 5e-4, points.shape)
    settings = PlannerSettings(max_grasps=30)
    first = planner(noisy, TABLE, UP, np.random.default_rng(5), viewpoint=EYE, settings=settings)
    again = planner(noisy, TABLE, UP, np.random.default_rng(5), viewpoint=EYE, settings=settings)
    assert len(first) == len(again) > 0 and len(first) <= 30
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.pose, b.pose)
        np.testing.assert_array_equal(a.contacts, b.contacts)
        assert (a.width, a.opening, a.score, a.quality) == (b.width, b.opening, b.score, b.quality)


@pytest.mark.parametrize("planner", PLANNERS)
def test_degenerate_views(planner) -> None:
    rng = np.random.default_rng(0)
    assert planner(np.zeros((2, 3)), TABLE, UP, rng) == []
    flat = np.column_stack([rng.uniform(0.4, 0.5, (50, 2)), np.zeros(50)])  # all on the table
    assert planner(flat, TABLE, UP, rng) == []
    with pytest.raises(ValueError, match="non-finite"):
        planner(np.full((10, 3), np.nan), TABLE, UP, rng)
    with pytest.raises(ValueError, match="table normal"):
        planner(flat + UP * 0.01, TABLE, np.zeros(3), rng)


@pytest.mark.parametrize("planner", PLANNERS)
def test_a_tilted_table_frame(planner, box_view) -> None:
    """Everything is relative to the given plane: rotating the whole scene rotates the grasps
    (exactly for the box; for the hull, whose samples follow qhull's face order and whose
    12 spins per pair start from a world axis (dsq.grasp.frames.perpendicular), the best
    grasps still approach within one 30° spin step's half of the turned normal)."""
    _, points = box_view
    angle = 0.3
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    ten = PlannerSettings(max_grasps=10)
    base = planner(points, TABLE, UP, np.random.default_rng(1), settings=ten)
    turned = planner(points @ rotation.T, TABLE, rotation @ UP, np.random.default_rng(1), settings=ten)
    assert len(base) == len(turned) == 10
    for a, b in zip(base, turned):
        if planner is obb.plan_obb_grasps:
            assert b.score == pytest.approx(a.score, abs=1e-9)
            assert b.width == pytest.approx(a.width, abs=1e-9)
            np.testing.assert_allclose(b.pose[:3, 2], rotation @ a.pose[:3, 2], atol=1e-9)
        assert -b.pose[:3, 2] @ (rotation @ UP) > math.cos(math.radians(15.0)) - 1e-6


def test_a_rendered_single_view_of_a_box_is_grasped_by_both() -> None:
    """The simulator's camera, noise and segmentation (dsq.sim.perception), as in the trials:
    both baselines find top-down grasps across the 5 cm side where ``raw`` finds none."""
    from dsq.shape.primitive import DSQ
    from dsq.sim import perception, scene
    from dsq.sim.collision import geometry_from_parts

    half = SIDES / 2
    box = DSQ.from_named(a1=half[0], a2=half[1], a3=half[2], e1=0.1, e2=0.1)
    pose = box_pose((0.5, 0.0), SIDES[2], 0.0)
    sim = scene.build_scene(geometry_from_parts([box]), object_pose=pose)
    camera = scene.camera_pose(sim)
    cloud, _ = perception.render_scene_cloud(sim, camera, rng=np.random.default_rng(0))
    points, plane = perception.segment_object(cloud, UP, 0, workspace=perception.table_workspace())
    table_point, table_normal = perception.table_point_normal(plane)
    for planner in PLANNERS:
        grasps = planner(points, table_point, table_normal, np.random.default_rng(0), viewpoint=camera[:3, 3])
        assert grasps and grasps[0].score > 0.99, planner.__name__
        assert abs(grasps[0].pose[:3, 1] @ pose[:3, 0]) > math.cos(MAX_ANGLE)
        assert SIDES[0] <= grasps[0].width <= SIDES[0] + 0.01
