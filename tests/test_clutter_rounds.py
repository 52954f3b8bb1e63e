"""The clear-the-table loop: a ground-truth round on two boxes clears one into the bin, the
same round twice gives the same record and its MCAP log reads back, a round without a grasp
ends the scene (VGN's rule), failed grasps count and two in a row end the loop, every method
plans on the scene's image, and the figures."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from dsq.clutter.layouts import lay_out
from dsq.clutter.planning import Candidate, RoundPlan, method_planner
from dsq.clutter.rounds import clear_table
from dsq.clutter.runner import BenchmarkSettings, pool, round_settings, scene_draws
from dsq.clutter.scene import build_clutter_scene, render_depth
from dsq.clutter.stats import compare, summarise
from dsq.grasp.planner import Grasp
from dsq.seeding import rng_for
from dsq.trial_log import TrialLogger, read_trial_log
from tests.conftest import ROOT
from tests.test_clutter_layouts import primitive_object


def benchmark_settings(profile: str = "small", **changes) -> BenchmarkSettings:
    """The benchmark's settings as a profile gives them (the profile is their one home)."""
    from dsq.config import load_params

    settings = BenchmarkSettings.from_params(load_params(ROOT / "profiles" / f"{profile}.yaml"))
    return dataclasses.replace(settings, **changes)


def _two_boxes():
    settings = round_settings(benchmark_settings())
    objects = [primitive_object("tall_box", "box", sx=0.05, sy=0.06, sz=0.08),
               primitive_object("cube", "box", sx=0.05, sy=0.05, sz=0.05)]
    scene = build_clutter_scene(objects, settings.trial.scene)
    lay_out(scene, "packed", rng_for(1, "test-rounds"), settings.layout)
    assert scene.active.all()
    return scene, settings


def _timeless(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k != "wall_s"}
    out["rounds"] = [{k: v for k, v in r.items() if not k.endswith("_s")} for r in record["rounds"]]
    return out


def test_a_ground_truth_round_clears_one_box_into_the_bin_and_repeats_exactly(tmp_path: Path) -> None:
    records = []
    for attempt in range(2):
        scene, settings = _two_boxes()
        one_round = dataclasses.replace(settings, max_rounds=1)
        meta = {"trial_id": "t", "object": "tall_box+cube", "class": "clutter", "set": "packed", "method": "gt",
                "seed": 5}
        with TrialLogger(tmp_path / f"scene{attempt}.mcap", meta) as log:
            record = clear_table(scene, method_planner("gt"), "gt", one_round, 5, "packed", 0, log)
        records.append(record.to_json())
        assert record.grasps == 1 and record.successes == 1 and record.cleared == 1, record.rounds
        (r,) = record.rounds
        assert r.success and r.failure_stage is None and r.planned == r.grasped and r.cleared == [r.grasped]
        left = [o.name for o, on in zip(scene.objects, scene.active) if on]
        assert len(left) == 1 and left[0] != r.grasped and record.stopped == "rounds"
    assert _timeless(records[0]) == _timeless(records[1])  # the same seed, the same outcome
    back = read_trial_log(tmp_path / "scene0.mcap")
    assert back.outcome["success"] is False and back.outcome["failure_stage"] == "not_cleared_rounds"
    assert back.outcome["extra"]["record"]["cleared"] == 1 and len(back.primitives) == 2
    assert [e[1] for e in back.events][:2] == ["perceive", "plan"] and len(back.joint_states.times) > 50


def test_a_round_without_a_grasp_ends_the_scene_and_is_no_grasp_tried() -> None:
    """VGN's rule: the planner found nothing, so the scene ends there; it is not a failed grasp
    (success per grasp is undefined), only a failed round."""
    scene, settings = _two_boxes()
    calls = []

    def nothing(scene, view, seed) -> RoundPlan:
        calls.append(seed)
        return RoundPlan([], note="forced: no grasp")

    record = clear_table(scene, nothing, "none", settings, 2, "packed", 0)
    assert record.stopped == "no_grasp" and len(calls) == 1
    assert record.grasps == 0 and record.successes == 0 and record.cleared == 0
    assert [r.failure_stage for r in record.rounds] == ["no_grasp"]
    assert scene.active.all()  # nothing moved off the table
    summary = summarise([record.to_json()])[0]
    assert np.isnan(summary["success_rate"]) and summary["rounds"] == 1 and summary["success_rate_rounds"] == 0.0
    assert summary["failures"] == {"no_grasp": 1} and summary["stopped"]["no_grasp"] == 1


def test_unreachable_rounds_are_failed_grasps_and_two_in_a_row_end_the_loop() -> None:
    scene, settings = _two_boxes()
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.5]  # 5 m away: no IK reaches it
    grasp = Grasp(far, 0.05, 0.07, 1.0, 1.0, np.zeros((2, 3)))
    calls = []

    def out_of_reach(scene, view, seed) -> RoundPlan:
        calls.append(seed)
        return RoundPlan([Candidate(grasp, 0, np.zeros((1, 3)), 0)], targets=[0])

    record = clear_table(scene, out_of_reach, "none", settings, 2, "packed", 0)
    assert record.stopped == "failures" and len(calls) == settings.max_failures == 2
    assert record.grasps == 2 and record.successes == 0 and record.cleared == 0
    assert [r.failure_stage for r in record.rounds] == ["unreachable", "unreachable"]
    summary = summarise([record.to_json()])[0]
    assert summary["success_rate"] == 0.0 and summary["failures"] == {"unreachable": 2}


