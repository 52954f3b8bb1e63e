"""Pick-and-place trials: placement, one full ground-truth trial on a box with its log, the
stage's bookkeeping (seeds, Wilson intervals), and the grasp command's bad input."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dsq.objects.primitives import Primitive, primitive_dsq
from dsq.shape.surface import dsq_mesh
from dsq.sim.collision import geometry_from_parts
from dsq.trial_log import TrialLogger, read_trial_log
from dsq.trials.grasp_stage import summarise_trials, trial_jobs
from dsq.trials.release import RELEASE_CLEARANCE
from dsq.trials.trial import (
    GRASPABLE_WIDTH,
    TrialSettings,
    carry_height,
    placement,
    run_trial,
    trial_scene_config,
)
from dsq.trials.trial_objects import TrialObject, TrialObjectError
from dsq.workers import Backend
from tests.conftest import ROOT, run_in


def _settings(mass: float | None = None) -> TrialSettings:
    """A trial's settings as the tiny profile gives them (the profile is their one home)."""
    from dsq.config import load_params
    from dsq.trials.grasp_stage import GraspSettings

    return GraspSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")).trial(mass)


def _box(sx: float, sy: float, sz: float):
    part = primitive_dsq(Primitive("box", {"sx": sx, "sy": sy, "sz": sz}))
    return part, dsq_mesh(part, 8)


def test_placement_drops_at_a_uniformly_random_orientation_5_mm_above_the_table() -> None:
    settings = _settings()
    _, mesh = _box(0.11, 0.09, 0.04)
    vertical = []
    for seed in range(400):
        pose = placement(np.random.default_rng(seed), settings, np.asarray(mesh.vertices))
        world = np.asarray(mesh.vertices) @ pose[:3, :3].T + pose[:3, 3]
        assert np.isclose(world[:, 2].min(), settings.scene.table_top + 0.005)
        assert settings.placement_x[0] <= pose[0, 3] <= settings.placement_x[1]
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3)) and np.isclose(np.linalg.det(pose[:3, :3]), 1.0)
        vertical.append(pose[2, :3])  # world z in the object frame
    # Uniform on SO(3): the world's vertical is uniform on the object's sphere, so each of its
    # components is uniform on [-1, 1] (mean 0, variance 1/3): no rest pose is preferred.
    vertical = np.array(vertical)
    assert np.all(np.abs(vertical.mean(axis=0)) < 0.1) and np.all(np.abs(vertical.var(axis=0) - 1 / 3) < 0.05)
    assert GRASPABLE_WIDTH < 0.08


def _true_parts_perception(scene, camera, rng):
    """Perception stand-in for the ground-truth method: the table as it is, no points."""
    return np.zeros((0, 3)), np.zeros(3), np.array([0.0, 0.0, 1.0])


def test_a_ground_truth_trial_on_a_box_succeeds_and_its_log_reads_back(tmp_path: Path) -> None:
    part, mesh = _box(0.05, 0.06, 0.08)
    log_path = tmp_path / "trial.mcap"
    meta = {"trial_id": "t", "object": "box", "class": "box", "set": "test", "method": "gt", "seed": 3}
    with TrialLogger(log_path, meta) as log:
        result = run_trial(geometry_from_parts([part]), np.asarray(mesh.vertices), [part], "gt",
                           np.random.default_rng(3), _settings(), _true_parts_perception, None, log)
    assert result.success and result.failure_stage is None, result.failure_stage
    assert result.chosen is not None and 0.045 < result.chosen["width"] < 0.065
    back = read_trial_log(log_path)
    assert back.outcome["success"] is True and back.metadata["method"] == "gt"
    assert len(back.primitives) == 1 and np.allclose(back.primitives[0].params, part.params)
    assert back.joint_states.positions.shape[1] == 7 and len(back.joint_states.times) > 50
    # The object ends where the log says: in the bin, well away from where it started.
    assert np.linalg.norm(back.object_poses.poses[-1][:2, 3] - back.object_poses.poses[0][:2, 3]) > 0.3
    assert [e[1] for e in back.events][:2] == ["place", "perceive"]


