"""Several views refined, and several clouds recognised, in one batch: the padded parts no term
sees, each problem's result as it gets it alone, and the refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dsq.estimate.evidence import RunEvidence
from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import _padding_raw, refine_many, refine_runs, view_evidence, visibility_terms
from dsq.nets.sdsfn import decode
from dsq.shape.primitive import DSQ
from tests.conftest import ROOT, box_on_table, rigid

TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)
BOX = box_on_table(0.05, 0.06, 0.09)


def _grown(dsq: DSQ, factor: float, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> DSQ:
    """``dsq`` with its sizes times ``factor`` and moved by ``shift`` (m): a start to refine."""
    params, pose = dsq.params.copy(), dsq.pose.copy()
    params[:3] *= factor
    pose[:3, 3] += shift
    return DSQ(params, pose)


@pytest.fixture(scope="module")
def views(resting_box) -> list[tuple[np.ndarray, np.ndarray]]:
    """Two views of different objects: the rendered box, and the same cloud moved 30 cm aside and
    turned, as a second object of the scene (points (n, 3), camera (3,) each)."""
    points, camera = resting_box
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = points @ turn.T + [0.3, 0.0, 0.0]
    return [(points, camera), (moved, camera)]


def _close(a: list[DSQ], b: list[DSQ], tol: float = 2e-4) -> bool:
    return len(a) == len(b) and all(np.allclose(x.params, y.params, atol=tol) and np.allclose(x.pose, y.pose, atol=tol)
                                    for x, y in zip(a, b))


def test_a_padded_part_changes_no_term(resting_box) -> None:
    points, camera = resting_box
    for table in (None, TABLE):
        evidence = view_evidence(points, camera, table=table)
        start = _grown(BOX, 1.1, (0.004, 0.0, 0.0))
        params = torch.tensor(start.params, dtype=torch.float32)[None, None]
        pose = torch.tensor(evidence.frame @ start.pose, dtype=torch.float32)[None, None]
        alone = visibility_terms(params, pose, evidence)
        far_params, far_pose = decode(_padding_raw(evidence.scale)[None], torch.tensor([evidence.scale]))
        padded = visibility_terms(torch.cat([params, far_params[None]], dim=1), torch.cat([pose, far_pose[None]], dim=1),
                                  RunEvidence.stack([evidence], np.array([0]), torch.tensor([[True, False]])))
        for name in ("surface", "free", "silhouette", "table"):
            assert float(padded[name][0]) == pytest.approx(float(alone[name][0]), rel=1e-5, abs=1e-9), name


def test_the_far_part_is_far() -> None:
    params, pose = decode(_padding_raw(0.03)[None], torch.tensor([0.03]))
    assert np.linalg.norm(pose[0, :3, 3].numpy()) > 10.0 and float(params[0, :3].max()) < 0.01


def test_views_refined_together_get_what_each_gets_alone(views) -> None:
    (box_points, camera), (moved, _) = views
    turn = rigid(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0.3, 0.0, 0.0])
    moved_box = BOX.transformed(turn)
    # One part against two (the second view's union split in two halves), one alternative
    # against two, and the table known to both: one batch, padded to two parts.
    first = ([[_grown(BOX, 1.15, (0.005, 0.0, 0.0))]], view_evidence(box_points, camera, table=TABLE))
    halves = [_grown(moved_box, 0.6, (0.0, 0.0, 0.02)), _grown(moved_box, 0.6, (0.0, 0.0, -0.02))]
    second = ([halves, [_grown(moved_box, 1.1), _grown(moved_box, 0.2, (0.0, 0.0, 0.05))]],
              view_evidence(moved, camera, table=TABLE))
    together = refine_many([first, second], steps=8)
    for (unions, evidence), (refined, data) in zip([first, second], together):
        alone, alone_data = refine_runs(unions, evidence, steps=8)
        assert all(_close(a, b) for a, b in zip(refined, alone))
        np.testing.assert_allclose(data, alone_data, rtol=1e-3, atol=1e-7)
    # The batch did move the starts.
    assert not np.allclose(together[0][0][0][0].params, first[0][0][0].params, atol=1e-4)


def test_one_problem_takes_the_single_view_path_bit_for_bit(resting_box) -> None:
    points, camera = resting_box
    problem = ([[_grown(BOX, 1.15)]], view_evidence(points, camera))
    (refined, data), = refine_many([problem], steps=5)
    alone, alone_data = refine_runs(*problem, steps=5)
    assert np.array_equal(refined[0][0].params, alone[0][0].params) and np.array_equal(data, alone_data)


def test_views_that_differ_in_kind_are_refined_apart(views) -> None:
    (box_points, camera), (moved, _) = views
    turn = rigid(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0.3, 0.0, 0.0])
    with_table = ([[_grown(BOX, 1.1)]], view_evidence(box_points, camera, table=TABLE))
    without = ([[_grown(BOX.transformed(turn), 1.1)]], view_evidence(moved, camera))
    together = refine_many([with_table, without], steps=4)
    for problem, (refined, _) in zip([with_table, without], together):
        assert np.array_equal(refined[0][0].params, refine_runs(*problem, steps=4)[0][0][0].params)
    with pytest.raises(ValueError, match="differ in sample counts, table or completion"):
        RunEvidence.stack([with_table[1], without[1]], np.array([0, 1]), torch.ones(2, 1, dtype=torch.bool))


@pytest.fixture(scope="module")
def recogniser():
    from dsq.estimate.recognition import Recogniser

    return Recogniser.load(ROOT / "dsq" / "weights", "cpu", 0)


def test_clouds_recognised_together_get_what_each_gets_alone(views, recogniser) -> None:
    (box_points, camera), (moved, _) = views
    clouds = [box_points, moved, box_points[::2]]
    viewpoints = [camera, camera, None]
    tables = [TABLE, TABLE, None]
    together = recogniser.recognise_many(clouds, viewpoints, tables)
    for points, viewpoint, table, dsqs in zip(clouds, viewpoints, tables, together):
        alone = recogniser.recognise(points, viewpoint, table=table)
        assert _close(dsqs, alone)
        assert [d.label for d in dsqs] == [d.label for d in alone]
        assert all(abs(d.score - a.score) < 1e-5 for d, a in zip(dsqs, alone))
    assert recogniser.recognise_many([]) == []
    with pytest.raises(ValueError, match="one viewpoint and one table"):
        recogniser.recognise_many(clouds, viewpoints[:2], tables)
