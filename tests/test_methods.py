"""The method registry (dsq/methods.py): one entry per name, each with the code behind it,
and the per-cloud context that charges shared steps to every method that used them."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dsq.methods import HEADLINE, METHODS, OOD_TABLES, TABLES, Method, label, table_methods


def test_every_method_has_its_code_and_nothing_else_does() -> None:
    from dsq.estimate.methods import ESTIMATORS
    from dsq.eval.external import NAIVE_SHAPES
    from dsq.trials.trial import POINT_PLANNERS

    estimate = {n for n, m in METHODS.items() if m.kind == "estimate"}
    assert set(ESTIMATORS) == estimate
    points = {n for n, m in METHODS.items() if m.kind == "points"}
    assert set(NAIVE_SHAPES) == {n for n in points if set(OOD_TABLES) & set(METHODS[n].tables)}
    assert set(POINT_PLANNERS) == {n for n in points if "trials" in METHODS[n].tables}
    assert {n for n, m in METHODS.items() if m.kind == "truth"} == {"gt", "ceiling"}
    # The ceiling is scored in the out-of-distribution tables only (dsq/eval/evaluation.py).
    assert set(METHODS["ceiling"].tables) == set(OOD_TABLES)


def test_tables_and_labels() -> None:
    assert table_methods("primitives") == ("sdsfn", "optim", "sdsfn_refined", "sdsfn_vis", "optim_vis")
    assert table_methods("objects") == ("dsqnet", "icp", "dsqnet_vis", "dsqnet_comp")
    assert set(table_methods("trials")) == {"dsqnet_vis", "seg_optim", "gt", "hull", "obb", "raw"}
    assert table_methods("free_pose") == ("dsqnet", "dsqnet_vis", "dsqnet_comp", "sdsfn", "completion", "ceiling",
                                          "hull", "box")
    assert table_methods("tabletop") == ("dsqnet", "dsqnet_vis", "dsqnet_vis_no_table", "dsqnet_comp", "sdsfn",
                                         "completion", "ceiling", "hull", "obb")
    # the completion network is scored as an occupancy field, in the out-of-distribution tables only
    assert METHODS["completion"].kind == "occupancy" and set(METHODS["completion"].tables) == set(OOD_TABLES)
    for table, name in HEADLINE.items():
        assert name in table_methods(table)
    labels = [m.label for m in METHODS.values()]
    assert len(set(labels)) == len(labels)
    assert label("dsqnet_vis") == "DSQNet + visibility"
    with pytest.raises(ValueError, match="unknown table 'trial'"):
        table_methods("trial")
    assert all(set(m.tables) <= set(TABLES) for m in METHODS.values())


def test_a_method_with_an_unknown_table_or_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown tables or needs"):
        Method("x", "X", "x", ("table 9",))
    with pytest.raises(ValueError, match="unknown kind"):
        Method("x", "X", "x", ("objects",), kind="magic")


def test_the_trials_and_evaluate_run_one_estimator_under_one_name() -> None:
    """The trials' method is evaluate's ``dsqnet_vis`` row: the same estimator function."""
    from dsq.estimate.methods import ESTIMATORS
    from dsq.trials.grasp_stage import _estimator

    assert HEADLINE["trials"] == "dsqnet_vis" and "dsqnet_vis" in table_methods("objects")
    assert _estimator("dsqnet_vis", None) is not None and ESTIMATORS["dsqnet_vis"].__name__ == "_dsqnet_vis"
    assert _estimator("obb", None) is None and _estimator("gt", None) is None


def _context():
    from dsq.config import load_params
    from dsq.estimate.methods import CloudEstimates, EstimateSettings
    from tests.conftest import ROOT

    settings = EstimateSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))
    return CloudEstimates(np.zeros((10, 3)), None, settings)


def test_a_shared_step_is_built_once_and_charged_to_each_user() -> None:
    c = _context()
    builds = []

    def shared() -> str:
        builds.append(1)
        time.sleep(0.05)
        return "s"

    def first() -> str:
        c.step("shared", shared)
        time.sleep(0.02)
        return "a"

    def second() -> str:
        c.step("shared", shared)
        c.step("first", first)  # builds on the first (already built): its time, and the shared step's once
        time.sleep(0.03)
        return "b"

    assert c.step("first", first) == "a" and c.step("second", second) == "b"
    assert builds == [1]
    assert c.seconds("shared") == pytest.approx(0.05, abs=0.02)
    assert c.seconds("first") == pytest.approx(0.07, abs=0.03)
    # second: its own 0.03 + first's own 0.02 + shared 0.05, counted once.
    assert c.seconds("second") == pytest.approx(0.10, abs=0.04)
    assert c.seconds("second") - c.seconds("first") == pytest.approx(0.03, abs=0.02)


def test_a_method_without_the_viewpoint_it_needs_is_refused() -> None:
    c = _context()
    with pytest.raises(ValueError, match="needs the viewpoint"):
        c.estimate("optim_vis")
    with pytest.raises(ValueError, match="no estimator for method 'hull'"):
        c.estimate("hull")
