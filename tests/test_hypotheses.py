"""Bent-tube hypotheses: the circle fit on rendered views, the refusals, and the choice between
the network's union and the tube by the visibility-consistent objective."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.config import load_params
from dsq.estimate.hypotheses import fit_arc, refine_with_hypotheses, tube_hypothesis
from dsq.estimate.visibility import refine_runs, view_evidence
from dsq.metrics.iou import iou_dsqs
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.render.views import render_mesh
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh
from tests.conftest import ROOT

RING, TUBE, ARC = 0.07, 0.018, 4.2  # a truncated torus of 240°
TORUS = DSQ.from_named(a1=TUBE, a2=TUBE, a3=RING * ARC / 2, e1=0.1, e2=1.0, b=1 / RING)
SPHERE = DSQ.from_named(a1=0.04, a2=0.04, a3=0.04, e1=1.0, e2=1.0)
CYLINDER = DSQ.from_named(a1=0.03, a2=0.03, a3=0.06, e1=0.1, e2=1.0)


def _views(dsq: DSQ, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    mesh = dsq_mesh(dsq, 48)
    labelled = LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))
    views, _ = render_mesh(labelled, name, RenderSettings.from_params(load_params(ROOT / "params.yaml")))
    return [(v.points.astype(np.float64), v.camera_pose[:3, 3].copy()) for v in views]


@pytest.fixture(scope="module")
def torus_views() -> list[tuple[np.ndarray, np.ndarray]]:
    return _views(TORUS, "test-torus")


def _blob(points: np.ndarray) -> DSQ:
    """What SDSFN tends to return for a strongly bent part: a fat, straight ellipsoid."""
    blob = DSQ.from_named(a1=0.05, a2=0.03, a3=0.08, e1=1.0, e2=1.0)
    blob.pose[:3, 3] = points.mean(axis=0)
    return blob


@pytest.mark.parametrize("index", [0, 6])
def test_the_circle_fit_recovers_the_ring(torus_views, index) -> None:
    points, camera = torus_views[index]
    arc = fit_arc(points, camera)
    assert arc is not None and arc.plausible
    assert abs(arc.radius - RING) < 0.1 * RING
    assert abs(arc.arc - ARC) < 0.5  # one view hides part of each end
    assert abs(arc.tube - TUBE) < 0.3 * TUBE
    assert abs(abs(arc.normal[1]) - 1.0) < 0.05  # it bends in its x–z plane: the ring's normal is y
    start = tube_hypothesis(points, camera, label="part0")
    assert start is not None and start.label == "part0"
    assert iou_dsqs([start], [TORUS]) > 0.55


def test_straight_and_round_shapes_get_no_tube() -> None:
    for dsq, name in ((CYLINDER, "test-cylinder"), (SPHERE, "test-sphere")):
        for points, camera in _views(dsq, name)[::5]:
            assert tube_hypothesis(points, camera) is None, name


def test_too_few_or_collinear_points_give_no_fit() -> None:
    line = np.linspace([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], 50)
    assert fit_arc(line[:10], np.array([0.0, 0.0, 0.6])) is None
    assert tube_hypothesis(line, np.array([0.0, 0.0, 0.6])) is None


def test_the_objective_picks_the_tube_over_a_straight_blob(torus_views) -> None:
    points, camera = torus_views[0]
    labels = np.zeros(len(points), dtype=np.int64)
    blob = _blob(points)
    with_tube = refine_with_hypotheses(points, labels, [blob], camera)
    without = refine_with_hypotheses(points, labels, [blob], camera, tubes=False)
    assert iou_dsqs(without, [TORUS]) < 0.4
    assert iou_dsqs(with_tube, [TORUS]) > 0.8
    assert with_tube[0].params[6] > 0.5 / RING  # bent


def test_a_good_estimate_is_kept(torus_views) -> None:
    points, camera = torus_views[0]
    labels = np.zeros(len(points), dtype=np.int64)
    exact = refine_with_hypotheses(points, labels, [TORUS], camera)
    assert iou_dsqs(exact, [TORUS]) > 0.85


def test_refine_runs_compares_data_terms_and_is_deterministic(torus_views) -> None:
    points, camera = torus_views[0]
    evidence = view_evidence(points, camera)
    runs = [[_blob(points)], [TORUS]]
    refined, data = refine_runs(runs, evidence, steps=5)
    again, data_again = refine_runs(runs, evidence, steps=5)
    assert data.shape == (2,) and data[1] < data[0]
    assert np.array_equal(data, data_again) and np.array_equal(refined[0][0].params, again[0][0].params)
    with pytest.raises(ValueError, match="same number of parts"):
        refine_runs([[TORUS], [TORUS, TORUS]], evidence)
