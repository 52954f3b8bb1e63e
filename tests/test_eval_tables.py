"""Evaluation bookkeeping: sample choice, summary tables, reference figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsq.eval.samples import pick_views
from dsq.eval.tables import headline, summarise
from dsq.report.thesis import ThesisFileError, load_thesis, thesis_mean
from dsq.tables import read_csv, write_csv

ROOT = Path(__file__).resolve().parents[1]


def test_views_are_seeded_distinct_and_per_object() -> None:
    views = pick_views(0, "box-0003", list(range(16)), 3)
    assert views == sorted(views) and len(set(views)) == 3
    assert views == pick_views(0, "box-0003", list(range(16))[::-1], 3)
    assert pick_views(1, "box-0003", list(range(16)), 3) != views or pick_views(2, "box-0003", list(range(16)), 3) != views
    assert pick_views(0, "box-0003", [4, 9], 3) == [4, 9]


def _rows() -> list[dict]:
    rows = []
    for cls, ious in (("box", {"sdsfn": [0.8, 0.6], "optim": [0.4, 0.2], "sdsfn_refined": [0.7, 0.7],
                               "sdsfn_vis": [0.9, 0.7], "optim_vis": [0.6, 0.4]}),
                      ("cone", {"sdsfn": [0.9, 0.9], "optim": [0.5, 0.3], "sdsfn_refined": [0.8, 0.6],
                                "sdsfn_vis": [0.9, 0.8], "optim_vis": [0.5, 0.5]})):
        for method, values in ious.items():
            for i, v in enumerate(values):
                rows.append({"sample_id": f"{cls}-{i}", "class": cls, "method": method, "table": "primitives",
                             "iou": v, "fit_loss_cm2": 0.01 * (i + 1), "time_ms": 10.0 * (i + 1)})
    return rows


def test_summary_statistics_and_headline(tmp_path: Path) -> None:
    summary = summarise(_rows(), "primitives", ["box", "cone", "mug"])
    assert [r["class"] for r in summary] == ["box", "cone", "all"]
    box = summary[0]
    assert box["count"] == 2 and np.isclose(box["sdsfn_iou_mean"], 0.7) and np.isclose(box["sdsfn_iou_std"], 0.1)
    assert np.isclose(box["optim_time_ms_median"], 15.0) and np.isclose(box["optim_fit_loss_cm2"], 0.015)
    overall = summary[-1]
    assert overall["count"] == 4 and np.isclose(overall["sdsfn_iou_mean"], 0.8)
    top = headline({"primitives": summary})["primitives"]
    assert np.isclose(top["sdsfn_minus_optim"], 0.8 - 0.35)
    assert np.isclose(top["sdsfn_vis_minus_sdsfn"], 0.825 - 0.8) and np.isclose(top["optim_vis_minus_optim"], 0.15)
    write_csv(summary, tmp_path / "t.csv")
    back = read_csv(tmp_path / "t.csv")
    assert [r["class"] for r in back] == ["box", "cone", "all"]
    assert all(np.isclose(back[i][k], summary[i][k], rtol=1e-5) for i in range(3) for k in summary[i] if k != "class")


def test_unequal_sample_counts_are_refused() -> None:
    rows = _rows()[1:]
    with pytest.raises(ValueError, match="different sample counts"):
        summarise(rows, "primitives", ["box", "cone"])


def test_reference_file_loads_and_bad_values_are_named(tmp_path: Path) -> None:
    thesis = load_thesis(ROOT / "references/thesis.yaml")
    assert set(thesis["primitives"]) == {"sdsfn", "optim"} and set(thesis["objects"]) == {"dsqnet", "icp"}
    assert len(thesis["objects"]["dsqnet"]) == 12
    assert thesis["grasp"]["successes"] == 59 and thesis["grasp"]["trials"] == 70
    assert thesis["grasp"]["per_object"]["dumbbell"] == 1 and len(thesis["grasp"]["per_object"]) == 14
    # The means that docs/ and the thesis quote, recomputed from the transcribed rows.
    assert thesis_mean(thesis, "primitives", "sdsfn") == pytest.approx(0.854, abs=5e-4)
    assert thesis_mean(thesis, "primitives", "optim") == pytest.approx(0.495, abs=5e-4)
    assert thesis_mean(thesis, "objects", "dsqnet") == pytest.approx(0.837, abs=5e-4)
    assert thesis_mean(thesis, "objects", "icp") == pytest.approx(0.6835, abs=1e-4)  # quoted as 0.684
    assert thesis["times"]["primitives"] == {"sdsfn": 0.023, "optim": 21.43}
    bad = tmp_path / "bad.yaml"
    bad.write_text("table_4_1:\n  sdsfn: {box: 1.7}\n")
    with pytest.raises(ThesisFileError, match=r"table_4_1\.sdsfn\.box"):
        load_thesis(bad)
    with pytest.raises(ThesisFileError, match="not found"):
        load_thesis(tmp_path / "missing.yaml")
    bad.write_text("table_4_3:\n  real_robot: {successes: 9, trials: 10, trials_per_object: 5, per_object: {a: 5, b: 5}}\n")
    with pytest.raises(ThesisFileError, match="do not add up"):
        load_thesis(bad)
    bad.write_text("times_s:\n  table_4_1: {sdsfn: -1}\n")
    with pytest.raises(ThesisFileError, match=r"times_s\.table_4_1\.sdsfn"):
        load_thesis(bad)


def test_the_visibility_sentence_follows_the_numbers() -> None:
    from dsq.report.reporting import _visibility_sentence

    better = _visibility_sentence({"SDSFN": (0.80, 0.70)})
    worse = _visibility_sentence({"SDSFN": (0.70, 0.80)})
    same = _visibility_sentence({"SDSFN": (0.702, 0.700)})
    assert "helps" in better and "+0.100" in better
    assert "hurts" in worse and "-0.100" in worse
    assert "no real change" in same


def test_the_thesis_sentence_flips_with_the_numbers() -> None:
    from dsq.report.reporting import _thesis_point_sentence

    as_thesis = _thesis_point_sentence(0.03, 0.27, 0.58, 0.77)
    assert "yet its full shape is worse" in as_thesis and "as the thesis says" in as_thesis
    flipped = _thesis_point_sentence(0.03, 0.27, 0.80, 0.77)
    assert "better" in flipped and "not borne out" in flipped and "worse" not in flipped
    looser = _thesis_point_sentence(0.30, 0.27, 0.58, 0.77)
    assert "less closely" in looser and "yet" not in looser


def test_the_thesis_comparison_gives_differences_and_marks() -> None:
    from dsq.report.reporting import _beside_thesis, _difference_table

    thesis = {"primitives": {"sdsfn": {"box": 0.80, "cone": 0.90}}}
    rows = [{"class": "box", "sdsfn_iou_mean": 0.78}, {"class": "cone", "sdsfn_iou_mean": 0.70},
            {"class": "all", "sdsfn_iou_mean": 0.74}]
    table = _difference_table(rows, "primitives", thesis, (("sdsfn", "sdsfn"),))
    lines = table.splitlines()
    assert "| box | 0.800 | 0.780 | -0.020 ✓ |" in lines
    assert "| cone | 0.900 | 0.700 | -0.200 |" in lines
    assert "| **all** | 0.850 | 0.740 | -0.110 |" in lines
    sentence = _beside_thesis({"sdsfn": 0.74}, thesis, "primitives", (("sdsfn", "sdsfn"),))
    assert "below" in sentence and "-0.110" in sentence
    assert "above" in _beside_thesis({"sdsfn": 0.90}, thesis, "primitives", (("sdsfn", "sdsfn"),))
    assert _difference_table(rows, "primitives", {}, (("sdsfn", "sdsfn"),)) == ""


def _ood_rows(diffs: dict[str, list[float]]) -> list[dict]:
    """Free-pose rows: per mesh and view, hull 0.5, box 0.3, the ceiling 0.8 and DSQNet +
    visibility 0.5 + the given difference (the other methods 0.4)."""
    from dsq.methods import table_methods

    rows = []
    for mesh, values in diffs.items():
        for view, d in enumerate(values):
            iou = {"hull": 0.5, "box": 0.3, "ceiling": 0.8, "dsqnet_vis": 0.5 + d}
            for m in table_methods("free_pose"):
                rows.append({"sample_id": f"free_pose/{mesh}/s{view:02d}", "object_id": mesh, "class": mesh,
                             "method": m, "table": "free_pose", "iou": iou.get(m, 0.4), "fit_loss_cm2": 0.0,
                             "time_ms": 1.0})
    return rows


def test_the_comparison_with_the_best_naive_completion_is_paired_by_mesh() -> None:
    from dsq.eval.tables import naive_comparison, summarise

    rows = _ood_rows({"a": [0.1, 0.3], "b": [0.2, 0.2], "c": [0.0, 0.0], "d": [0.4, 0.4]})
    out = naive_comparison(rows, "free_pose", seed=0)
    assert out["best_naive"] == "hull" and out["meshes"] == 4 and out["samples"] == 8
    assert out["difference"] == pytest.approx(0.2) and out["difference_per_mesh"] == pytest.approx(0.2)
    low, high = out["ci95"]
    # Resampling 4 per-mesh differences {0.2, 0.2, 0.0, 0.4}: the mean stays within [0, 0.4].
    assert 0.0 <= low < 0.2 < high <= 0.4
    assert out["of_ceiling"] == pytest.approx(0.7 / 0.8)
    assert naive_comparison(rows, "free_pose", seed=0) == out  # seeded
    summary = summarise(rows, "free_pose", ["a", "b", "c", "d"])
    assert summary[-1]["dsqnet_vis_of_ceiling"] == pytest.approx(0.7 / 0.8)
    # Equal shapes everywhere: no difference, a zero-width interval.
    same = naive_comparison(_ood_rows({"a": [0.0], "b": [0.0]}), "free_pose", seed=0)
    assert same["difference"] == 0.0 and same["ci95"] == [0.0, 0.0]
