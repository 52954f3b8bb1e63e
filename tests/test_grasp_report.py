"""The grasp section of REPORT.md: its sentences follow the paired counts and p-values."""

from __future__ import annotations

from dsq.report.grasp_report import comparison_sentence, grasp_section


def _cmp(b: int, c: int, p: float, other: str = "obb") -> dict:
    return {"set": "thesis", "method": "dsqnet_vis", "other": other, "pairs": 140, "only_method": b, "only_other": c, "p": p}


def test_the_comparison_sentence_follows_the_numbers() -> None:
    assert comparison_sentence(_cmp(12, 1, 0.0034)).startswith("DSQNet + visibility is better than bounding box on the table")
    assert comparison_sentence(_cmp(1, 12, 0.0034)).startswith("DSQNet + visibility is worse than bounding box on the table")
    flat = comparison_sentence(_cmp(5, 3, 0.73))
    assert flat.startswith("No significant difference") and "better" not in flat and "worse" not in flat
    assert "only DSQNet + visibility succeeded on 12" in comparison_sentence(_cmp(12, 1, 0.0034))


def test_the_section_shows_every_set_the_thesis_counts_and_the_p_values() -> None:
    rate = {"success_rate": 0.5, "successes": 1, "trials": 2, "wilson_95": [0.1, 0.9], "failures": {},
            "diagnostic": False, "plan_ms_median": 30.0, "trial_wall_s_median": 1.0}
    grasp = {"sets": {"thesis": {"dsqnet_vis": rate, "obb": rate}, "household": {"dsqnet_vis": rate, "obb": rate}},
             "instances": {"thesis/cube-i0": {"object": "cube", "class": "box", "set": "thesis",
                                              "extents_m": [0.059, 0.059, 0.059], "mass_kg": 0.094}},
             "trials": 8, "seconds": 10.0, "hardware": "test machine", "workers": 2}
    per_object = [{"set": s, "object": o, "method": m, "successes": 1, "trials": 2, "rate": 0.5,
                   "wilson_low": 0.1, "wilson_high": 0.9}
                  for s, o in (("thesis", "cube"), ("thesis", "all"), ("household", "duck"), ("household", "all"))
                  for m in ("dsqnet_vis", "obb")]
    failures = [{"set": "thesis", "method": "dsqnet_vis", "trials": 2, "no_grasp": 1}]
    comparisons = [_cmp(0, 0, 1.0), {**_cmp(3, 0, 0.25), "set": "household"}]
    thesis = {"grasp": {"successes": 59, "trials": 70, "trials_per_object": 5, "per_object": {"cube": 5}}}
    text = grasp_section(grasp, per_object, failures, comparisons, thesis)
    assert "### Table 4.3 objects" in text and "### Meshes no one here made: set `household`" in text
    assert "| cube | 1 × 59 mm long, 94 g | 1/2 (0.10–0.90) | 1/2 (0.10–0.90) | 5/5 |" in text
    assert "The trials' own method is\n**DSQNet + visibility** (`dsqnet_vis`" in text
    assert "59/70" in text and "| household | bounding box on the table | 140 | 3 | 0 | 0.25 |" in text


def test_the_sensitivity_table_shows_each_setting_against_the_defaults() -> None:
    from dsq.report.grasp_report import sensitivity_table

    assert sensitivity_table([]) == ""
    row = {"setting": "finger mu 1", "finger_friction": 1.0, "pad_radius_mm": 8.0, "finger_torsion_mm": 5.333,
           "method": "gt", "successes": 9, "trials": 10, "wilson_low": 0.6, "wilson_high": 0.98,
           "default_successes": 7, "only_this": 3, "only_default": 1, "p": 0.625}
    text = sensitivity_table([row])
    assert "| finger mu 1 | 1 | 8 | 5.33 | ground truth | 9/10 (0.60–0.98) | 7/10 | 3 | 1 | 0.625 |" in text


def test_the_engine_table_counts_verdicts_and_lists_the_disagreements() -> None:
    from dsq.report.grasp_report import engine_table
    from dsq.trials.engine_agreement import summarise_agreement

    rows = [{"trial_id": f"thesis-cube-gt-{k:03d}", "set": "thesis", "method": "gt", "mujoco_verdict": m,
             "bullet_verdict": b} for k, (m, b) in enumerate([("held", "held"), ("held", "slipped_on_lift"),
                                                              ("dropped_in_transit", "dropped_in_transit"), (None, None)])]
    agreement = summarise_agreement(rows)
    gt = agreement["thesis"]["gt"]
    assert (gt["replayed"], gt["agree"]) == (3, 2) and gt["rate"] == 2 / 3
    assert gt["mujoco"] == {"slipped_on_lift": 0, "dropped_in_transit": 1, "held": 2}
    text = engine_table(agreement)
    assert "| thesis | ground truth | 3 | 2 | 66.7% | 2 / 0 / 1 | 1 / 1 / 1 |" in text
    assert "`thesis-cube-gt-001` (MuJoCo held, Bullet slipped on lift)" in text
    assert engine_table({}) == ""
