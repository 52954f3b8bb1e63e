"""Stage clear_table: its settings refuse bad params with one line before writing anything, a
tiny run writes every output in its schema, the same seed gives the same records, a rerun
replaces its own outputs and never a user's folder, and the report's section follows from
the metrics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from dsq import params_schema
from dsq.atomic import OutputError
from dsq.clutter.runner import POOL_SETS, BenchmarkSettings, pool
from dsq.clutter.stage import ROUND_SCHEMA, Measurement, metrics_of, run_clear_table_stage, summary_columns
from dsq.clutter.stats import compare, summarise
from dsq.config import ParamError, load_params
from dsq.report.clear_table_report import clear_table_section, cleared_sentence
from dsq.tables import read_csv
from dsq.trial_log import read_trial_log
from tests.conftest import ROOT


def _params(**section) -> dict:
    """The tiny profile's params with ``section`` written over its ``clear_table`` keys."""
    params = load_params(ROOT / "profiles" / "tiny.yaml")
    params["clear_table"].update(section)
    return params


def test_the_schema_choices_are_the_codes() -> None:
    from dsq.clutter.layouts import LAYOUTS
    from dsq.clutter.planning import CLUTTER_METHODS
    from dsq.trials.trial import FAILURE_STAGES

    assert params_schema.CLUTTER_METHODS == CLUTTER_METHODS and params_schema.CLUTTER_LAYOUTS == LAYOUTS
    assert params_schema.CLUTTER_SETS == POOL_SETS
    assert summary_columns()[-len(FAILURE_STAGES) - 1:-1] == FAILURE_STAGES
    assert [s for s, _ in pool(("household", "thesis"))] == ["thesis"] * 14 + ["household"] * 10  # pool order
    assert pool(("household",)) == pool()[14:]


@pytest.mark.parametrize("section,message", [
    ({"scenes": 0}, "params: 'clear_table.scenes' = 0 is out of range [1, 10000]"),
    ({"layouts": ["stack"]}, "params: 'clear_table.layouts' has ['stack'], allowed values are ['packed', 'pile']"),
    ({"methods": []}, "params: 'clear_table.methods' must be a non-empty list, got []"),
    ({"methods": ["dsqnet_vis", "sdsfn"]},
     "params: 'clear_table.methods' has ['sdsfn'], allowed values are ['dsqnet_vis', 'gt', 'hull', 'obb']"),
    ({"objects": 15}, "params: 'clear_table.objects' = 15 is more than the 14 objects of clear_table.sets ['thesis']"),
    ({"max_rounds": 2.5}, "params: 'clear_table.max_rounds' must be an integer in [1, 100], got 2.5"),
    ({"workers": 0}, "params: 'clear_table.workers' = 0 is out of range [1, 64]"),
    ({"max_round": 3}, "params: unknown key 'clear_table.max_round' (did you mean 'clear_table.max_rounds'?)"),
    ({"ranking": "heaviest"}, "params: 'clear_table.ranking' = 'heaviest' is not one of ['top_down', "
                              "'weight_aware', 'torque_only']"),
])
def test_bad_settings_are_one_line_and_nothing_is_written(section: dict, message: str, tmp_path: Path) -> None:
    with pytest.raises(ParamError) as info:
        run_clear_table_stage(_params(**section), tmp_path / "models", tmp_path / "out", tmp_path / "logs")
    assert str(info.value) == message
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_the_ranking_is_optional_and_reaches_every_planner(monkeypatch: pytest.MonkeyPatch) -> None:
    from dsq.clutter import planning
    from dsq.clutter.runner import BenchmarkSettings

    assert BenchmarkSettings.from_params(_params()).ranking == "top_down"  # the tiny profile has no key
    assert BenchmarkSettings.from_params(_params(ranking="weight_aware")).ranking == "weight_aware"
    seen = []
    for name in ("plan_dsqnet", "plan_points", "plan_truth"):
        monkeypatch.setattr(planning, name, lambda *args, name=name: seen.append((name, args[-1])))
    for method in planning.CLUTTER_METHODS:
        planning.method_planner(method, lambda: None, 300, "weight_aware")(None, None, 0)
    assert sorted(seen) == [("plan_dsqnet", "weight_aware"), ("plan_points", "weight_aware"),
                            ("plan_points", "weight_aware"), ("plan_truth", "weight_aware")]


def test_a_missing_model_and_a_users_folder_are_refused_before_any_work(tmp_path: Path) -> None:
    from dsq.nets.model_file import ModelError

    with pytest.raises(ModelError, match="model file not found"):
        run_clear_table_stage(_params(), tmp_path / "models", tmp_path / "out", tmp_path / "logs")
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "mine.txt").write_text("a user's file")
    with pytest.raises(OutputError, match="holds files dsq did not write"):
        run_clear_table_stage(_params(methods=["gt"]), tmp_path / "models", tmp_path / "out", tmp_path / "logs")
    assert (tmp_path / "logs" / "mine.txt").read_text() == "a user's file"
    assert not (tmp_path / "out" / "metrics.json").exists()


def _timeless(table) -> list[dict]:
    return [{k: v for k, v in row.items() if not k.endswith("_s")} for row in table.to_pylist()]


