"""The rankings of dsq/grasp/planner.py: ``top_down`` as before, the weight-aware terms in closed
form (the gravity torque about the closing axis, the lever to the centre of mass, the
demotion of grasps the pads cannot hold), the planner's grip assumptions against the
simulator's, the per-part sample floor (dsq/grasp/antipodal.py) and the planning time."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from dsq.grasp.antipodal import GraspCandidates, part_counts, union_surface_samples
from dsq.grasp.hand import PandaHand
from dsq.grasp.mass import MassProperties
from dsq.grasp.planner import (
    DEFAULT_RANKING,
    DEMOTION,
    DENSITY,
    GRAVITY,
    RANKINGS,
    TIE_WEIGHT,
    WEIGHT_PART_FLOOR,
    HeavyObjectWarning,
    PlannerGeometry,
    PlannerSettings,
    Proposal,
    grasp_scores,
    lift_load,
    plan,
    score_candidates,
    torsional_capacity,
    weight_terms,
)
from dsq.grasp.selection import UnionGeometry, plan_grasps
from dsq.shape.primitive import DSQ
from tests.conftest import SIDE, TOP_DOWN, rigid

UP = np.array([0.0, 0.0, 1.0])
FLOOR = np.array([0.0, 0.0, -1.0])
#: Top-down, closing along world y.
ACROSS = np.column_stack([np.cross([0, 1.0, 0], [0, 0, -1.0]), [0, 1.0, 0], [0, 0, -1.0]])


def candidates(poses: list[np.ndarray], quality: list[float] | None = None, width: float = 0.03) -> GraspCandidates:
    """Candidates at ``poses`` with contacts ±width/2 along each pose's y about its origin."""
    poses_ = np.stack(poses)
    y, o = poses_[:, :3, 1], poses_[:, :3, 3]
    contacts = np.stack([o - 0.5 * width * y, o + 0.5 * width * y], axis=1)
    g = len(poses_)
    q = np.ones(g) if quality is None else np.asarray(quality, dtype=np.float64)
    return GraspCandidates(poses_, np.full(g, width), q, contacts, np.arange(g))


def rod(mass: float, length: float = 0.3, density: float = DENSITY) -> MassProperties:
    """A horizontal rod along x centred at the origin, of ``mass`` kg at ``density``."""
    return MassProperties(mass / density, np.zeros(3), 0.5 * length)


# --- the planner's assumptions are the simulator's -------------------------------------------


def test_the_grip_assumptions_are_the_trials_physics() -> None:
    from dsq.sim import physics

    settings = PlannerSettings()
    assert settings.grip_force == physics.GRIP_FORCE
    assert settings.pad_friction == physics.SLIDING_FRICTION
    assert settings.pad_radius == physics.FINGER_PAD_RADIUS
    capacity = 2.0 * physics.GRIP_FORCE * physics.torsional_friction(physics.SLIDING_FRICTION)
    assert torsional_capacity(settings) == pytest.approx(capacity)
    assert torsional_capacity(settings) == pytest.approx(2 * 70 * 2 / 3 * 0.5 * 0.008)  # 0.373 N·m
    # The lift: 70 N of sliding friction against the weight; 1 at 7.14 kg.
    assert lift_load(70.0 / GRAVITY, settings) == pytest.approx(1.0)


def test_the_ranking_settings() -> None:
    settings = PlannerSettings()
    assert settings.ranking == DEFAULT_RANKING == "top_down"
    assert RANKINGS == ("top_down", "weight_aware", "torque_only")
    # The params' choices (the schema imports nothing heavy, so it keeps its own copy).
    from dsq.params_schema import DEFAULT_PLANNER_RANKING, PLANNER_RANKINGS

    assert PLANNER_RANKINGS == RANKINGS and DEFAULT_PLANNER_RANKING == DEFAULT_RANKING
    assert settings.density == DENSITY == 1000.0 and settings.part_floor is None
    assert settings.sample_floor == 0.0
    assert PlannerSettings(ranking="weight_aware").sample_floor == WEIGHT_PART_FLOOR == 0.5
    assert PlannerSettings(ranking="weight_aware", part_floor=0.0).sample_floor == 0.0
    assert PlannerSettings(part_floor=0.25).sample_floor == 0.25
    for change, message in [({"ranking": "heaviest"}, "ranking must be one of"),
                            ({"density": 0.0}, "density must be > 0"),
                            ({"pad_radius": -0.001}, "pad_radius must be > 0"),
                            ({"lever_weight": -1.0}, "lever_weight must be >= 0"),
                            ({"part_floor": 1.5}, "part_floor must be in"),
                            ({"part_floor": float("nan")}, "part_floor must be a finite number"),
                            ({"grip_force": float("inf")}, "grip_force must be a finite number")]:
        with pytest.raises(ValueError, match=message):
            PlannerSettings(**change)


