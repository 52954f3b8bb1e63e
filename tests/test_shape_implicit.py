"""Implicit function, radial distance, occupancy, normals and torch stability."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from dsq.shape.deformation import deform, undeform
from dsq.shape.implicit import (
    from_canonical,
    implicit,
    inside,
    log_implicit,
    log_implicit_gradient,
    log_implicit_posed,
    radial_distance,
    to_canonical,
)
from dsq.shape.normals import deformed_normals
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface, surface_point
from tests.conftest import EXACT_PRIMITIVES, GENERAL_SHAPES


def test_implicit_closed_form_on_axes() -> None:
    params = DSQ.from_named(a1=0.1, a2=0.2, a3=0.3, e1=0.5, e2=1.5).params
    u = np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3], [0.05, 0, 0], [0, 0, 0.6]])
    assert np.allclose(implicit(u, params), [1, 1, 1, 0.5 ** (2 / 1.5 * 1.5 / 0.5), 2 ** (2 / 0.5)])


def test_matches_direct_formula() -> None:
    rng = np.random.default_rng(0)
    for d in GENERAL_SHAPES:
        a1, a2, a3, e1, e2 = d.params[:5]
        u = rng.normal(size=(100, 3)) * d.params[:3]
        direct = (np.abs(u[:, 0] / a1) ** (2 / e2) + np.abs(u[:, 1] / a2) ** (2 / e2)) ** (e2 / e1) \
            + np.abs(u[:, 2] / a3) ** (2 / e1)
        assert np.allclose(implicit(u, d.params), direct, rtol=1e-10)
        delta = np.linalg.norm(u, axis=1) * np.abs(1 - direct ** (-e1 / 2))
        assert np.allclose(radial_distance(u, d.params), delta, rtol=1e-9, atol=1e-12)


def test_surface_samples_lie_on_the_surface(general_dsq: DSQ) -> None:
    points, _ = sample_surface(general_dsq, 3000, np.random.default_rng(1))
    u, valid = undeform(to_canonical(points, general_dsq.pose), general_dsq.params)
    assert valid.all()
    assert np.abs(implicit(u, general_dsq.params) - 1).max() < 1e-3
    assert radial_distance(u, general_dsq.params).max() < 1e-4


def test_radial_distance_is_distance_along_the_ray() -> None:
    """Scaling a surface point by s moves it |s − 1|·‖u‖ from the surface."""
    params = DSQ.from_named(a1=0.05, a2=0.03, a3=0.08, e1=0.4, e2=1.3).params
    rng = np.random.default_rng(2)
    u = surface_point(rng.uniform(-1.5, 1.5, 200), rng.uniform(0, 6.28, 200), params)
    for s in (0.5, 1.3, 2.0):
        expected = abs(s - 1) * np.linalg.norm(u, axis=1)
        assert np.allclose(radial_distance(s * u, params), expected, rtol=1e-9)


def test_occupancy_of_posed_box() -> None:
    rng = np.random.default_rng(3)
    from tests.conftest import random_pose

    pose = random_pose(rng)
    box = DSQ.from_named(pose=pose, a1=0.03, a2=0.04, a3=0.05, e1=0.1, e2=0.1)
    u = rng.uniform(-0.06, 0.06, size=(20000, 3))
    expected = np.all(np.abs(u) <= [0.03, 0.04, 0.05], axis=1)
    got = inside(box, from_canonical(u, pose))
    # e = 0.1 rounds the box's edges: disagreement only in a thin shell near the boundary.
    margin = np.min(np.abs(np.abs(u) - [0.03, 0.04, 0.05]), axis=1)
    assert np.all(got[margin > 0.004] == expected[margin > 0.004])
    assert (got != expected).mean() < 0.01


def test_occupancy_volume_of_exact_primitives() -> None:
    """Monte-Carlo volume of the occupancy agrees with the closed form."""
    rng = np.random.default_rng(4)
    for name, (named, volume) in EXACT_PRIMITIVES.items():
        dsq = DSQ.from_named(**named)
        lo, hi = np.array([-0.07, -0.07, -0.07]), np.array([0.07, 0.07, 0.07])
        pts = rng.uniform(lo, hi, size=(200000, 3))
        estimate = inside(dsq, pts).mean() * np.prod(hi - lo)
        assert abs(estimate / volume - 1) < 0.04, name


def test_analytic_normals_match_finite_differences(general_dsq: DSQ) -> None:
    params = general_dsq.params
    rng = np.random.default_rng(5)
    u = surface_point(rng.uniform(-1.4, 1.4, 100), rng.uniform(0, 2 * math.pi, 100), params)
    p = deform(u, params)
    n = deformed_normals(u, params)
    h = 1e-7

    def g(q: np.ndarray) -> np.ndarray:
        uu, _ = undeform(q, params)
        return log_implicit(uu, params)

    grad = np.stack([(g(p + h * e) - g(p - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    assert np.abs(n - grad).max() < 1e-4


def test_log_gradient_matches_finite_differences() -> None:
    params = DSQ.from_named(a1=0.05, a2=0.03, a3=0.08, e1=0.3, e2=1.6).params
    u = np.random.default_rng(6).normal(size=(50, 3)) * 0.04
    h = 1e-7
    numeric = np.stack(
        [(log_implicit(u + h * e, params) - log_implicit(u - h * e, params)) / (2 * h) for e in np.eye(3)], -1
    )
    assert np.allclose(log_implicit_gradient(u, params), numeric, rtol=1e-5, atol=1e-4)


def test_normals_point_outward() -> None:
    for d in GENERAL_SHAPES:
        points, normals = sample_surface(d, 500, np.random.default_rng(7))
        outside = log_implicit_posed(points + 1e-4 * normals, d.params, d.pose)
        inner = log_implicit_posed(points - 1e-4 * normals, d.params, d.pose)
        assert (outside > 0).all() and (inner < 0).all()


@pytest.mark.parametrize("e1,e2,b", list(itertools.product([0.1, 1.0, 1.9], [0.1, 1.0, 1.9], [0.0, 5.0])))
def test_torch_gradients_finite(e1: float, e2: float, b: float) -> None:
    params = torch.tensor([[0.03, 0.05, 0.08, e1, e2, 0.3, b, 0.4]], dtype=torch.float32, requires_grad=True)
    u = torch.tensor(
        [[[0.0, 0.0, 0.0], [0.0, 0.0, 0.05], [0.03, 0.0, 0.0], [0.01, -0.02, 0.03], [0.5, 0.5, 0.5]]],
        dtype=torch.float32,
        requires_grad=True,
    )
    p = deform(u, params)
    back, _ = undeform(p, params)
    loss = radial_distance(back, params).sum() + deformed_normals(u, params).sum()
    loss.backward()
    assert torch.isfinite(loss)
    assert torch.isfinite(params.grad).all() and torch.isfinite(u.grad).all()


def test_torch_agrees_with_numpy_batched() -> None:
    rng = np.random.default_rng(8)
    params = np.stack([d.params for d in GENERAL_SHAPES])
    u = rng.normal(size=(len(params), 128, 3)) * params[:, None, :3]
    t_params, t_u = torch.tensor(params), torch.tensor(u)
    for fn in (log_implicit, radial_distance, deformed_normals):
        got = fn(t_u, t_params).numpy()
        ref = np.stack([fn(u[i], params[i]) for i in range(len(params))])
        assert np.abs(got - ref).max() < 1e-6, fn.__name__
