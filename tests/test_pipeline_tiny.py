"""The whole pipeline on the ``tiny`` profile, through ``dvc repro``, in a copy of the repo."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from dsq.config import load_params
from dsq.data.schema import column_points, read_split
from dsq.objects.splits import SPLIT_NAMES
from tests.conftest import run_in


def test_outputs_exist_and_are_consistent(tiny_repo: Path) -> None:
    params = load_params(tiny_repo / "params.yaml")
    compositions = params["synth"].get("compositions", 0)
    n_objects = len(params["synth"]["classes"]) * params["synth"]["objects_per_class"] + compositions
    objects = pq.read_table(tiny_repo / "data/objects/objects.parquet")
    assert objects.num_rows == n_objects
    composed = [r for r in objects.to_pylist() if r["class"] == "composition"]
    assert len(composed) == compositions and all(r["split"] != "test" for r in composed)
    for mesh in objects.column("mesh").to_pylist():
        assert (tiny_repo / mesh).is_file()
    views = json.loads((tiny_repo / "data/views/summary.json").read_text())
    assert views["views"]["kept"] + views["views"]["dropped"] == views["views"]["rendered"] == n_objects * 16
    ids_by_split = {}
    for split in SPLIT_NAMES:
        seg = read_split(tiny_repo / "data/shards/seg", split)
        assert seg.num_rows > 0
        assert column_points(seg, "points").shape[1:] == (256, 3)
        ids_by_split[split] = set(seg.column("object_id").to_pylist())
        fit = read_split(tiny_repo / "data/shards/fit", split)
        assert set(fit.column("primitive").to_pylist()) <= {
            "box", "cylinder", "ellipsoid", "cone", "truncated_cone", "truncated_torus"
        }
        if split == "train" and compositions:  # the compositions' parts are fitting samples too
            assert any(i.startswith("composition-") for i in fit.column("object_id").to_pylist())
    assert not (ids_by_split["train"] & ids_by_split["val"]) and not (ids_by_split["train"] & ids_by_split["test"])
    assert not (ids_by_split["val"] & ids_by_split["test"])


def test_repro_is_up_to_date_and_a_stage_reruns(tiny_repo: Path) -> None:
    status = run_in([sys.executable, "-m", "dvc", "status"], tiny_repo)
    assert status.returncode == 0 and "up to date" in status.stdout
    before = (tiny_repo / "data/objects/objects.parquet").read_bytes()
    run = run_in([sys.executable, "-m", "dvc", "repro", "-f", "-s", "synth"], tiny_repo)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tiny_repo / "data/objects/objects.parquet").read_bytes() == before


def test_training_outputs(tiny_repo: Path) -> None:
    seg = json.loads((tiny_repo / "reports/train/seg_metrics.json").read_text())
    fit = json.loads((tiny_repo / "reports/train/fit_metrics.json").read_text())
    assert 0.0 <= seg["test_accuracy"] <= 1.0 and 1 <= seg["best_epoch"]
    assert 0.0 <= fit["test_iou_mesh_mean_over_primitives"] <= 1.0
    for name in ("seg_curves.csv", "fit_curves.csv"):
        lines = (tiny_repo / "reports/train" / name).read_text().splitlines()
        assert lines[0].startswith("epoch,train_loss") and len(lines) >= 2
    assert (tiny_repo / "data/models/seg.pt").is_file() and (tiny_repo / "data/models/fit.pt").is_file()
    complete = json.loads((tiny_repo / "reports/train/complete_metrics.json").read_text())
    assert 0.0 <= complete["val_iou"] <= 1.0 and complete["meshes"]["train"] >= 1 and complete["meshes"]["val"] >= 1
    assert (tiny_repo / "data/models/complete.pt").is_file()


def test_evaluation_artifacts(tiny_repo: Path) -> None:
    from dsq.methods import table_methods
    from dsq.metrics.iou import iou_dsqs_mesh
    from dsq.objects.primitives import FAMILIES
    from dsq.shape.primitive import primitives_from_json
    from dsq.tables import read_csv

    params = load_params(tiny_repo / "params.yaml")
    every = pq.read_table(tiny_repo / "reports/eval/predictions.parquet").to_pylist()
    rows = [r for r in every if r["table"] in ("primitives", "objects")]
    _check_external_rows([r for r in every if r["table"] not in ("primitives", "objects")], params, tiny_repo)
    methods_of: dict[str, set[str]] = {}
    for r in rows:
        methods_of.setdefault(r["sample_id"], set()).add(r["method"])
        assert 0.0 <= r["iou"] <= 1.0 and r["time_ms"] > 0.0 and (tiny_repo / r["mesh"]).is_file()
    for r in rows:
        expected = set(table_methods("objects")) | (set(table_methods("primitives")) if r["class"] in FAMILIES else set())
        assert methods_of[r["sample_id"]] == expected
    test_objects = pq.read_table(tiny_repo / "data/objects/objects.parquet").to_pylist()
    n_test = sum(o["split"] == "test" for o in test_objects)
    assert len(methods_of) == n_test * params["evaluate"]["views_per_object"]
    # Any row's IoU can be recomputed from its DSQ JSON and its mesh.
    for method in (*table_methods("primitives"), *table_methods("objects")):
        r = next(x for x in rows if x["method"] == method)
        again = iou_dsqs_mesh(primitives_from_json(r["primitives"]), tiny_repo / r["mesh"],
                              params["evaluate"]["iou_resolution"])
        assert abs(again - r["iou"]) <= 0.02
    for table in ("primitives", "objects"):
        summary = read_csv(tiny_repo / f"reports/eval/{table}.csv")
        assert summary[-1]["class"] == "all"
        assert summary[-1]["count"] == sum(r["count"] for r in summary[:-1])
    for name in ("iou_bars.png", "gallery_primitives.png", "gallery_objects.png"):  # drawn by stage report
        assert (tiny_repo / "reports/figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _check_external_rows(rows: list[dict], params: dict, tiny_repo: Path) -> None:
    """The out-of-distribution rows: every method of its protocol's table on every sample of
    both protocols, recomputable from the row; the comparison with the best naive completion."""
    from dsq.eval.external import EXTERNAL_MESHES, PROTOCOLS, external_mesh
    from dsq.methods import table_methods
    from dsq.metrics.iou import iou_dsqs_mesh
    from dsq.shape.primitive import primitives_from_json
    from dsq.tables import read_csv

    ev = json.loads((tiny_repo / "reports/eval/metrics.json").read_text())
    for protocol in PROTOCOLS:
        mine = [r for r in rows if r["table"] == protocol]
        samples = {r["sample_id"] for r in mine}
        meshes = params["evaluate"]["external"]["meshes"]
        assert len(samples) == meshes * params["evaluate"]["external"]["views_per_mesh"]
        assert {r["class"] for r in mine} == set(EXTERNAL_MESHES[:meshes])  # the first `meshes`, in order
        assert all({r["method"] for r in mine if r["sample_id"] == s} == set(table_methods(protocol)) for s in samples)
        r = next(x for x in mine if x["method"] == "dsqnet_vis")
        mesh = external_mesh(r["mesh"].removeprefix("pybullet_data/")).copy().apply_transform(
            np.array(json.loads(r["mesh_pose"])))
        again = iou_dsqs_mesh(primitives_from_json(r["primitives"]), mesh, params["evaluate"]["iou_resolution"])
        assert abs(again - r["iou"]) <= 0.02
        summary = read_csv(tiny_repo / f"reports/eval/{protocol}.csv")
        assert summary[-1]["class"] == "all" and summary[-1]["count"] == len(samples)
        comparison = ev[protocol]["vs_best_naive"]
        low, high = comparison["ci95"]
        assert comparison["meshes"] == meshes and low <= comparison["difference_per_mesh"] <= high
        ceiling = [x["iou"] for x in mine if x["method"] == "ceiling"]
        assert all(0.0 < c <= 1.0 for c in ceiling)
        completion = [x for x in mine if x["method"] == "completion"]
        assert len(completion) == len(samples) and all(0.0 <= x["iou"] <= 1.0 for x in completion)
        assert ev[protocol]["completion_vs_best_naive"]["method"] == "completion"


def test_report_matches_the_artifacts(tiny_repo: Path) -> None:
    metrics = json.loads((tiny_repo / "reports/metrics.json").read_text())
    assert {"train_seg", "train_fit", "train_complete", "evaluate"} <= set(metrics)
    ev = json.loads((tiny_repo / "reports/eval/metrics.json").read_text())
    assert metrics["evaluate"] == ev
    report = (tiny_repo / "reports/REPORT.md").read_text()
    assert "Table 4.1" in report and "Table 4.2" in report and ev["hardware"] in report
    assert "Objects no one here made" in report
    assert f"**{ev['primitives']['iou_mean']['sdsfn']:.3f}**" in report
    assert f"**{ev['objects']['iou_mean']['icp']:.3f}**" in report
    assert "![IoU per class](figures/iou_bars.png)" in report
    # The profile's own settings, not the small profile's: tiny's ICP library has 3 values.
    params = yaml.safe_load((tiny_repo / "params.yaml").read_text())
    assert f"({params['estimate']['icp']['values']} values\n  per shape parameter" in report
    assert f"of its {params['render']['views']} rendered views" in report
    # The environment the results were computed with, pinned by the lock.
    assert metrics["environment"]["manifold3d"] == ev["environment"]["manifold3d"] == "3.5.5"
    assert "## Environment" in report and "| torch | 2.13.0+cpu |" in report


def test_evaluate_bad_inputs_get_one_line(tiny_repo: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    run = run_in([sys.executable, "-m", "stages.evaluate", "--models", str(tmp_path / "none"), "--out", str(out)],
                 tiny_repo)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "model file not found" in run.stderr
    assert not out.exists()
    bad = tmp_path / "params.yaml"
    text = (tiny_repo / "params.yaml").read_text().replace("starts: 3", "starts: 99")
    bad.write_text(text)
    run = run_in([sys.executable, "-m", "stages.evaluate", "--params", str(bad), "--out", str(out)], tiny_repo)
    assert run.returncode == 2 and "estimate.optim.starts" in run.stderr and run.stderr.count("\n") == 1
    assert not out.exists()


def test_grasp_artifacts(tiny_repo: Path) -> None:
    from mcap.reader import make_reader

    from dsq.trial_log import read_trial_log
    from dsq.trials.trial import FAILURE_STAGES

    params = load_params(tiny_repo / "params.yaml")
    cfg = params["grasp"]
    rows = pq.read_table(tiny_repo / "reports/grasp/trials.parquet").to_pylist()
    assert len(rows) == len(cfg["objects"]) * cfg["trials_per_object"] * len(cfg["methods"])
    for column in ("trial_id", "object", "class", "set", "seed", "method", "success", "failure_stage", "plan_ms", "log"):
        assert column in rows[0]
    for r in rows:
        assert (r["failure_stage"] is None) == bool(r["success"])
        assert r["failure_stage"] is None or r["failure_stage"] in FAILURE_STAGES
        # Where the object came to rest, which a replay starts from: a rigid pose above the table.
        settled = np.asarray(r["settled_pose"], dtype=np.float64).reshape(4, 4)
        assert np.allclose(settled[:3, :3].T @ settled[:3, :3], np.eye(3), atol=1e-6)
        assert np.array_equal(settled[3], [0.0, 0.0, 0.0, 1.0]) and settled[2, 3] > 0.0
        log = read_trial_log(Path(r["log"]) if Path(r["log"]).is_absolute() else tiny_repo / r["log"])
        assert log.outcome["success"] == r["success"] and log.metadata["method"] == r["method"]
    # Same placement for every method of one (object, trial).
    seeds = {}
    for r in rows:
        seeds.setdefault((r["object"], r["trial_id"][-3:]), set()).add(r["seed"])
    assert all(len(s) == 1 for s in seeds.values())
    with open(tiny_repo / rows[0]["log"], "rb") as f:
        reader = make_reader(f)
        assert {c.topic for c in reader.get_summary().channels.values()} >= {"/trial/metadata", "/trial/outcome"}
    metrics = json.loads((tiny_repo / "reports/grasp/metrics.json").read_text())
    assert set(metrics["sets"]["thesis"]) == set(cfg["methods"])
    # Every comparison of the trials' own method (the registry's headline) is paired over all
    # the placements, with an exact p in [0, 1].
    assert metrics["headline_method"] == "dsqnet_vis"
    others = {c["other"]: c for c in metrics["comparisons"]}
    assert set(others) == set(cfg["methods"]) - {"dsqnet_vis"}
    assert all(c["pairs"] == len(cfg["objects"]) * cfg["trials_per_object"] and 0 <= c["p"] <= 1 for c in others.values())
    # The instances are the YCB-sized ones, with the YCB masses.
    from dsq.trials.ycb import REFERENCES

    for inst in metrics["instances"].values():
        assert inst["mass_kg"] == pytest.approx(REFERENCES[inst["object"]].mass_kg, abs=1e-4)
    report = (tiny_repo / "reports/REPORT.md").read_text()
    assert "Table 4.3" in report and "59/70" in report and "McNemar exact p" in report
    assert "The trials' own method is\n**DSQNet + visibility** (`dsqnet_vis`" in report
    for name in ("success.png", "trial.png"):
        assert (tiny_repo / "reports/figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_clear_table_artifacts(tiny_repo: Path) -> None:
    from dsq.trial_log import read_trial_log
    from dsq.trials.trial import FAILURE_STAGES

    cfg = load_params(tiny_repo / "params.yaml")["clear_table"]
    metrics = json.loads((tiny_repo / "reports/clear_table/metrics.json").read_text())
    assert list(metrics["layouts"]) == cfg["layouts"] and metrics["profile"] == "tiny" and metrics["hardware"]
    for methods in metrics["layouts"].values():
        assert set(methods) == set(cfg["methods"])
        for m in methods.values():
            low, high = m["success_wilson_95"]
            assert m["scenes"] == cfg["scenes"] and 0 <= m["grasps"] <= m["rounds"] <= cfg["scenes"] * cfg["max_rounds"]
            assert (m["grasps"] == 0 or low <= m["success_rate"] <= high) and set(m["failures"]) <= set(FAILURE_STAGES)
    # dsqnet_vis paired with every other method over the same scenes, with exact p values.
    for layout in cfg["layouts"]:
        pairs = metrics["comparisons"][layout]
        assert set(pairs) == set(cfg["methods"]) - {"dsqnet_vis"}
        assert all(c["scenes"] == cfg["scenes"] and 0 <= c["cleared"]["p"] <= 1 for c in pairs.values())
    rows = pq.read_table(tiny_repo / "reports/clear_table/rounds.parquet").to_pylist()
    assert len(rows) == sum(m["rounds"] for ms in metrics["layouts"].values() for m in ms.values())
    for r in rows:
        assert (r["failure_stage"] is None) == r["success"]
        log = read_trial_log(tiny_repo / r["log"])
        assert log.metadata["method"] == r["method"] and log.metadata["set"] == r["layout"]
    summary = (tiny_repo / "reports/clear_table/summary.csv").read_text().splitlines()
    assert summary[0].startswith("layout,method,scenes,grasps,successes,success_rate")
    assert len(summary) == 1 + len(cfg["layouts"]) * len(cfg["methods"])
    report = (tiny_repo / "reports/REPORT.md").read_text()
    assert "## Clear the table (VGN's protocol)" in report and "### Packed (1 scene)" in report
    assert json.loads((tiny_repo / "reports/metrics.json").read_text())["clear_table"] == metrics