# --- the terms in closed form ----------------------------------------------------------------


def test_a_rod_gripped_off_centre_feels_m_g_d() -> None:
    """A horizontal rod (mass m, centre at the origin) gripped top-down at x = d: closing across
    it (along y) gravity turns it about the closing axis with τ = m g d; closing along it,
    with none; the lever is d either way round a grasp at the rod's height."""
    m, d = 0.5, 0.08
    solid = rod(m)
    across = rigid(ACROSS, [d, 0, 0])
    along = rigid(TOP_DOWN, [d, 0, 0])  # closing along x, the rod's axis
    grasps = candidates([across, along])
    torque, lever = weight_terms(grasps.poses, grasps.contacts, UP, solid, DENSITY)
    np.testing.assert_allclose(torque, [m * GRAVITY * d, 0.0], atol=1e-12)
    np.testing.assert_allclose(lever, [d, 0.0], atol=1e-12)  # along: the closing line holds the centre
    # Raised by h above the centre: the torque stays m g d, the lever grows to √(d² + h²).
    raised = candidates([rigid(across[:3, :3], [d, 0, 0.03])])
    torque, lever = weight_terms(raised.poses, raised.contacts, UP, solid, DENSITY)
    assert torque[0] == pytest.approx(m * GRAVITY * d) and lever[0] == pytest.approx(math.hypot(d, 0.03))
    # On a wall (table normal +y) the same grasp is turned by gravity along −y: no torque about y.
    torque, _ = weight_terms(grasps.poses[:1], grasps.contacts[:1], np.array([0.0, 1.0, 0.0]), solid, DENSITY)
    assert torque[0] == pytest.approx(0.0, abs=1e-12)


def test_top_down_is_the_old_formula_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    rotations = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(40)]
    rotations = [r if np.linalg.det(r) > 0 else -r for r in rotations]
    grasps = candidates([rigid(r, rng.normal(scale=0.05, size=3)) for r in rotations], rng.uniform(0.96, 1.0, 40))
    normal = np.array([0.1, -0.2, 1.0])
    old = -grasps.poses[:, :3, 2] @ (normal / np.linalg.norm(normal)) + TIE_WEIGHT * np.clip(
        (grasps.quality - math.cos(math.radians(15))) / (1 - math.cos(math.radians(15))), 0.0, 1.0)
    new = score_candidates(grasps, normal, PlannerSettings())
    np.testing.assert_allclose(new, old, rtol=0, atol=1e-15)
    assert new.tobytes() == grasp_scores(grasps.poses, grasps.quality, normal).tobytes()
    heavy = MassProperties(1.0, np.array([5.0, 0.0, 0.0]), 5.0)  # top_down never looks at it
    assert score_candidates(grasps, normal, PlannerSettings(), heavy).tobytes() == new.tobytes()
    with pytest.raises(ValueError, match="needs the object's mass properties"):
        score_candidates(grasps, normal, PlannerSettings(ranking="weight_aware"))


def test_a_grasp_the_pads_cannot_hold_ranks_below_all_that_can() -> None:
    """0.6 kg, gripped 10 cm off its centre of mass: 0.59 N·m > 0.373 N·m. Demoted below a
    side grasp at the centre, in both weight-aware rankings; ``top_down`` keeps it first."""
    solid = rod(0.6)
    grasps = candidates([rigid(ACROSS, [0.1, 0, 0]), rigid(SIDE, [0, 0, 0])])
    assert list(np.argsort(-score_candidates(grasps, UP, PlannerSettings()))) == [0, 1]
    for ranking in ("weight_aware", "torque_only"):
        scores = score_candidates(grasps, UP, PlannerSettings(ranking=ranking), solid)
        assert scores[1] > scores[0] and scores[0] < -DEMOTION + 1.5
    # At a tenth of the mass it holds (0.059 N·m): torque_only is top_down again.
    light = rod(0.06)
    np.testing.assert_allclose(score_candidates(grasps, UP, PlannerSettings(ranking="torque_only"), light),
                               score_candidates(grasps, UP, PlannerSettings()))


