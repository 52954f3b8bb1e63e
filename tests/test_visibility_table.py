"""The table term of the visibility-consistent refinement: the plane in the canonical frame, the
term on shapes resting on, sunk into and floating above it, its gradient, a descent onto the
table, and the estimators with and without it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dsq.cloud.frames import apply_transform
from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import (
    VisibilityWeights,
    canonical_plane,
    refine_runs,
    refine_union,
    surface_grid,
    view_evidence,
    visibility_terms,
)
from dsq.shape.primitive import DSQ
from tests.conftest import ROOT, box_on_table, rigid

TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)
#: The box the clouds below are of: 5 × 6 × 9 cm, standing on z = 0.
BOX = box_on_table(0.05, 0.06, 0.09)


@pytest.fixture(scope="module")
def top_face() -> tuple[np.ndarray, np.ndarray]:
    """The top face of a 6 cm box on z = 0 seen from straight above (its sides edge-on), the only
    evidence of how far down the box goes: points (n, 3), camera (3,)."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.03, 0.03, size=(1500, 2))
    return np.column_stack([xy, 0.06 + rng.normal(0.0, 0.0005, len(xy))]), np.array([0.0, 0.0, 0.6])


def _lifted(dsq: DSQ, dz: float) -> DSQ:
    pose = dsq.pose.copy()
    pose[2, 3] += dz
    return DSQ(dsq.params.copy(), pose)


def _table_term(dsq: DSQ, evidence) -> float:
    params = torch.tensor(dsq.params, dtype=torch.float32)
    pose = torch.tensor(evidence.frame @ dsq.pose, dtype=torch.float32)
    return float(visibility_terms(params[None, None], pose[None, None], evidence)["table"][0])


def _lowest(dsqs: list[DSQ]) -> float:
    """The lowest z (m) of the union's surface grid."""
    grid = surface_grid(torch.from_numpy(np.stack([d.params for d in dsqs])),
                        torch.from_numpy(np.stack([d.pose for d in dsqs])))
    return float(grid[..., 2].min())


def test_the_plane_moves_into_the_canonical_frame(resting_box) -> None:
    points, camera = resting_box
    plane = TablePlane.from_array(np.array([0.1, -0.2, 1.0, 0.03]))
    evidence = view_evidence(points, camera, table=plane)
    normal, offset = canonical_plane(plane, evidence.frame)
    canonical = apply_transform(evidence.frame, points)
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    assert np.allclose(canonical @ normal + offset, plane.height(points), atol=1e-12)
    stored_normal, stored_offset = evidence.table
    assert np.allclose(stored_normal.numpy(), normal, atol=1e-7) and stored_offset == offset


def test_the_table_term_is_zero_on_the_table_and_positive_off_it(resting_box) -> None:
    points, camera = resting_box
    evidence = view_evidence(points, camera, table=TABLE)
    assert _table_term(BOX, evidence) < 1e-10
    sunk, floating = _table_term(_lifted(BOX, -0.01), evidence), _table_term(_lifted(BOX, 0.02), evidence)
    assert sunk > 1e-4 and floating > 1e-4
    assert _table_term(_lifted(BOX, 0.04), evidence) > floating  # farther off, dearer
    assert _table_term(BOX, view_evidence(points, camera)) == 0.0  # no table, no term


def test_the_table_leaves_the_other_terms_and_the_draws_alone(resting_box) -> None:
    points, camera = resting_box
    plain, tabled = view_evidence(points, camera), view_evidence(points, camera, table=TABLE)
    assert plain.table is None and torch.equal(plain.observed, tabled.observed) and torch.equal(plain.free, tabled.free)
    start = _lifted(BOX, 0.01)
    params = torch.tensor(start.params, dtype=torch.float32)[None, None]
    pose = torch.tensor(plain.frame @ start.pose, dtype=torch.float32)[None, None]
    a, b = visibility_terms(params, pose, plain), visibility_terms(params, pose, tabled)
    assert all(torch.equal(a[k], b[k]) for k in ("surface", "free", "silhouette"))
    # Weight 0 switches the term off: the descent is the one without a table, bit for bit.
    off = refine_union([start], tabled, steps=5, weights=VisibilityWeights(table=0.0))
    without = refine_union([start], plain, steps=5)
    assert np.array_equal(off[0].params, without[0].params) and np.array_equal(off[0].pose, without[0].pose)