def test_carry_height_clears_the_rim_with_what_hangs_below_the_hand() -> None:
    settings, cfg = _settings(), trial_scene_config()
    # A low grasp: the usual carry height.
    assert carry_height(cfg.table_top + 0.03, cfg, settings) == pytest.approx(cfg.table_top + settings.carry_height)
    # A grasp 25 cm up a standing object: it hangs 25 cm below the hand, and clears the rim.
    grasp_z = cfg.table_top + 0.25
    assert carry_height(grasp_z, cfg, settings) == pytest.approx(grasp_z + cfg.bin_height + RELEASE_CLEARANCE)


def test_a_tall_object_grasped_near_its_top_is_carried_over_the_rim(tmp_path: Path) -> None:
    part = primitive_dsq(Primitive("cylinder", {"radius": 0.025, "height": 0.22}))
    mesh = dsq_mesh(part, 8)
    vertices = np.asarray(mesh.vertices)
    log_path = tmp_path / "tall.mcap"
    meta = {"trial_id": "t", "object": "can", "class": "cylinder", "set": "test", "method": "gt", "seed": 585}
    settings = _settings()
    with TrialLogger(log_path, meta) as log:  # seed 585 drops it upright (checked below)
        result = run_trial(geometry_from_parts([part]), vertices, [part], "gt", np.random.default_rng(585), settings,
                           _true_parts_perception, None, log)
    assert abs(result.settled_pose[2, 2]) > 0.99, "the test needs the cylinder standing"
    assert result.success, result.failure_stage
    cfg = settings.scene
    poses = read_trial_log(log_path).object_poses.poses
    centres = poses[:, :2, 3]
    lowest = (vertices @ poses[:, 2, :3].T + poses[:, 2, 3]).min(axis=0)  # (k,) lowest height per pose
    entering = np.flatnonzero(np.all(np.abs(centres - np.asarray(cfg.bin_center)) <=
                                     np.asarray(cfg.bin_half) + cfg.bin_wall + 0.025, axis=1))[0]
    # When it first comes over the wall it is well above the rim (it used to hit it and drop).
    assert lowest[entering] > cfg.table_top + cfg.bin_height + 0.5 * RELEASE_CLEARANCE


def test_jobs_share_placements_across_methods(tmp_path: Path) -> None:
    part, mesh = _box(0.05, 0.05, 0.05)
    thesis = TrialObject("cube", "box", "thesis", [part], mesh, "box-0", np.array([0.05] * 3))
    user = TrialObject("thing", "user", "mine", [], trimesh.creation.box((0.05, 0.05, 0.05)), "thing.stl",
                       np.array([0.05] * 3))
    jobs = trial_jobs([thesis, user], ["dsqnet_vis", "gt", "raw"], 2, 0, tmp_path)
    assert len(jobs) == 2 * 3 + 2 * 2  # no ground truth for a user mesh
    seeds = {(j.obj.name, j.trial_id[-3:]): set() for j in jobs}
    for j in jobs:
        seeds[(j.obj.name, j.trial_id[-3:])].add(j.seed)
    assert all(len(s) == 1 for s in seeds.values())
    assert len({j.seed for j in jobs}) == 4 and len({j.log_path for j in jobs}) == len(jobs)


def test_jobs_cycle_through_the_instances_of_an_object(tmp_path: Path) -> None:
    """Trial k meets instance k mod n, the same instance for every method."""
    part, mesh = _box(0.05, 0.05, 0.05)
    instances = [TrialObject("cube", "box", "thesis", [part], mesh, f"cube-i{i}", np.array([0.05] * 3), mass=0.1)
                 for i in range(3)]
    jobs = trial_jobs(instances, ["dsqnet_vis", "obb"], 7, 0, tmp_path)
    assert len(jobs) == 7 * 2
    by_trial: dict[str, set[str]] = {}
    for j in jobs:
        by_trial.setdefault(j.trial_id[-3:], set()).add(j.obj.source)
    assert [sorted(v) for _, v in sorted(by_trial.items())] == [[f"cube-i{k % 3}"] for k in range(7)]