# --- the ranking in the planner --------------------------------------------------------------


class Hammer(PlannerGeometry):
    """Two equally top-down grasps across a 0.3 m handle along x of ``mass`` kg: one near the far
    end (0.14 m from the centre of mass), with the better contacts and proposed first, and one
    at the centre of mass."""

    def __init__(self, mass: float) -> None:
        self.solid = MassProperties(mass / DENSITY, np.array([0.0, 0.0, 0.02]), 0.15)

    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        end, centre = rigid(ACROSS, [0.14, 0.0, 0.02]), rigid(ACROSS, [0.0, 0.0, 0.02])
        return Proposal(candidates([end, centre], [1.0, 0.97]))

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        return self.solid


def test_weight_aware_prefers_the_centre_of_mass_to_the_end_of_a_long_handle() -> None:
    """0.2 kg: the end grasp holds (0.27 N·m), only the lever moves the choice; 0.5 kg: it does
    not (0.69 N·m), and the torque alone moves it too."""
    def best(ranking: str, mass: float) -> float:
        grasps = plan(Hammer(mass), FLOOR, UP, np.random.default_rng(0), PlannerSettings(ranking=ranking))
        return float(grasps[0].pose[0, 3])

    for mass in (0.2, 0.5):
        assert best("top_down", mass) == pytest.approx(0.14)  # the better contacts win the tie
        assert best("weight_aware", mass) == pytest.approx(0.0)
    assert best("torque_only", 0.2) == pytest.approx(0.14)
    assert best("torque_only", 0.5) == pytest.approx(0.0)
    grasps = plan(Hammer(0.2), FLOOR, UP, np.random.default_rng(0), PlannerSettings(ranking="weight_aware"))
    assert grasps[1].score == pytest.approx(1.0 + TIE_WEIGHT - 0.14 / 0.15)


def test_the_weight_aware_planner_on_a_real_union_grips_nearer_the_centre() -> None:
    """A hammer lying on the table: a 4 × 3 × 12 cm head across the end of a 28 cm handle."""
    handle = DSQ.from_named(pose=rigid(np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]), [0.0, 0.0, 0.014]),
                            a1=0.014, a2=0.012, a3=0.14, e1=0.5, e2=1.0)
    head = DSQ.from_named(pose=rigid(np.eye(3), [0.15, 0.0, 0.02]), a1=0.02, a2=0.06, a3=0.02, e1=0.1, e2=0.1)
    centre = UnionGeometry([handle, head]).mass_properties(np.zeros(3), UP).centre
    offsets = {}
    for ranking in ("top_down", "weight_aware"):
        grasps = plan_grasps([handle, head], np.zeros(3), UP, np.random.default_rng(0),
                             PlannerSettings(ranking=ranking, max_grasps=5))
        assert grasps
        best = grasps[0]
        _, lever = weight_terms(best.pose[None], best.contacts[None], UP,
                                MassProperties(1e-4, centre, 0.2), DENSITY)
        offsets[ranking] = float(lever[0])
    assert offsets["weight_aware"] < 0.5 * offsets["top_down"]


def test_an_object_too_heavy_to_lift_is_warned_of() -> None:
    with pytest.warns(HeavyObjectWarning, match="pads' sliding friction"):
        plan(Hammer(8.0), FLOOR, UP, np.random.default_rng(0), PlannerSettings(ranking="weight_aware"))


# --- samples per part ------------------------------------------------------------------------


