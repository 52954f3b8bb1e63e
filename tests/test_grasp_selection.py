"""Ranking and the whole planner: top-down first, quality breaks ties, results are
collision-free and feasible, too-wide objects get nothing, and planning is fast."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from dsq.grasp.hand import ObjectCollider, load_panda_hand, table_collisions
from dsq.grasp.planner import grasp_scores, rank, unit
from dsq.grasp.selection import plan_grasps
from dsq.shape.primitive import DSQ
from tests.conftest import SIDE, TOP_DOWN, box_on_table, rigid


def test_top_down_ranks_above_side_at_equal_quality() -> None:
    poses = np.stack([rigid(SIDE, [0, 0, 0]), rigid(TOP_DOWN, [0, 0, 0])])
    scores = grasp_scores(poses, np.array([0.99, 0.99]), [0, 0, 1])
    assert scores[1] > scores[0]
    assert list(rank(scores)) == [1, 0]
    floor = math.cos(math.radians(15))
    assert scores[1] == pytest.approx(1.0 + 0.01 * (0.99 - floor) / (1 - floor))
    assert scores[0] == pytest.approx(0.01 * (0.99 - floor) / (1 - floor))


def test_quality_breaks_ties_but_does_not_beat_top_down() -> None:
    c, s = math.cos(math.radians(45)), math.sin(math.radians(45))
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    poses = np.stack([
        rigid(TOP_DOWN, [0, 0, 0]),                        # top-down, poorer contacts
        rigid(TOP_DOWN, [0, 0, 0]),                        # top-down, better contacts
        rigid(tilt @ TOP_DOWN, [0, 0, 0]),                 # tilted 45°, perfect contacts
    ])
    scores = grasp_scores(poses, np.array([0.97, 0.999, 1.0]), [0, 0, 1])
    assert list(rank(scores)) == [1, 0, 2]
    # The table normal defines "down": on a wall (normal +y) a grasp approaching along −y wins.
    into_wall = SIDE @ np.diag([-1, 1, -1])  # approach −y, still a proper rotation
    wall = grasp_scores(
        np.stack([rigid(TOP_DOWN, [0, 0, 0]), rigid(into_wall, [0, 0, 0])]), np.array([1.0, 1.0]), [0, 2, 0]
    )
    assert list(rank(wall)) == [1, 0]
    with pytest.raises(ValueError):
        unit(np.zeros(3))


def test_plan_on_a_small_box_is_top_down_and_collision_free() -> None:
    box = box_on_table(0.04, 0.05, 0.06)
    hand = load_panda_hand()
    grasps = plan_grasps([box], [0, 0, 0], [0, 0, 1], np.random.default_rng(0))
    assert len(grasps) > 0
    scores = np.array([g.score for g in grasps])
    assert np.all(np.diff(scores) <= 0)  # best first
    best = grasps[0]
    assert best.pose[:3, 2] @ [0, 0, -1] > math.cos(math.radians(16))  # within the 30° spin step
    poses = np.stack([g.pose for g in grasps])
    openings = np.array([g.opening for g in grasps])
    assert not ObjectCollider([box], hand).collisions(poses, openings).any()
    assert not table_collisions(hand, poses, openings, [0, 0, 0], [0, 0, 1]).any()
    widths = np.array([g.width for g in grasps])
    # Across the 4 or the 5 cm side; the 6 cm height would put a finger under the table.
    assert np.all(np.minimum(np.abs(widths - 0.04), np.abs(widths - 0.05)) < 2e-3)
    assert set(best.to_json()) == {"pose", "width", "score"}


def test_no_grasp_on_a_box_wider_than_the_hand() -> None:
    rng = np.random.default_rng(1)
    assert plan_grasps([box_on_table(0.09, 0.1, 0.12)], [0, 0, 0], [0, 0, 1], rng) == []
    # A tall block one side of which fits: every grasp closes across that side.
    grasps = plan_grasps([box_on_table(0.09, 0.05, 0.12)], [0, 0, 0], [0, 0, 1], rng)
    assert grasps and all(abs(g.width - 0.05) < 2e-3 for g in grasps)
    assert all(abs(g.pose[:3, 1] @ [0, 1, 0]) > math.cos(math.radians(15)) for g in grasps)


def test_flat_object_on_the_table_only_gets_grasps_above_it() -> None:
    """A 3 cm high slab 9 cm wide: the only fitting width is the height, whose lower contact
    is on the table, so the fingers would go through it; nothing is returned."""
    slab = box_on_table(0.09, 0.09, 0.03)
    assert plan_grasps([slab], [0, 0, 0], [0, 0, 1], np.random.default_rng(2)) == []


def test_planning_time_per_object() -> None:
    """A three-part object (bottle-like: body, shoulder, neck), after a warm-up. The target
    is 200 ms on one core; the assertion leaves room for a loaded test machine."""
    body = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.05]), a1=0.035, a2=0.035, a3=0.05, e1=0.1, e2=1.0)
    shoulder = DSQ.from_named(
        pose=rigid(np.eye(3), [0, 0, 0.115]), a1=0.0225, a2=0.0225, a3=0.018, e1=0.1, e2=1.0, k=-0.55
    )
    neck = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.15]), a1=0.012, a2=0.012, a3=0.025, e1=0.1, e2=1.0)
    parts = [body, shoulder, neck]
    plan_grasps(parts, [0, 0, 0], [0, 0, 1], np.random.default_rng(0))
    times = []
    for seed in range(3):
        began = time.perf_counter()
        grasps = plan_grasps(parts, [0, 0, 0], [0, 0, 1], np.random.default_rng(seed))
        times.append(time.perf_counter() - began)
        assert grasps
    assert min(times) < 0.6


def test_the_observed_points_stay_out_of_the_hand() -> None:
    """An estimate 1 cm narrower than the box the camera saw: without the observed points its
    grasps close the fingers through the seen faces; with them, every grasp keeps the seen
    points out of the hand (deeper than the tolerance), and points the hand never meets change
    nothing."""
    from dsq.grasp.hand import grasp_openings
    from dsq.grasp.hand_points import POINT_TOLERANCE, points_in_hand
    from dsq.grasp.planner import PlannerSettings

    rng = np.random.default_rng(0)
    seen = rng.uniform([-0.025, -0.02, 0.0], [0.025, 0.02, 0.06], (3000, 3))
    seen[:, 0] = np.where(seen[:, 0] < 0, -0.025, 0.025)  # the box's two 5 cm-apart side faces
    narrow = box_on_table(0.04, 0.04, 0.06)  # the estimate: 4 × 4 × 6 cm
    settings = PlannerSettings(max_grasps=20)
    hand = load_panda_hand()

    def touching(grasps: list) -> np.ndarray:
        poses = np.stack([g.pose for g in grasps])
        return points_in_hand(hand, poses, grasp_openings(np.array([g.width for g in grasps]), hand), seen,
                              POINT_TOLERANCE)

    blind = plan_grasps([narrow], [0, 0, 0], [0, 0, 1], np.random.default_rng(1), settings)
    careful = plan_grasps([narrow], [0, 0, 0], [0, 0, 1], np.random.default_rng(1), settings, observed=seen)
    assert touching(blind).any() and careful and not touching(careful).any()
    far = plan_grasps([narrow], [0, 0, 0], [0, 0, 1], np.random.default_rng(1), settings, observed=seen + [1.0, 0, 0])
    assert [g.score for g in far] == [g.score for g in blind]
    np.testing.assert_array_equal(np.stack([g.pose for g in far]), np.stack([g.pose for g in blind]))