def test_trial_summary_counts_failure_stages_and_pairs_methods() -> None:
    outcomes = {"dsqnet_vis": [True, False, True, True], "obb": [False, False, True, False]}
    stages = {True: None, False: "no_grasp"}
    rows = [{"set": "thesis", "object": "cube", "seed": k, "method": m, "success": s, "failure_stage": stages[s],
             "plan_ms": 10.0, "wall_s": 1.0} for m, seq in outcomes.items() for k, s in enumerate(seq)]
    rows[3]["failure_stage"] = None  # keep the counts honest below: dsqnet_vis fails once, at no_grasp
    per_object, failures, headline, comparisons = summarise_trials(rows, ["dsqnet_vis", "obb"])
    first = per_object[0]
    assert (first["set"], first["object"], first["method"], first["successes"], first["trials"]) == \
        ("thesis", "cube", "dsqnet_vis", 3, 4)
    assert per_object[-1]["object"] == "all"
    assert failures[0]["no_grasp"] == 1 and failures[1]["no_grasp"] == 3 and failures[0]["unreachable"] == 0
    assert headline["thesis"]["dsqnet_vis"]["success_rate"] == 0.75 and not headline["thesis"]["obb"]["diagnostic"]
    (cmp,) = comparisons
    # Placements 0 and 3: only dsqnet_vis succeeded; none where only obb did.
    assert (cmp["other"], cmp["pairs"], cmp["only_method"], cmp["only_other"]) == ("obb", 4, 2, 0)
    assert cmp["p"] == 0.5  # 2 · (1/2)² — McNemar's exact two-sided p