def test_every_method_plans_on_the_image_and_names_the_right_objects() -> None:
    scene, settings = _two_boxes()
    view = render_depth(scene, settings.render, rng_for(0, "test-view"), settings.layout.area_box(0.0))
    assert set(np.unique(view.owner)) == {-1, 0, 1}

    recogniser = []

    def load():
        if not recogniser:
            from dsq.estimate.recognition import Recogniser

            recogniser.append(Recogniser.load("dsq/weights", "cpu", 0))
        return recogniser[0]

    for method in ("gt", "hull", "obb", "dsqnet_vis"):
        plan = method_planner(method, load)(scene, view, 3)
        assert sorted(plan.targets) == [0, 1], (method, plan.targets, plan.note)
        assert plan.candidates and {c.target for c in plan.candidates} == {0, 1}, method
        scores = [c.grasp.score for c in plan.candidates]
        assert scores == sorted(scores, reverse=True)
        best = plan.candidates[0].grasp
        assert best.width < 0.075 and best.pose[2, 2] < -0.9  # a top-down grasp first
        if method in ("gt", "dsqnet_vis"):
            assert all(len(e) >= 1 for e in plan.estimates)


def test_scene_draws_are_seeded_and_the_figures_pair_the_same_scenes() -> None:
    settings = benchmark_settings(scenes=4, layouts=("packed", "pile"))
    draws = scene_draws(settings)
    assert draws == scene_draws(settings) and len(draws) == 8
    names = [(s, n) for _, _, _, objects in draws for s, n, _ in objects]
    assert all(len({(s, n) for s, n, _ in objects}) == 5 for _, _, _, objects in draws)
    assert {s for s, _ in names} == {"thesis", "household"} and set(names) <= set(pool())
    assert draws != scene_draws(dataclasses.replace(settings, seed=1))

    def record(method: str, index: int, firsts: list[bool], cleared: int) -> dict:
        rounds = [{"success": s, "failure_stage": None if s else "slipped_on_lift"} for s in firsts]
        return {"layout": "packed", "method": method, "index": index, "objects": ["a"] * 5, "grasps": len(firsts),
                "successes": sum(firsts), "cleared": cleared, "rounds": rounds, "stopped": "rounds", "wall_s": 1.0}

    records = [record("dsqnet_vis", i, [True, True], 5) for i in range(6)]
    records += [record("hull", i, [False, False], 0) for i in range(6)]
    (row_a, row_b) = summarise(records)
    assert row_a["success_rate"] == 1.0 and row_a["cleared_rate"] == 1.0 and row_b["cleared"] == 0
    assert 0.6 < row_a["success_wilson_95"][0] < 0.9 and row_b["failures"] == {"slipped_on_lift": 12}
    (c,) = compare(records)
    assert c["scenes"] == 6 and c["first_grasp"]["only_method"] == 6 and c["cleared"]["method_more"] == 6
    assert c["cleared"]["p"] == 2 / 2**6  # the exact two-sided sign test, 6 scenes to none


def test_the_obstacle_wrapper_keeps_its_base_geometry_for_every_ranking() -> None:
    from dsq.clutter.planning import ObstacleGeometry
    from dsq.grasp.hand import load_panda_hand
    from dsq.grasp.hand_points import points_in_hand
    from dsq.grasp.hull import HullGeometry
    from dsq.grasp.planner import RANKINGS, PlannerSettings, plan

    rng = rng_for(0, "test-obstacles")
    box = rng.uniform([-0.02, -0.025, 0.0], [0.02, 0.025, 0.08], size=(800, 3))  # a 4 x 5 x 8 cm block's volume
    table, up = np.zeros(3), np.array([0.0, 0.0, 1.0])
    hand = load_panda_hand()
    far = box + [0.5, 0.0, 0.0]  # a neighbour out of reach changes nothing
    near = box + [0.0, 0.065, 0.0]  # a neighbour 1.5 cm to the side
    for ranking in RANKINGS:
        settings = PlannerSettings(samples=200, max_grasps=20, ranking=ranking)
        alone = plan(HullGeometry(box, table, up), table, up, rng_for(1, ranking), settings, hand)
        wrapped = plan(ObstacleGeometry(HullGeometry(box, table, up), box, far, hand), table, up, rng_for(1, ranking),
                       settings, hand)
        assert alone and [g.score for g in alone] == [g.score for g in wrapped], ranking
        crowded = plan(ObstacleGeometry(HullGeometry(box, table, up), box, near, hand), table, up, rng_for(1, ranking),
                       settings, hand)
        def touching(grasps) -> np.ndarray:
            return points_in_hand(hand, np.stack([g.pose for g in grasps]), np.array([g.opening for g in grasps]), near)

        assert touching(alone).any() and (not crowded or not touching(crowded).any()), ranking
