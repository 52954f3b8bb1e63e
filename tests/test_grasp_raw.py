"""Tests for the ``raw`` baseline planner (dsq/grasp/raw.py): antipodal grasps on observed
points, without a shape estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsq.grasp import raw
from dsq.grasp.antipodal import MAX_ANGLE, MAX_WIDTH, MIN_WIDTH
from dsq.grasp.hand import load_panda_hand, table_collisions
from dsq.grasp.hand_points import points_in_hand
from dsq.grasp.planner import PlannerSettings
from dsq.shape.primitive import DSQ
from dsq.sim import perception, scene
from dsq.sim.collision import geometry_from_parts

#: A 5 × 6 × 8 cm box standing on the table (z = 0) at (0.5, 0, 0.04).
SIDES = np.array([0.05, 0.06, 0.08])
CENTRE = np.array([0.5, 0.0, 0.04])
UP = np.array([0.0, 0.0, 1.0])
TABLE = np.zeros(3)
ALL_FACES = [(axis, sign) for axis in range(3) for sign in (-1.0, 1.0)]


def box_points(
    count: int, rng: np.random.Generator, faces: list[tuple[int, float]] = ALL_FACES
) -> np.ndarray:
    """(count, 3) area-uniform samples of the given faces (axis, sign) of the box."""
    areas = np.array([np.prod(np.delete(SIDES, axis)) for axis, _ in faces])
    counts = rng.multinomial(count, areas / areas.sum())
    parts = []
    for (axis, sign), n in zip(faces, counts):
        p = rng.uniform(-0.5, 0.5, (n, 3)) * SIDES
        p[:, axis] = sign * SIDES[axis] / 2
        parts.append(p)
    return np.concatenate(parts) + CENTRE


@pytest.fixture(scope="module")
def full_box() -> np.ndarray:
    return box_points(4000, np.random.default_rng(0))


def test_normals_face_the_camera_or_point_outwards(full_box: np.ndarray) -> None:
    outward = raw.estimate_normals(full_box)
    assert np.all(np.einsum("ni,ni->n", outward, full_box - CENTRE) > 0)
    front = box_points(1500, np.random.default_rng(1), [(0, 1.0)])
    eye = np.array([1.2, 0.0, 0.6])
    towards = raw.estimate_normals(front, eye)
    assert np.all(np.einsum("ni,ni->n", towards, eye - front) > 0)
    np.testing.assert_allclose(towards, np.broadcast_to([1.0, 0.0, 0.0], towards.shape), atol=1e-6)


def naive_pairs(points: np.ndarray, normals: np.ndarray, samples: np.ndarray) -> list[tuple[int, int, float]]:
    """Reference for :func:`raw.observed_pairs`: loops over samples and partners."""
    floor = math.cos(MAX_ANGLE)
    out = []
    for i in samples:
        best = None
        for j in range(len(points)):
            offset = points[j] - points[i]
            dist = float(np.linalg.norm(offset))
            if not MIN_WIDTH <= dist <= MAX_WIDTH:
                continue
            c = offset / dist
            cos_p, cos_q = -normals[i] @ c, normals[j] @ c
            if cos_p >= floor and cos_q >= floor and normals[i] @ normals[j] <= -floor:
                quality = min(cos_p, cos_q)
                if best is None or quality > best[2]:
                    best = (int(i), j, quality)
        if best is not None:
            out.append(best)
    return out


def test_observed_pairs_match_the_naive_reference() -> None:
    rng = np.random.default_rng(2)
    points = box_points(300, rng) + rng.normal(0, 1e-3, (300, 3))
    normals = raw.estimate_normals(points)
    samples = rng.choice(300, 60, replace=False)
    pairs = raw.observed_pairs(points, normals, samples)
    expected = naive_pairs(points, normals, samples)
    assert len(expected) > 10 and len(pairs) == len(expected)
    index = {tuple(p): k for k, p in enumerate(points)}
    got = [(index[tuple(a)], index[tuple(b)], q) for a, b, q in zip(pairs.first, pairs.second, pairs.quality)]
    for (i, j, q), (ei, ej, eq) in zip(got, expected):
        assert (i, j) == (ei, ej) and q == pytest.approx(eq, abs=1e-12)
    np.testing.assert_allclose(pairs.widths, np.linalg.norm(pairs.second - pairs.first, axis=1))


def test_a_fully_seen_box_is_grasped_across_opposite_faces(full_box: np.ndarray) -> None:
    grasps = raw.plan_raw_grasps(full_box, TABLE, UP, np.random.default_rng(0))
    assert len(grasps) > 20
    hand = load_panda_hand()
    poses = np.stack([g.pose for g in grasps])
    openings = np.array([g.opening for g in grasps])
    assert not table_collisions(hand, poses, openings, TABLE, UP).any()
    assert not points_in_hand(hand, poses, openings, full_box, raw.POINT_TOLERANCE).any()
    scores = np.array([g.score for g in grasps])
    assert np.all(np.diff(scores) <= 0) and scores[0] > 0.99  # top-down first
    for g in grasps:
        closing = g.pose[:3, 1]
        axis = int(np.argmax(np.abs(closing)))
        assert axis in (0, 1)  # the 8 cm height is wider than the hand
        local = g.contacts - CENTRE
        # one contact on each of two opposite faces ...
        np.testing.assert_allclose(np.abs(local[:, axis]), SIDES[axis] / 2, atol=1e-12)
        assert local[0, axis] * local[1, axis] < 0
        # ... so the width across them is the side, up to the 15° cone of the contact line
        assert g.width * abs(closing[axis]) == pytest.approx(SIDES[axis], abs=1e-12)
        assert SIDES[axis] <= g.width + 1e-12 <= SIDES[axis] / math.cos(MAX_ANGLE) + 1e-12
        np.testing.assert_allclose(g.pose[:3, 3], g.contacts.mean(axis=0), atol=1e-12)
        assert g.quality >= math.cos(MAX_ANGLE)


def test_a_one_sided_view_gives_no_pair_across_the_unseen_depth() -> None:
    rng = np.random.default_rng(4)
    eye = np.array([1.2, 0.0, 0.6])
    front = box_points(1500, rng, [(0, 1.0)])
    assert raw.plan_raw_grasps(front, TABLE, UP, np.random.default_rng(0), viewpoint=eye) == []
    corner = box_points(3000, rng, [(0, 1.0), (1, 1.0), (2, 1.0)])  # front, side and top
    normals = raw.estimate_normals(corner, np.array([1.2, 0.6, 0.6]))
    assert len(raw.observed_pairs(corner, normals, np.arange(len(corner)))) == 0


def test_a_rendered_single_view_of_a_box_has_no_raw_grasp() -> None:
    half = SIDES / 2
    box = DSQ.from_named(a1=half[0], a2=half[1], a3=half[2], e1=0.1, e2=0.1)
    pose = np.eye(4)
    pose[:3, 3] = CENTRE
    sim = scene.build_scene(geometry_from_parts([box]), object_pose=pose)
    camera = scene.camera_pose(sim)
    cloud, _ = perception.render_scene_cloud(sim, camera, rng=np.random.default_rng(0))
    points, plane = perception.segment_object(cloud, UP, 0, workspace=perception.table_workspace())
    assert len(points) > 1000
    table_point, table_normal = perception.table_point_normal(plane)
    np.testing.assert_allclose(table_point, 0.0, atol=1e-3)
    grasps = raw.plan_raw_grasps(points, table_point, table_normal, np.random.default_rng(0), camera[:3, 3])
    assert grasps == []


def test_raw_grasps_are_deterministic(full_box: np.ndarray) -> None:
    settings = PlannerSettings(max_grasps=50)
    first = raw.plan_raw_grasps(full_box, TABLE, UP, np.random.default_rng(5), settings=settings)
    again = raw.plan_raw_grasps(full_box, TABLE, UP, np.random.default_rng(5), settings=settings)
    assert len(first) == 50 == len(again)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.pose, b.pose)
        assert (a.width, a.score, a.quality) == (b.width, b.score, b.quality)


def test_degenerate_inputs() -> None:
    rng = np.random.default_rng(0)
    assert raw.plan_raw_grasps(np.zeros((2, 3)), TABLE, UP, rng) == []
    with pytest.raises(ValueError, match="non-finite"):
        raw.plan_raw_grasps(np.full((10, 3), np.nan), TABLE, UP, rng)
    with pytest.raises(ValueError, match="table normal"):
        raw.plan_raw_grasps(box_points(100, rng), TABLE, np.zeros(3), rng)