def test_a_tiny_run_writes_every_output_and_repeats_exactly(tmp_path: Path) -> None:
    params = _params(methods=["gt", "hull"])  # no networks: the truth and a point baseline
    out, logs = tmp_path / "reports" / "clear_table", tmp_path / "data" / "logs"
    metrics = run_clear_table_stage(params, tmp_path / "models", out, logs)
    cfg = params["clear_table"]
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert set(metrics["layouts"]) == set(cfg["layouts"]) and metrics["profile"] == "tiny"
    for layout, methods in metrics["layouts"].items():
        assert list(methods) == cfg["methods"]
        for m in methods.values():
            low, high = m["success_wilson_95"]
            assert m["scenes"] == cfg["scenes"] and 0 <= m["grasps"] <= m["rounds"] <= cfg["max_rounds"] * cfg["scenes"]
            assert (m["grasps"] == 0 or low <= m["success_rate"] <= high) and 0.0 <= m["cleared_rate"] <= 1.0
            assert m["objects"] <= cfg["objects"] * cfg["scenes"]
    assert metrics["comparisons"] == {}  # no headline method: nothing to pair
    assert metrics["hardware"] and metrics["seconds"] > 0 and metrics["settings"]["methods"] == cfg["methods"]

    summary = read_csv(out / "summary.csv")
    assert tuple(summary[0]) == summary_columns() and len(summary) == len(cfg["methods"]) * len(cfg["layouts"])
    table = pq.read_table(out / "rounds.parquet")
    assert table.schema.equals(ROUND_SCHEMA)
    rows = table.to_pylist()
    assert len(rows) == sum(m["rounds"] for ms in metrics["layouts"].values() for m in ms.values())
    for r in rows:
        assert (r["failure_stage"] is None) == r["success"] and r["log"].startswith(str(logs))
    for layout in cfg["layouts"]:
        for method in cfg["methods"]:
            log = read_trial_log(logs / f"{layout}-000-{method}.mcap")
            assert log.metadata["method"] == method and log.metadata["class"] == "clutter"
            assert log.outcome["extra"]["record"]["grasps"] == metrics["layouts"][layout][method]["grasps"]
    assert sorted(p.name for p in logs.iterdir()) == sorted(
        [".dsq-output"] + [f"{lay}-000-{m}.mcap" for lay in cfg["layouts"] for m in cfg["methods"]])

    # The same seed again, into the same folders (the stage's own: replaced whole).
    again = run_clear_table_stage(params, tmp_path / "models", out, logs)
    assert _timeless(pq.read_table(out / "rounds.parquet")) == _timeless(table)
    assert {k: v for k, v in again.items() if "wall" not in k and k not in ("seconds", "layouts")} == \
        {k: v for k, v in metrics.items() if "wall" not in k and k not in ("seconds", "layouts")}


def _record(method: str, index: int, cleared: int, rounds: list[bool]) -> dict:
    return {"layout": "packed", "index": index, "seed": 1, "method": method, "objects": ["a", "b", "c"],
            "stopped": "rounds", "wall_s": 1.0, "grasps": len(rounds), "successes": sum(rounds), "cleared": cleared,
            "rounds": [{"success": s, "failure_stage": None if s else "slipped_on_lift", "cleared": []} for s in rounds]}


def test_the_metrics_have_no_nan_and_the_report_section_follows_from_them() -> None:
    records = [_record("dsqnet_vis", i, 3, [True, True, True]) for i in range(6)]
    records += [_record("hull", i, 0, [False, False]) for i in range(6)]
    records += [_record("obb", 0, 0, [])]  # a scene with nothing on the table: no grasp tried, no rate
    measurement = Measurement(records, summarise(records), compare(records), 12.0)
    settings = BenchmarkSettings.from_params(_params(layouts=["packed"], methods=["dsqnet_vis", "hull", "obb"],
                                                     objects=3))
    metrics = metrics_of(measurement, settings, {"seconds": 12.5, "workers": 1, "hardware": "a test machine"})
    assert metrics["layouts"]["packed"]["obb"]["success_rate"] is None
    assert not any(isinstance(v, float) and math.isnan(v) for v in _leaves(metrics))
    json.dumps(metrics, allow_nan=False)
    hull = metrics["comparisons"]["packed"]["hull"]
    assert hull["cleared"] == {"method_more": 6, "other_more": 0, "ties": 0, "p": 2 / 2**6}
    text = clear_table_section(metrics)
    assert "### Packed (6 scenes)" in text and "| **DSQNet + visibility** | 18/18 = 100.0 % [82, 100] |" in text
    assert "DSQNet + visibility clears more than visible points' convex hull: of 6 scenes shared" in text
    assert "cleared more 6:0, 0 tied (p = 0.0312)" in text and "a test machine" in text
    assert cleared_sentence("dsqnet_vis", "obb", metrics["comparisons"]["packed"]["obb"]).startswith(
        "No significant difference between DSQNet + visibility and bounding box on the table at p < 0.05")


def _leaves(node):
    if isinstance(node, dict):
        for v in node.values():
            yield from _leaves(v)
    elif isinstance(node, list):
        for v in node:
            yield from _leaves(v)
    else:
        yield node


def test_the_collision_geometry_cache_keeps_the_instances_of_two_seeds_apart() -> None:
    from dsq.clutter.runner import clutter_object, pool_object

    first, other = pool_object("thesis", "mug", 0, 0), pool_object("thesis", "mug", 0, 1)
    assert first.source == other.source  # one name for both seeds' instance
    a, b = clutter_object(first), clutter_object(other)
    assert a is not b and a.vertices.shape == first.mesh.vertices.shape
    extents = [np.ptp(o.vertices, axis=0) for o in (a, b)]
    assert np.abs(extents[0] - extents[1]).max() > 1e-3  # two sizes
    assert clutter_object(pool_object("thesis", "mug", 0, 0)) is a  # and each is built once
