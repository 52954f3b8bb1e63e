"""The grasp stage's physics sweep: its params, its jobs and its paired table."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from dsq.params_schema import ParamError
from dsq.sim.physics import TrialPhysics, torsional_friction
from dsq.trials.grasp_stage import TrialJob
from dsq.trials.sensitivity import SensitivitySettings, sensitivity_jobs, summarise_sensitivity
from dsq.trials.trial_stats import mcnemar_exact

METHODS = ("dsqnet_vis", "gt", "hull")


def _params(section: object) -> dict:
    return {"grasp": {"sensitivity": section}}


def test_no_section_means_no_sweep() -> None:
    sweep = SensitivitySettings.from_params({"grasp": {}}, METHODS)
    assert not sweep.active and sweep.physics() == {}


def test_one_constant_changes_at_a_time_and_the_defaults_are_skipped() -> None:
    sweep = SensitivitySettings.from_params(
        _params({"methods": ["gt"], "trials_per_object": 2, "finger_friction": [0.5, 0.8, 1.0],
                 "pad_radius_mm": [5, 8, 10]}), METHODS)
    physics = sweep.physics()
    assert list(physics) == ["finger mu 0.8", "finger mu 1", "pad radius 5 mm", "pad radius 10 mm"]
    assert physics["finger mu 0.8"] == TrialPhysics(finger_friction=0.8)
    assert physics["pad radius 5 mm"] == TrialPhysics(pad_radius=0.005)
    assert sweep.active


@pytest.mark.parametrize("section, key", [
    ({"methods": ["icp"], "trials_per_object": 1}, "grasp.sensitivity.methods"),
    ({"methods": ["gt"], "trials_per_object": -1}, "grasp.sensitivity.trials_per_object"),
    ({"methods": ["gt"], "trials_per_object": 1, "finger_friction": [0.0]}, "grasp.sensitivity.finger_friction"),
    ({"methods": ["gt"], "trials_per_object": 1, "pad_radius_mm": ["8"]}, "grasp.sensitivity.pad_radius_mm"),
    ({"methods": ["gt"], "friction": [0.8]}, "grasp.sensitivity"),
    ([0.8], "grasp.sensitivity"),
])
def test_a_bad_entry_is_one_line_naming_its_key(section: object, key: str) -> None:
    with pytest.raises(ParamError, match=f"'{key}'") as err:
        SensitivitySettings.from_params(_params(section), METHODS)
    assert "\n" not in str(err.value)


def _job(set_name: str, name: str, method: str, k: int) -> TrialJob:
    trial_id = f"{set_name}-{name}-{method}-{k:03d}"
    return TrialJob(trial_id, SimpleNamespace(set=set_name), method, 1000 + k, f"/logs/{trial_id}.mcap")


def test_the_jobs_rerun_the_first_placements_of_the_swept_methods(tmp_path: Path) -> None:
    main = [_job(s, "cube", m, k) for s in ("thesis", "household") for m in ("gt", "hull") for k in range(3)]
    sweep = SensitivitySettings(("gt",), 2, (1.0,), (5.0,))
    jobs = sensitivity_jobs(main, sweep, tmp_path)
    assert [j.trial_id for j in jobs] == [
        "finger-mu-1-thesis-cube-gt-000", "finger-mu-1-thesis-cube-gt-001",
        "pad-radius-5-mm-thesis-cube-gt-000", "pad-radius-5-mm-thesis-cube-gt-001"]
    assert [j.seed for j in jobs] == [1000, 1001, 1000, 1001]  # the main table's placements
    assert jobs[0].physics == TrialPhysics(finger_friction=1.0) and jobs[2].physics == TrialPhysics(pad_radius=0.005)
    assert all(Path(j.log_path).parent == tmp_path and Path(j.log_path).name == f"{j.trial_id}.mcap" for j in jobs)


def _row(trial_id: str, obj: str, seed: int, success: bool) -> dict:
    return {"trial_id": trial_id, "set": "thesis", "object": obj, "method": "gt", "seed": seed, "success": success}


def test_the_table_pairs_each_setting_with_the_defaults_on_the_same_placements() -> None:
    sweep = SensitivitySettings(("gt",), 4, (1.0,), ())
    # Default outcomes of 5 placements (the fifth is not swept), and the sweep's 4.
    main = [_row(f"thesis-cube-gt-{k:03d}", "cube", k, ok) for k, ok in enumerate([True, False, False, True, False])]
    swept = [_row(f"finger-mu-1-thesis-cube-gt-{k:03d}", "cube", k, ok)
             for k, ok in enumerate([True, True, True, False])]
    table = summarise_sensitivity(main, swept, sweep)
    assert [(r["setting"], r["successes"], r["trials"]) for r in table] == [("defaults", 2, 4), ("finger mu 1", 3, 4)]
    high = table[1]
    assert (high["default_successes"], high["only_this"], high["only_default"]) == (2, 2, 1)
    assert high["p"] == pytest.approx(mcnemar_exact(2, 1))
    assert high["finger_torsion_mm"] == pytest.approx(1000 * torsional_friction(1.0), abs=1e-3)
    assert table[0]["p"] == pytest.approx(1.0) and table[0]["only_this"] == table[0]["only_default"] == 0