def test_part_counts_give_every_part_its_floor_and_keep_the_total() -> None:
    areas = np.array([0.03, 0.0005, 0.002])  # a body, a neck, a shoulder
    counts = part_counts(areas, 300, np.random.default_rng(0), 0.5)
    assert counts.sum() == 300 and np.all(counts >= 50)
    assert part_counts(areas, 300, np.random.default_rng(0), 0.5).tolist() == counts.tolist()  # deterministic
    plain = part_counts(areas, 300, np.random.default_rng(1))
    assert plain.tolist() == np.random.default_rng(1).multinomial(300, areas / areas.sum()).tolist()
    assert plain[1] < 10  # by area alone the neck gets next to nothing
    assert part_counts(areas[:1], 300, np.random.default_rng(0), 0.5).tolist() == [300]
    with pytest.raises(ValueError, match="floor"):
        part_counts(areas, 300, np.random.default_rng(0), 2.0)


def test_a_small_part_gets_samples_and_candidates() -> None:
    """A body with a thin handle well clear of it: the handle gets ⌊0.5 · 300 / 2⌋ = 75 samples."""
    body = DSQ.from_named(pose=rigid(np.eye(3), [0.0, 0.0, 0.05]), a1=0.05, a2=0.05, a3=0.05, e1=0.1, e2=0.1)
    handle = DSQ.from_named(pose=rigid(np.eye(3), [0.2, 0.0, 0.02]), a1=0.006, a2=0.006, a3=0.02,
                            e1=0.1, e2=1.0)
    _, _, part = union_surface_samples([body, handle], 300, np.random.default_rng(0))
    _, _, floored = union_surface_samples([body, handle], 300, np.random.default_rng(0), floor=0.5)
    assert len(part) == len(floored) == 300
    assert np.sum(part == 1) < 20 and np.sum(floored == 1) >= 75


# --- planning time -----------------------------------------------------------------------------


def bottle() -> list[DSQ]:
    body = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.05]), a1=0.035, a2=0.035, a3=0.05, e1=0.1, e2=1.0)
    shoulder = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.115]), a1=0.0225, a2=0.0225, a3=0.018, e1=0.1,
                              e2=1.0, k=-0.55)
    neck = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.15]), a1=0.012, a2=0.012, a3=0.025, e1=0.1, e2=1.0)
    return [body, shoulder, neck]


def test_planning_time_of_each_ranking_is_measured() -> None:
    """Median of 5 plans of a three-part bottle per ranking, printed (``-s``), not asserted:
    the machine's load decides it."""
    parts = bottle()
    plan_grasps(parts, [0, 0, 0], [0, 0, 1], np.random.default_rng(0))
    for ranking in RANKINGS:
        times = []
        for seed in range(5):
            began = time.perf_counter()
            grasps = plan_grasps(parts, [0, 0, 0], [0, 0, 1], np.random.default_rng(seed),
                                 PlannerSettings(ranking=ranking))
            times.append(time.perf_counter() - began)
            assert grasps
        print(f"plan_grasps, 3-part bottle, {ranking}: median {1000 * np.median(times):.1f} ms")


def test_the_params_offer_exactly_the_planners_rankings() -> None:
    from dsq.grasp.planner import RANKINGS
    from dsq.params_schema import GRASP

    assert next(f for f in GRASP if f.key == "grasp.ranking").choices == RANKINGS


def test_the_standoff_and_observed_points_params_reach_the_trials() -> None:
    from pathlib import Path

    import yaml

    from dsq.grasp.planner import MAX_STANDOFF
    from dsq.params_schema import GRASP
    from dsq.trials.grasp_stage import GraspSettings

    field = next(f for f in GRASP if f.key == "grasp.standoff_mm")
    assert field.hi == pytest.approx(2000 * MAX_STANDOFF)  # the contacts anywhere on the pad
    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text(encoding="utf-8"))
    settings = GraspSettings.from_params(params)
    assert settings.standoff_mm == params["grasp"]["standoff_mm"] == pytest.approx(1000 * MAX_STANDOFF)
    assert settings.trial(0.1).standoff == pytest.approx(MAX_STANDOFF)
    assert settings.observed_points is params["grasp"]["observed_points"] is settings.trial(0.1).observed_points is True
    older = {**params, "grasp": {k: v for k, v in params["grasp"].items() if k not in ("standoff_mm", "observed_points")}}
    before = GraspSettings.from_params(older).trial(0.1)
    assert before.standoff == 0.0 and before.observed_points is False  # a file without them keeps its meaning