@pytest.mark.parametrize("dz,sign", [(0.02, 1.0), (-0.01, -1.0)], ids=["floating", "sunk"])
def test_the_gradient_in_height_points_back_to_the_table(resting_box, dz: float, sign: float) -> None:
    points, camera = resting_box
    evidence = view_evidence(points, camera, table=TABLE)
    frame = torch.tensor(evidence.frame, dtype=torch.float32)  # the terms work in float32
    params = torch.tensor(BOX.params, dtype=torch.float32)[None, None]

    def term(z: torch.Tensor) -> torch.Tensor:
        pose = torch.tensor(BOX.pose, dtype=torch.float32)
        pose[2, 3] = pose[2, 3] + z
        return visibility_terms(params, (frame @ pose)[None, None], evidence)["table"][0]

    z = torch.tensor(dz, requires_grad=True)
    (grad,) = torch.autograd.grad(term(z), z)
    eps = 1e-3
    numeric = (float(term(torch.tensor(dz + eps))) - float(term(torch.tensor(dz - eps)))) / (2 * eps)
    assert np.sign(float(grad)) == sign and abs(float(grad)) > 1e-3
    assert float(grad) == pytest.approx(numeric, rel=0.02)


def test_the_data_terms_of_the_runs_include_the_table(resting_box) -> None:
    """Hypothesis selection compares data terms: with a table they include it."""
    points, camera = resting_box
    runs = [[BOX], [_lifted(BOX, 0.02)]]
    evidence = view_evidence(points, camera, table=TABLE)
    _, plain = refine_runs(runs, view_evidence(points, camera), steps=0)
    decoded, tabled = refine_runs(runs, evidence, steps=0)  # no step: the starts, through the network's encoding
    expected = [_table_term(union[0], evidence) for union in decoded]
    assert np.allclose(tabled - plain, expected, rtol=1e-3, atol=1e-9)
    assert tabled[1] - plain[1] > 1e-3 > tabled[0] - plain[0]


def test_the_table_brings_a_floating_estimate_down(top_face) -> None:
    """Seen from above, a box 2 cm short of the table explains the view as well as the true one;
    the table term alone extends it down onto the table."""
    points, camera = top_face
    start = DSQ.from_named(pose=rigid(np.eye(3), [0.0, 0.0, 0.04]), a1=0.03, a2=0.03, a3=0.02, e1=0.1, e2=0.1)
    assert _lowest([start]) == pytest.approx(0.02)
    weights = VisibilityWeights(prior=0.0)
    without = refine_union([start], view_evidence(points, camera), steps=80, lr=0.02, weights=weights)
    with_table = refine_union([start], view_evidence(points, camera, table=TABLE), steps=80, lr=0.02, weights=weights)
    assert _lowest(without) > 0.015, _lowest(without)
    assert abs(_lowest(with_table)) < 0.003, _lowest(with_table)


@pytest.fixture(scope="module")
def recogniser():
    from dsq.estimate.recognition import Recogniser

    return Recogniser.load(ROOT / "dsq" / "weights", "cpu", 0)


def _estimates(points, camera, recogniser, table=None):
    from dsq.config import load_params
    from dsq.estimate.methods import CloudEstimates, EstimateSettings

    settings = EstimateSettings.from_params(load_params(ROOT / "params.yaml"))
    return CloudEstimates(points, camera, settings, recogniser, "test", table=table)


def _same(a: list[DSQ], b: list[DSQ]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x.params, y.params) and np.array_equal(x.pose, y.pose)
                                    for x, y in zip(a, b))


def test_dsqnet_vis_no_table_is_dsqnet_vis_without_the_table(resting_box, recogniser) -> None:
    points, camera = resting_box
    plain = _estimates(points, camera, recogniser).estimate("dsqnet_vis")
    # Without a table: the same DSQs, in a context of its own and in one shared with dsqnet_vis.
    assert _same(_estimates(points, camera, recogniser).estimate("dsqnet_vis_no_table"), plain)
    shared = _estimates(points, camera, recogniser)
    assert _same(shared.estimate("dsqnet_vis_no_table"), shared.estimate("dsqnet_vis"))
    # With one: dsqnet_vis uses it, dsqnet_vis_no_table is still the estimate without it.
    tabled = _estimates(points, camera, recogniser, TABLE)
    assert _same(tabled.estimate("dsqnet_vis_no_table"), plain)
    assert not _same(tabled.estimate("dsqnet_vis"), plain)
    assert tabled.seconds("dsqnet_vis_no_table") > 0.0


def test_the_recogniser_takes_the_table(resting_box, recogniser) -> None:
    points, camera = resting_box
    assert _same(recogniser.recognise(points, camera, table=None), recogniser.recognise(points, camera))
    on_table = recogniser.recognise(points, camera, table=TABLE)
    assert not _same(on_table, recogniser.recognise(points, camera))
    assert abs(_lowest(on_table)) < 0.002