@pytest.mark.parametrize("args,message", [
    (["missing.ply"], "no such file"),
    (["{cloud}", "--table-normal", "0,0"], "--table-normal"),
    (["{cloud}", "--table-normal", "0,0,0"], "--table-normal"),
])
def test_grasp_command_bad_input_gets_one_line(tmp_path: Path, args: list[str], message: str) -> None:
    cloud = tmp_path / "c.npy"
    np.save(cloud, np.random.default_rng(0).normal(size=(500, 3)) * 0.02)
    run = run_in([sys.executable, "-m", "dsq", "grasp", *[a.format(cloud=cloud) for a in args],
                  "--models", str(tmp_path / "none")], ROOT, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and message in run.stderr, run.stderr


def test_grasp_command_plans_on_a_rendered_box(tiny_repo: Path, tmp_path: Path) -> None:
    import json

    from dsq.cloud.io import write_cloud_ply
    from dsq.config import load_params
    from dsq.objects.mesh_io import LabelledMesh
    from dsq.render.settings import RenderSettings
    from dsq.render.views import render_mesh

    box = trimesh.creation.box((0.05, 0.06, 0.09))
    mesh = LabelledMesh(np.asarray(box.vertices), np.asarray(box.faces), np.zeros(len(box.faces), np.int64))
    views, _ = render_mesh(mesh, "test-box", RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")))
    # Stand the box on a table at z = 0 (the cloud's lowest point is taken as the table).
    points = views[3].points.astype(np.float64) + [0.0, 0.0, 0.045]
    camera = views[3].camera_pose[:3, 3] + [0.0, 0.0, 0.045]
    write_cloud_ply(tmp_path / "box.ply", points)
    out = tmp_path / "grasps.json"
    run = run_in([sys.executable, "-m", "dsq", "grasp", str(tmp_path / "box.ply"), "--out", str(out),
                  "--viewpoint=" + ",".join(f"{v:.6f}" for v in camera),
                  "--models", str(tiny_repo / "data/models")], tiny_repo, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["primitives"] and result["grasps"]
    scores = [g["score"] for g in result["grasps"]]
    assert scores == sorted(scores, reverse=True)
    for g in result["grasps"]:
        pose = np.asarray(g["pose"])
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9) and 0.0 < g["width"] <= 0.08


def test_a_folder_of_meshes_becomes_a_trial_set(tmp_path: Path) -> None:
    from dsq.sim.collision import geometry_from_mesh
    from dsq.trials.trial_objects import load_mesh_set

    folder = tmp_path / "mine"
    folder.mkdir()
    # Millimetre meshes, as CAD tools write them: a box and a ring (a concave solid).
    trimesh.creation.box((40.0, 50.0, 60.0)).export(folder / "block.stl")
    trimesh.creation.annulus(r_min=20.0, r_max=35.0, height=30.0).export(folder / "ring.obj")
    objects = load_mesh_set(folder, scale=0.001)
    assert [o.name for o in objects] == ["block", "ring"] and all(o.set == "mine" and not o.parts for o in objects)
    block, ring = objects
    assert np.allclose(block.extents, [0.04, 0.05, 0.06]) and np.allclose(block.mesh.bounds.mean(axis=0), 0.0)
    assert len(ring.pieces) >= 3  # the hole is kept open by the decomposition
    geometry = geometry_from_mesh(ring.mesh, ring.pieces)
    hull_volume = ring.mesh.convex_hull.volume
    assert np.isclose(geometry.volume, ring.mesh.volume) and geometry.pieces_volume < 0.95 * hull_volume
    (folder / "open.ply").write_bytes(trimesh.Trimesh([[0, 0, 0], [10, 0, 0], [0, 10, 0]], [[0, 1, 2]]).export(file_type="ply"))
    with pytest.raises(TrialObjectError, match="open.ply: the mesh is not watertight"):
        load_mesh_set(folder, scale=0.001)
    with pytest.raises(TrialObjectError, match="wrong scale"):
        load_mesh_set(tmp_path / "mine", scale=1.0)


def test_the_release_is_planned_without_the_simulated_object_pose(monkeypatch: pytest.MonkeyPatch) -> None:
    """A spy on the simulator's object pose: the trial's outcome checks read it, the
    release planning never does (its inputs are the robot's state, the grasp and the shape)."""
    import inspect

    from dsq.trials import trial

    callers: list[set[str]] = []
    real = trial.object_pose

    def spy(scene):  # noqa: ANN001, ANN202 - a stand-in with the spied function's signature
        callers.append({frame.function for frame in inspect.stack()[1:8]})
        return real(scene)

    monkeypatch.setattr(trial, "object_pose", spy)
    part, mesh = _box(0.05, 0.06, 0.08)
    result = run_trial(geometry_from_parts([part]), np.asarray(mesh.vertices), [part], "gt",
                       np.random.default_rng(3), _settings(), _true_parts_perception, None)
    assert result.success, result.failure_stage
    assert callers and any("_in_bin" in c for c in callers)  # the spy sees the outcome checks
    release = {"release_configuration", "release_grip_pose", "known_shape"}
    assert not any(c & release for c in callers)
    assert "scene" not in inspect.signature(trial.release_configuration).parameters


def test_release_pose_centres_the_carried_shape_over_the_bin() -> None:
    from dsq.trials.release import FINGERTIP_BELOW_GRIP, release_grip_pose

    # A 4 × 4 × 10 cm shape grasped 2 cm off its centre in x, 3 cm below its top.
    corners = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (0.0, 0.10)])
    grasp = np.eye(4)
    grasp[:3, 3] = [0.5 - 0.02, 0.0, 0.07]
    now = np.eye(4)
    now[:3, 3] = [0.3, -0.4, 0.5]  # the hand carried it, same orientation
    corners = corners + [0.5, 0.0, 0.0]
    target = release_grip_pose(now, grasp, corners, (0.3, -0.5), 0.01, 0.10)
    # The shape's centre (2 cm along +x from the grip) lands over the bin's centre.
    assert np.allclose(target[:2, 3] + [0.02, 0.0], [0.3, -0.5])
    # It hangs 7 cm below the grip: lowest point 3 cm above the floor, unless the rim rule is higher.
    assert target[2, 3] == pytest.approx(max(0.01 + RELEASE_CLEARANCE + 0.07, 0.10 + RELEASE_CLEARANCE + FINGERTIP_BELOW_GRIP))
    assert np.allclose(target[:3, :3], now[:3, :3])


def test_an_obb_trial_on_a_box_succeeds() -> None:
    from dsq.config import load_params
    from dsq.render.settings import RenderSettings
    from dsq.trials.grasp_stage import _perceive

    part, mesh = _box(0.04, 0.06, 0.09)  # every resting pose leaves a width the hand can close on
    settings = _settings(mass=0.2)
    perceive = _perceive(RenderSettings.from_params(load_params(ROOT / "profiles" / "small.yaml")))
    result = run_trial(geometry_from_parts([part]), np.asarray(mesh.vertices), [part], "obb",
                       np.random.default_rng(5), settings, perceive, None)
    assert result.observed_points > 100 and result.candidates > 0
    assert result.success, result.failure_stage


