"""The planner skeleton (dsq/grasp/planner.py): PlannerSettings' defaults and checks, and
:func:`plan` with a toy geometry (ranking, the table, cheap and exact tests, ``max_checked``
and ``max_grasps``); and that the settings reach the four planners."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dsq.grasp import hull, obb, raw, selection
from dsq.grasp.antipodal import MAX_ANGLE, MAX_WIDTH, MIN_WIDTH, ROTATIONS, GraspCandidates
from dsq.grasp.hand import CLEARANCE, TABLE_MARGIN, PandaHand, load_panda_hand
from dsq.grasp.planner import (
    TIE_WEIGHT,
    PlannerGeometry,
    PlannerSettings,
    Proposal,
    first_passing,
    grasp_scores,
    plan,
)
from tests.conftest import TOP_DOWN, box_on_table, rigid

UP = np.array([0.0, 0.0, 1.0])
#: The toy's table, far below its candidates (only the one placed under it reaches it).
FLOOR = np.array([0.0, 0.0, -1.0])


# --- PlannerSettings ------------------------------------------------------------------------


def test_defaults_are_the_planners_constants() -> None:
    settings = PlannerSettings()
    assert (settings.samples, settings.max_checked, settings.max_grasps) == (300, 200, None)
    assert settings.rotations == ROTATIONS == 12
    assert (settings.max_angle, settings.min_width, settings.max_width) == (MAX_ANGLE, MIN_WIDTH, MAX_WIDTH)
    assert (settings.clearance, settings.table_margin, settings.tie_weight) == (CLEARANCE, TABLE_MARGIN, TIE_WEIGHT)
    assert settings.standoff == 0.0  # the thesis's planner; the trials take grasp.standoff_mm
    assert (settings.ranking, settings.part_floor, settings.sample_floor) == ("top_down", None, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.samples = 10  # type: ignore[misc]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"samples": 0}, "samples must be an integer >= 1"),
        ({"samples": -5}, "samples must be an integer >= 1"),
        ({"samples": 2.5}, "samples must be an integer >= 1"),
        ({"max_checked": 0}, "max_checked must be an integer >= 1"),
        ({"rotations": 0}, "rotations must be an integer >= 1"),
        ({"max_grasps": 0}, "max_grasps must be an integer >= 1 or None"),
        ({"max_angle": 0.0}, "max_angle must be in"),
        ({"max_angle": math.pi / 2}, "max_angle must be in"),
        ({"min_width": 0.08, "max_width": 0.05}, "min_width <= max_width"),
        ({"clearance": -0.001}, "clearance and tie_weight must be >= 0"),
        ({"table_margin": float("nan")}, "table_margin must be a finite number"),
    ],
)
def test_settings_reject_bad_values(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PlannerSettings(**change)


def test_plan_wants_settings_not_a_sample_count() -> None:
    with pytest.raises(TypeError, match="PlannerSettings"):
        plan(Toy(np.zeros(1)), FLOOR, UP, np.random.default_rng(0), 300)  # type: ignore[arg-type]


# --- the skeleton with a toy geometry -------------------------------------------------------


class Toy(PlannerGeometry):
    """Top-down grasps tilted by ``tilts`` (g,) rad about x (score cos tilt + tie weight, as
    quality is 1) at heights ``z`` (g,), candidate i at x = i / 2 m (so a pose tells its
    index); the cheap test rejects the indices in ``cheap``, the exact test those in
    ``exact``. Records the indices each test was asked about."""

    def __init__(self, tilts: np.ndarray, z: np.ndarray | None = None, cheap: frozenset[int] = frozenset(),
                 exact: frozenset[int] = frozenset()) -> None:
        self.tilts = np.asarray(tilts, dtype=np.float64)
        self.z = np.zeros(len(self.tilts)) if z is None else np.asarray(z, dtype=np.float64)
        self.cheap, self.exact = list(cheap), list(exact)
        self.points = np.full((4, 3), 7.0)
        self.cheap_calls: list[np.ndarray] = []
        self.exact_calls: list[np.ndarray] = []

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        poses = []
        for i, (tilt, z) in enumerate(zip(self.tilts, self.z)):
            c, s = math.cos(tilt), math.sin(tilt)
            turn = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
            poses.append(rigid(turn @ TOP_DOWN, [0.5 * i, 0.0, z]))
        g = len(poses)
        candidates = GraspCandidates(np.stack(poses), np.full(g, 0.03), np.ones(g), np.zeros((g, 2, 3)),
                                     np.arange(g))
        return Proposal(candidates, self.points)

    def cheap_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray,
                         points: np.ndarray) -> np.ndarray:
        assert points is self.points
        self.cheap_calls.append(index_of(poses))
        return np.isin(self.cheap_calls[-1], self.cheap)

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        self.exact_calls.append(index_of(poses))
        return np.isin(self.exact_calls[-1], self.exact)


def index_of(poses: np.ndarray) -> np.ndarray:
    """(g,) the :class:`Toy` candidate index of each pose (g, 4, 4)."""
    return np.rint(np.asarray(poses)[:, 0, 3] / 0.5).astype(np.int64)


def tilted(count: int, seed: int = 0) -> np.ndarray:
    """``count`` distinct tilts in [0, 80°), shuffled (so that proposal order is not rank)."""
    return np.random.default_rng(seed).permutation(np.linspace(0.0, math.radians(80.0), count, endpoint=False))


def indices(grasps: list) -> list[int]:
    return [int(i) for i in index_of(np.stack([g.pose for g in grasps]))] if grasps else []


def test_grasps_are_ranked_by_score_and_filtered_by_the_tests() -> None:
    tilts = tilted(12)
    z = np.zeros(12)
    z[int(np.argmin(tilts))] = -1.05  # the best-scoring one is under the table
    toy = Toy(tilts, z, cheap=frozenset({1, 5}), exact=frozenset({2, 7}))
    grasps = plan(toy, FLOOR, UP, np.random.default_rng(0))
    kept = indices(grasps)
    under = int(np.argmin(tilts))
    expected = [int(i) for i in np.argsort(-np.cos(tilts), kind="stable") if i not in {1, 5, 2, 7, under}]
    assert kept == expected
    scores = np.array([g.score for g in grasps])
    assert np.all(np.diff(scores) < 0)
    np.testing.assert_allclose(scores, np.cos(tilts[kept]) + TIE_WEIGHT, atol=1e-12)
    np.testing.assert_allclose(scores, grasp_scores(np.stack([g.pose for g in grasps]), np.ones(len(kept)), UP))
    assert all(g.opening == pytest.approx(0.03 + CLEARANCE) for g in grasps)
    # the cheap test never sees the one under the table, the exact test only cheap passes
    assert under not in np.concatenate(toy.cheap_calls)
    assert not {1, 5} & set(np.concatenate(toy.exact_calls))
    assert len(toy.exact_calls) == 1


def test_max_checked_bounds_the_exact_test_and_max_grasps_cuts() -> None:
    tilts = tilted(30, seed=1)
    best_first = [int(i) for i in np.argsort(-np.cos(tilts), kind="stable")]
    toy = Toy(tilts, cheap=frozenset({best_first[0]}), exact=frozenset({best_first[2]}))
    grasps = plan(toy, FLOOR, UP, np.random.default_rng(0), PlannerSettings(max_checked=5))
    # the first 5 that pass the cheap test reach the exact test, chunk by chunk (2 · 5)
    assert list(toy.exact_calls[0]) == best_first[1:6]
    assert [len(c) for c in toy.cheap_calls] == [10]
    assert indices(grasps) == [best_first[1], *best_first[3:6]]
    every = plan(Toy(tilts), FLOOR, UP, np.random.default_rng(0))
    cut = plan(Toy(tilts), FLOOR, UP, np.random.default_rng(0), PlannerSettings(max_grasps=4))
    assert len(every) == 30 and len(cut) == 4
    for a, b in zip(cut, every):
        np.testing.assert_array_equal(a.pose, b.pose)
        assert a.score == b.score


def test_with_max_grasps_the_exact_test_stops_once_enough_are_free() -> None:
    tilts = tilted(40, seed=2)
    best_first = [int(i) for i in np.argsort(-np.cos(tilts), kind="stable")]
    blocked = frozenset(best_first[1:8:2])  # 4 of the first 8 collide
    settings = PlannerSettings(max_grasps=3)
    lazy_toy = Toy(tilts, exact=blocked)
    lazy = plan(lazy_toy, FLOOR, UP, np.random.default_rng(0), settings)
    everything = plan(Toy(tilts, exact=blocked), FLOOR, UP, np.random.default_rng(0))
    # the same grasps as testing every candidate and cutting ...
    assert indices(lazy) == indices(everything)[:3] == [best_first[0], best_first[2], best_first[4]]
    # ... from one chunk of 2 · max_grasps tests instead of all 40
    assert [len(c) for c in lazy_toy.exact_calls] == [6]
    # a chunk that leaves too few free grasps is followed by the next one
    crowded_toy = Toy(tilts, exact=frozenset(best_first[:5]))
    crowded = plan(crowded_toy, FLOOR, UP, np.random.default_rng(0), settings)
    assert indices(crowded) == best_first[5:8]
    assert [len(c) for c in crowded_toy.exact_calls] == [6, 6]


def test_a_geometry_builds_its_collider_once_per_hand() -> None:
    toy = Toy(np.zeros(1))
    built: list[int] = []

    def build() -> object:
        built.append(1)
        return object()

    hand, other = load_panda_hand(), object()
    first = toy.cached_collider(hand, build)
    assert toy.cached_collider(hand, build) is first and len(built) == 1
    assert toy.cached_collider(other, build) is not first and len(built) == 2


def test_equal_scores_keep_the_proposal_order_and_nothing_proposed_is_nothing() -> None:
    toy = Toy(np.zeros(3))
    assert indices(plan(toy, FLOOR, UP, np.random.default_rng(0))) == [0, 1, 2]

    class Nothing(PlannerGeometry):
        def propose(self, rng, settings, hand) -> Proposal:
            return Proposal.empty()

        def exact_collisions(self, hand, poses, openings) -> np.ndarray:
            raise AssertionError("no exact test without candidates")

    assert plan(Nothing(), FLOOR, UP, np.random.default_rng(0)) == []
    with pytest.raises(TypeError):
        PlannerGeometry()  # type: ignore[abstract]


def test_first_passing_walks_in_chunks_and_stops_early() -> None:
    calls = []

    def even(chunk: np.ndarray) -> np.ndarray:
        calls.append(chunk.copy())
        return chunk % 2 == 0

    order = np.arange(100)[::-1]
    np.testing.assert_array_equal(first_passing(order, even, 8), [98, 96, 94, 92, 90, 88, 86, 84])
    assert [len(c) for c in calls] == [16]
    assert len(first_passing(order, lambda c: c < 3, 5)) == 3  # fewer pass: all of them


# --- the settings reach every planner -------------------------------------------------------


def box_cloud(count: int, seed: int) -> np.ndarray:
    """(count, 3) points on the surface of a 5 × 6 × 8 cm box standing on z = 0."""
    rng = np.random.default_rng(seed)
    sides = np.array([0.05, 0.06, 0.08])
    points = rng.uniform(-0.5, 0.5, (count, 3)) * sides
    axis = rng.integers(0, 3, count)
    points[np.arange(count), axis] = np.sign(rng.uniform(-1, 1, count)) * 0.5 * sides[axis]
    return points + [0.5, 0.0, 0.04]


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return box_cloud(2000, 0)


def test_samples_reach_the_hull_and_raw_planners(cloud: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, list[int]] = {"hull": [], "raw": [], "dsq": []}
    sample_polytope, observed_pairs = hull.sample_polytope, raw.observed_pairs
    union_samples = selection.union_surface_samples

    def hull_spy(polytope, count, rng):
        seen["hull"].append(count)
        return sample_polytope(polytope, count, rng)

    def raw_spy(points, normals, samples, *args):
        seen["raw"].append(len(samples))
        return observed_pairs(points, normals, samples, *args)

    def dsq_spy(dsqs, count, rng, **kwargs):
        seen["dsq"].append(count)
        return union_samples(dsqs, count, rng, **kwargs)

    monkeypatch.setattr(hull, "sample_polytope", hull_spy)
    monkeypatch.setattr(raw, "observed_pairs", raw_spy)
    monkeypatch.setattr(selection, "union_surface_samples", dsq_spy)
    results = {}
    for samples in (40, 300):
        settings = PlannerSettings(samples=samples, max_checked=1000)
        results[samples] = (
            hull.plan_hull_grasps(cloud, np.zeros(3), UP, np.random.default_rng(0), settings=settings),
            raw.plan_raw_grasps(cloud, np.zeros(3), UP, np.random.default_rng(0), settings=settings),
        )
        selection.plan_grasps([box_on_table(0.05, 0.06, 0.08)], np.zeros(3), UP, np.random.default_rng(0),
                              PlannerSettings(samples=samples, max_checked=5))
    assert seen == {"hull": [40, 300], "raw": [40, 300], "dsq": [40, 300]}
    for few, many in zip(results[40], results[300]):
        assert 0 < len(few) < len(many)


def test_settings_reach_the_box_planner_which_ignores_samples(cloud: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    base = obb.plan_obb_grasps(cloud, np.zeros(3), UP, rng)
    assert len(base) > 4
    few = obb.plan_obb_grasps(cloud, np.zeros(3), UP, rng, settings=PlannerSettings(samples=1, rotations=1))
    assert [g.pose.tobytes() for g in few] == [g.pose.tobytes() for g in base]
    cut = obb.plan_obb_grasps(cloud, np.zeros(3), UP, rng, settings=PlannerSettings(max_grasps=2))
    assert [g.score for g in cut] == [g.score for g in base[:2]]
    # the box is 5 × 6 cm: with min_width above 5 cm only the 6 cm closing is left
    wide = obb.plan_obb_grasps(cloud, np.zeros(3), UP, rng, settings=PlannerSettings(min_width=0.055))
    assert wide and all(g.width > 0.055 for g in wide) and any(g.width < 0.055 for g in base)


def test_the_default_hand_is_the_panda(cloud: np.ndarray) -> None:
    hand = load_panda_hand()
    rng = np.random.default_rng(3)
    a = hull.plan_hull_grasps(cloud, np.zeros(3), UP, rng, settings=PlannerSettings(max_grasps=5))
    b = hull.plan_hull_grasps(cloud, np.zeros(3), UP, np.random.default_rng(3),
                              settings=PlannerSettings(max_grasps=5), hand=hand)
    assert [g.pose.tobytes() for g in a] == [g.pose.tobytes() for g in b]


# --- standoff from the table ----------------------------------------------------------------


def _top_down_at(heights: list[float]) -> GraspCandidates:
    """Top-down candidates (contacts 3 cm apart along x) with gripper origins at ``heights``."""
    g = len(heights)
    poses = np.stack([rigid(TOP_DOWN, [0.3 * i, 0.0, z]) for i, z in enumerate(heights)])
    contacts = np.stack([[[0.3 * i - 0.015, 0.0, z], [0.3 * i + 0.015, 0.0, z]] for i, z in enumerate(heights)])
    return GraspCandidates(poses, np.full(g, 0.03), np.ones(g), contacts, np.arange(g))


def test_back_off_lifts_by_the_least_that_clears_the_table() -> None:
    from dsq.grasp.hand import lowest_heights, table_collisions
    from dsq.grasp.planner import MAX_STANDOFF, back_off

    hand = load_panda_hand()
    table = np.zeros(3)
    openings = np.full(3, 0.035)
    alone = lowest_heights(hand, _top_down_at([0.1]).poses, openings[:1], table, UP)[0] - 0.1  # fingertip below origin
    # origin 2 mm too low; 10 mm too low (beyond the standoff); high enough already
    heights = [TABLE_MARGIN - alone - 0.002, TABLE_MARGIN - alone - 0.010, 0.05]
    candidates = _top_down_at(heights)
    assert table_collisions(hand, candidates.poses, openings, table, UP).tolist() == [True, True, False]
    moved = back_off(candidates, openings, hand, table, UP, TABLE_MARGIN, MAX_STANDOFF)
    assert table_collisions(hand, moved.poses, openings, table, UP).tolist() == [False, True, False]
    np.testing.assert_allclose(moved.poses[0, :3, 3] - candidates.poses[0, :3, 3], [0.0, 0.0, 0.002], atol=1e-8)
    np.testing.assert_array_equal(moved.poses[1:], candidates.poses[1:])
    np.testing.assert_array_equal(moved.contacts, candidates.contacts)  # the same contacts, nearer the fingertips
    np.testing.assert_allclose(lowest_heights(hand, moved.poses[:1], openings[:1], table, UP), TABLE_MARGIN, atol=1e-8)
    assert back_off(candidates, openings, hand, table, UP, TABLE_MARGIN, 0.0) is candidates


def test_back_off_along_a_tilted_approach_and_never_for_a_level_one() -> None:
    from dsq.grasp.hand import lowest_heights
    from dsq.grasp.planner import back_off

    hand = load_panda_hand()
    tilt = math.radians(40.0)
    turn = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(tilt), -math.sin(tilt)], [0.0, math.sin(tilt), math.cos(tilt)]])
    level = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # approach along +y
    poses = np.stack([rigid(turn @ TOP_DOWN, [0.0, 0.0, 0.0]), rigid(level, [0.5, 0.0, 0.0])])
    openings = np.full(2, 0.035)
    low = lowest_heights(hand, poses, openings, np.zeros(3), UP)
    table = np.array([0.0, 0.0, low[0] - TABLE_MARGIN + 0.001])  # the tilted hand 1 mm too low
    candidates = GraspCandidates(poses, np.full(2, 0.03), np.ones(2), np.zeros((2, 2, 3)), np.arange(2))
    moved = back_off(candidates, openings, hand, table, UP, TABLE_MARGIN, 0.004)
    shift = candidates.poses[0, :3, 3] - moved.poses[0, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(shift), 0.001 / math.cos(tilt), rtol=1e-6)  # along the approach
    np.testing.assert_allclose(shift / np.linalg.norm(shift), poses[0, :3, 2], atol=1e-9)
    np.testing.assert_array_equal(moved.poses[1], candidates.poses[1])


def test_a_flat_block_is_grasped_with_a_standoff() -> None:
    """SDSFN's estimate of a Jenga block lying flat in the household trials: 26 × 17 × 74 mm,
    its cross-section rounded (e2 0.8), so that its antipodal contacts across the 26 mm sit
    near mid-height, 8.5 mm up, where the fingertips reach into the table. Backing off up to
    the standoff grasps it, with the contacts still on the pads."""
    from dsq.grasp.hand import lowest_heights
    from dsq.grasp.planner import MAX_STANDOFF
    from dsq.shape.primitive import DSQ

    lying = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # its long z axis along y
    block = DSQ.from_named(pose=rigid(lying, [0.0, 0.0, 0.0085]), a1=0.013, a2=0.0085, a3=0.037, e1=0.3, e2=0.8)

    def grasps(standoff: float) -> list:
        settings = PlannerSettings(max_grasps=12, standoff=standoff, ranking="weight_aware")
        return selection.plan_grasps([block], np.zeros(3), UP, np.random.default_rng(0), settings=settings)

    without, withit = grasps(0.0), grasps(MAX_STANDOFF)
    assert len(without) <= 2 and len(withit) == 12
    hand = load_panda_hand()
    poses = np.stack([g.pose for g in withit])
    assert np.all(lowest_heights(hand, poses, np.array([g.opening for g in withit]), np.zeros(3), UP) >= TABLE_MARGIN)
    for grasp in withit:  # the contacts' midpoint lies at most the standoff ahead of the pads' middle
        ahead = (grasp.contacts.mean(axis=0) - grasp.pose[:3, 3]) @ grasp.pose[:3, 2]
        assert -1e-9 <= ahead <= MAX_STANDOFF + 1e-9


def test_standoff_is_checked() -> None:
    with pytest.raises(ValueError, match="standoff must be in"):
        PlannerSettings(standoff=-0.001)
    with pytest.raises(ValueError, match="standoff must be in"):
        PlannerSettings(standoff=0.02)


def test_the_tabletop_settings_back_off_and_take_the_ranking() -> None:
    from dsq.grasp.planner import DEFAULT_RANKING, MAX_STANDOFF, tabletop_settings

    settings = tabletop_settings(12)
    assert (settings.max_grasps, settings.samples, settings.standoff, settings.ranking) == \
        (12, 300, MAX_STANDOFF, DEFAULT_RANKING)
    assert tabletop_settings(None, 200, "weight_aware").ranking == "weight_aware"
    with pytest.raises(ValueError, match="ranking must be one of"):
        tabletop_settings(5, ranking="heaviest")
