"""The gradient-descent baseline and the network parameterisation it searches through."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dsq.estimate.optimisation import MAX_STARTS, fit_by_optimisation, fitting_loss_cm2, refine, start_guesses
from dsq.metrics.iou import iou_dsqs
from dsq.nets.sdsfn import A_MIN, KAPPA_FLOOR, decode, encode
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface


def test_encode_inverts_decode() -> None:
    gen = torch.Generator().manual_seed(0)
    raw = 0.5 * torch.randn(64, 17, generator=gen, dtype=torch.float64)
    scale = 0.02 + 0.05 * torch.rand(64, generator=gen, dtype=torch.float64)
    params, pose = decode(raw, scale)
    params2, pose2 = decode(encode(params, pose, scale), scale)
    assert torch.allclose(params, params2, atol=1e-8)
    assert torch.allclose(pose, pose2, atol=1e-12)


def test_encode_handles_bounds_and_unbent_shapes() -> None:
    # A box (e = 0.1, on the bound), a cone (k = −1, on the bound), both unbent, and a thin
    # tube at the smallest size (a = A_MIN), bent.
    params = torch.tensor([[0.03, 0.02, 0.05, 0.1, 0.1, 0.0, 0.0, 0.0],
                           [0.02, 0.02, 0.06, 0.1, 1.0, -1.0, 0.0, 0.0],
                           [A_MIN, A_MIN, 0.04, 0.2, 1.0, 0.0, 10.0, 0.0]], dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64).expand(3, 4, 4).clone()
    scale = torch.full((3,), 0.04, dtype=torch.float64)
    raw = encode(params, pose, scale)
    assert torch.isfinite(raw).all()
    back, _ = decode(raw, scale)
    assert torch.allclose(back[:, :6], params[:, :6], atol=3e-4)
    assert (back[:2, 6] < 0.02 * 1.0 / 0.02).all()  # b is tiny but non-zero …
    assert torch.allclose(raw[:2, 6:8].norm(dim=-1), torch.full((2,), KAPPA_FLOOR, dtype=torch.float64))  # … so it has a gradient
    assert torch.allclose(back[2, 6], params[2, 6], rtol=1e-3)


def test_start_guesses_are_valid_and_distinct() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3)) * [0.02, 0.01, 0.05]
    params, poses = start_guesses(points, MAX_STARTS)
    assert params.shape == (MAX_STARTS, 8) and poses.shape == (MAX_STARTS, 4, 4)
    for p, T in zip(params, poses):
        DSQ(p, T).validate()
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    assert len({tuple(np.round(T[:3, 2], 6)) + (p[3],) for p, T in zip(params, poses)}) == MAX_STARTS
    with pytest.raises(ValueError):
        start_guesses(points, MAX_STARTS + 1)


def _visible(dsq: DSQ, direction: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    points, normals = sample_surface(dsq, 8000, np.random.default_rng(seed))
    seen = points[normals @ direction < 0]
    return seen[np.random.default_rng(seed + 1).choice(len(seen), count, replace=False)]


def test_optimisation_recovers_a_fully_seen_shape() -> None:
    torch.set_num_threads(1)
    truth = DSQ.from_named(a1=0.03, a2=0.02, a3=0.06, e1=0.1, e2=1.0, k=0.0, b=0.0, alpha=0.0)
    points, _ = sample_surface(truth, 512, np.random.default_rng(0))
    fit = fit_by_optimisation([points], iterations=300)[0]
    assert fit.loss_cm2 < 0.01
    assert iou_dsqs([fit.dsq], [truth]) > 0.9
    assert np.isclose(fit.loss_cm2, fitting_loss_cm2(points, [fit.dsq]), rtol=1e-6)


def test_batched_runs_equal_single_runs() -> None:
    torch.set_num_threads(1)
    a = DSQ.from_named(a1=0.03, a2=0.03, a3=0.03, e1=1.0, e2=1.0, k=0.0, b=0.0, alpha=0.0)
    b = DSQ.from_named(a1=0.05, a2=0.02, a3=0.04, e1=0.1, e2=0.1, k=0.0, b=0.0, alpha=0.0)
    clouds = [_visible(a, np.array([1.0, 0.0, 0.0]), 200), _visible(b, np.array([0.3, 1.0, 0.2]), 200)]
    together = fit_by_optimisation(clouds, starts=3, iterations=40)
    alone = [fit_by_optimisation([c], starts=3, iterations=40)[0] for c in clouds]
    for t, s in zip(together, alone):
        assert np.allclose(t.dsq.params, s.dsq.params, atol=1e-9)
        assert np.allclose(t.dsq.pose, s.dsq.pose, atol=1e-9)


def test_refine_lowers_the_visible_loss_and_keeps_a_good_start() -> None:
    torch.set_num_threads(1)
    truth = DSQ.from_named(a1=0.03, a2=0.02, a3=0.05, e1=0.5, e2=0.8, k=0.2, b=0.0, alpha=0.0)
    points = _visible(truth, np.array([1.0, 0.4, 0.1]) / np.linalg.norm([1.0, 0.4, 0.1]), 256)
    start = DSQ(truth.params * np.array([1.1, 0.9, 1.05, 1, 1, 1, 1, 1]), truth.pose)
    before = fitting_loss_cm2(points, [start])
    after = refine([points], [start], steps=40)[0]
    assert after.loss_cm2 < before
    assert iou_dsqs([after.dsq], [truth]) > 0.8