def test_a_shared_perception_gives_the_rows_of_separate_trials(tmp_path: Path) -> None:
    """The methods of one placement perceive once (one worker task); their rows equal those
    of trials run one by one, each perceiving for itself."""
    from dsq.config import load_params
    from dsq.trials import grasp_stage

    params = load_params(ROOT / "profiles" / "tiny.yaml")
    params["grasp"]["workers"] = 1
    part, mesh = _box(0.04, 0.06, 0.09)
    box = TrialObject("box", "box", "thesis", [part], mesh, "box-i0", np.array([0.04, 0.06, 0.09]), mass=0.2)
    jobs = trial_jobs([box], ["gt", "obb", "hull"], 1, 7, tmp_path)
    settings = grasp_stage.GraspSettings.from_params(params)
    together = grasp_stage.run_jobs(jobs, settings, Backend(), tmp_path / "no-models")
    apart = [grasp_stage._run_job(j, settings) for j in jobs]
    keys = ("trial_id", "success", "failure_stage", "candidates", "observed_points", "seed", "source")
    assert [{k: r[k] for k in keys} for r in together] == [{k: r[k] for k in keys} for r in apart]
    assert len({r["observed_points"] for r in together}) == 1 and together[0]["observed_points"] > 100


@pytest.mark.parametrize("method", ["hull", "raw", "gt"])
def test_grasp_samples_reaches_every_planner(method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``grasp.grasp_samples`` sets the samples of the point planners too (it used to reach
    the DSQ planner only)."""
    import dataclasses

    from dsq.config import load_params
    from dsq.render.settings import RenderSettings
    from dsq.trials import trial
    from dsq.trials.grasp_stage import _perceive

    seen = []

    def spy(*args, settings, **kwargs):
        seen.append(settings.samples)
        return []

    if method == "gt":
        monkeypatch.setattr(trial, "plan_grasps", spy)
    else:
        monkeypatch.setitem(trial.POINT_PLANNERS, method, spy)
    part, mesh = _box(0.04, 0.06, 0.09)
    settings = dataclasses.replace(_settings(mass=0.2), grasp_samples=77)
    perceive = _perceive(RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")))
    result = run_trial(geometry_from_parts([part]), np.asarray(mesh.vertices), [part], method,
                       np.random.default_rng(5), settings, perceive, None)
    assert seen == [77] and result.failure_stage == "no_grasp"


@pytest.mark.parametrize(("method", "switch"), [("gt", True), ("dsqnet_vis", True), ("dsqnet_vis", False)])
def test_the_observed_points_reach_the_dsq_planner_for_estimates_only(method: str, switch: bool,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """``grasp.observed_points`` hands the DSQ planner the cloud an estimate was made from; the
    true shape (gt) is planned without it; the settings' standoff reaches the planner too."""
    import dataclasses

    from dsq.config import load_params
    from dsq.render.settings import RenderSettings
    from dsq.trials import trial
    from dsq.trials.grasp_stage import _perceive

    seen = []

    def spy(dsqs, table_point, table_normal, rng, *, settings, observed=None):
        seen.append((observed, settings.standoff))
        return []

    monkeypatch.setattr(trial, "plan_grasps", spy)
    part, mesh = _box(0.04, 0.06, 0.09)
    settings = dataclasses.replace(_settings(mass=0.2), observed_points=switch, standoff=0.003)
    perceive = _perceive(RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")))
    result = run_trial(geometry_from_parts([part]), np.asarray(mesh.vertices), [part], method,
                       np.random.default_rng(5), settings, perceive, lambda points, *_: [part])
    (observed, standoff), = seen
    assert result.failure_stage == "no_grasp" and standoff == 0.003
    if method == "gt" or not switch:
        assert observed is None
    else:
        assert observed.shape[1] == 3 and len(observed) == result.observed_points > 100


def test_a_rest_pose_is_named_by_the_object_axis_that_points_up() -> None:
    from benchmarks.rest_poses import rest_pose_name

    def about(axis: list[float], degrees: float) -> np.ndarray:
        return trimesh.transformations.rotation_matrix(np.radians(degrees), axis)

    assert rest_pose_name(np.eye(4)) == "+z"
    assert rest_pose_name(about([1, 0, 0], 180)) == "-z"
    assert rest_pose_name(about([1, 0, 0], 90)) == "+y"  # object y turned onto world z
    assert rest_pose_name(about([0, 1, 0], 90)) == "-x"
    assert rest_pose_name(about([1, 0, 0], 20)) == "+z" and rest_pose_name(about([1, 0, 0], 30)) == "tilted"
