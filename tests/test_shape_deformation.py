"""Deformation maths: round trips, the b → 0 limit, and the Jacobian against differences."""

from __future__ import annotations

import numpy as np
import torch

from dsq.shape.deformation import bend, deform, deformation_jacobian, unbend, undeform
from dsq.shape.primitive import DSQ


def _points(rng: np.random.Generator, dsq: DSQ, n: int = 500) -> np.ndarray:
    a = dsq.params[:3]
    return rng.uniform(-1, 1, size=(n, 3)) * a * 0.99


def test_round_trip(general_dsq: DSQ) -> None:
    rng = np.random.default_rng(0)
    u = _points(rng, general_dsq)
    back, valid = undeform(deform(u, general_dsq.params), general_dsq.params)
    assert valid.all()
    assert np.abs(back - u).max() < 1e-6


def test_bend_is_identity_at_zero_curvature() -> None:
    params = DSQ.from_named(a1=0.05, a2=0.05, a3=0.1, e1=1, e2=1, b=0.0, alpha=0.3).params
    u = np.random.default_rng(1).normal(size=(50, 3)) * 0.05
    assert np.allclose(bend(u, params), u, atol=1e-15)
    assert np.allclose(unbend(u, params), u, atol=1e-15)


def test_small_curvature_branch_matches_exact_inverse() -> None:
    """Below the switch the inverse uses its first-order form; it must agree with the exact
    atan2 form (still accurate in float64 at this b) to far below a micrometre."""
    b = 0.9e-6
    params = DSQ.from_named(a1=0.05, a2=0.05, a3=0.1, e1=1, e2=1, b=b).params
    p = np.random.default_rng(2).normal(size=(50, 3)) * 0.05
    z_exact = np.arctan2(b * p[:, 2], 1 - b * p[:, 0]) / b
    x_exact = 1 / b - np.sqrt(p[:, 2] ** 2 + (1 / b - p[:, 0]) ** 2)
    got = unbend(p, params)
    assert np.abs(got[:, 2] - z_exact).max() < 1e-12
    assert np.abs(got[:, 0] - x_exact).max() < 1e-9  # the 1/b form itself loses ~1e-10 here


def test_bend_matches_closed_form() -> None:
    """Against DESIGN.md §2 written directly with 1/b (safe for b well away from 0)."""
    b, alpha = 8.0, 0.6
    params = DSQ.from_named(a1=0.05, a2=0.05, a3=0.1, e1=1, e2=1, b=b, alpha=alpha).params
    u = np.random.default_rng(3).normal(size=(40, 3)) * 0.03
    c, s = np.cos(alpha), np.sin(alpha)
    xr, yr = c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1]
    g = u[:, 2] * b
    xb, zb = 1 / b - np.cos(g) * (1 / b - xr), np.sin(g) * (1 / b - xr)
    expected = np.stack([c * xb - s * yr, s * xb + c * yr, zb], -1)
    assert np.abs(bend(u, params) - expected).max() < 1e-12


def test_taper_past_tip_is_invalid() -> None:
    params = DSQ.from_named(a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1, k=-1).params
    _, valid = undeform(np.array([[0.0, 0.0, 0.049], [0.0, 0.0, 0.051]]), params)
    assert valid.tolist() == [True, False]


def test_jacobian_matches_finite_differences(general_dsq: DSQ) -> None:
    rng = np.random.default_rng(4)
    u = _points(rng, general_dsq, 40)
    jac = deformation_jacobian(u, general_dsq.params)
    h = 1e-6
    numeric = np.stack(
        [
            (deform(u + h * e, general_dsq.params) - deform(u - h * e, general_dsq.params)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    assert np.abs(jac - numeric).max() < 1e-6


def test_torch_matches_numpy_and_is_batched(general_dsq: DSQ) -> None:
    from tests.conftest import GENERAL_SHAPES

    rng = np.random.default_rng(5)
    params = np.stack([d.params for d in GENERAL_SHAPES])  # (B, 8)
    u = np.stack([_points(rng, d, 64) for d in GENERAL_SHAPES])  # (B, n, 3)
    t_out = deform(torch.tensor(u), torch.tensor(params)).numpy()
    np_out = np.stack([deform(u[i], params[i]) for i in range(len(params))])
    assert np.abs(t_out - np_out).max() < 1e-6
    back, _ = undeform(torch.tensor(np_out, dtype=torch.float32), torch.tensor(params, dtype=torch.float32))
    assert np.abs(back.numpy() - u).max() < 1e-5
