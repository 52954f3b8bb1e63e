"""The superquadric implicit function, radial distance and occupancy (DESIGN.md §2).

F(u) = (|x/a1|^(2/e2) + |y/a2|^(2/e2))^(e2/e1) + |z/a3|^(2/e1), inside iff F <= 1.

F is evaluated in log space: with e = 0.1 the powers reach 20 and overflow float32 (and
float64 far from the shape), while log F and the radial distance stay well scaled. Points
are ``(*batch, n, 3)`` and parameters ``(*batch, 8)``, numpy or torch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dsq.shape.deformation import undeform
from dsq.shape.ops import ops_for, param
from dsq.shape.primitive import DSQ

#: Ratios |x / a| below this are treated as this, so log() and its gradient stay finite at
#: the origin and on the coordinate planes.
_TINY_RATIO = 1e-12
#: Squared-norm floor for ‖u‖, so its gradient is finite at the origin (‖0‖ reads 1e-12 m).
_TINY_NORM2 = 1e-24


def _log_terms(u: Any, params: Any) -> tuple[Any, Any, Any]:
    """log of the three power terms: (2/e2)log|x/a1|, (2/e2)log|y/a2|, (2/e1)log|z/a3|."""
    xp = ops_for(u)
    e1, e2 = param(params, 3), param(params, 4)
    lx = xp.log(xp.clamp_min(xp.abs(u[..., 0] / param(params, 0)), _TINY_RATIO))
    ly = xp.log(xp.clamp_min(xp.abs(u[..., 1] / param(params, 1)), _TINY_RATIO))
    lz = xp.log(xp.clamp_min(xp.abs(u[..., 2] / param(params, 2)), _TINY_RATIO))
    return (2.0 / e2) * lx, (2.0 / e2) * ly, (2.0 / e1) * lz


def log_implicit(u: Any, params: Any) -> Any:
    """log F at undeformed canonical points: (*batch, n)."""
    xp = ops_for(u)
    l1, l2, l3 = _log_terms(u, params)
    log_a = xp.logaddexp(l1, l2)
    return xp.logaddexp((param(params, 4) / param(params, 3)) * log_a, l3)


def implicit(u: Any, params: Any) -> Any:
    """F at undeformed canonical points: (*batch, n). Overflows to inf far outside; prefer
    :func:`log_implicit` in numerical work."""
    return ops_for(u).exp(log_implicit(u, params))


def _norm(u: Any) -> Any:
    return ops_for(u).sqrt((u * u).sum(-1) + _TINY_NORM2)


def surface_radius(u: Any, params: Any) -> Any:
    """Distance from the origin to the undeformed surface along the ray through ``u``
    (*batch, n): ‖u‖ F(u)^(−e1/2), exact because F is homogeneous of degree 2/e1."""
    xp = ops_for(u)
    return xp.exp(xp.log(_norm(u)) - 0.5 * param(params, 3) * log_implicit(u, params))


def radial_distance(u: Any, params: Any) -> Any:
    """Radial distance δ = ‖u‖ |1 − F(u)^(−e1/2)| (thesis eq. 2.1.7) at undeformed points
    (*batch, n): the distance along the ray from the origin between u and the surface."""
    xp = ops_for(u)
    return xp.abs(_norm(u) - surface_radius(u, params))


def log_implicit_gradient(u: Any, params: Any) -> Any:
    """∇_u log F at undeformed points (*batch, n, 3), analytic and finite on the axes.

    ∂F/∂x = (2/e1) A^(e2/e1) (t1/A) / x with A = t1 + t2, ∂F/∂z = (2/e1) t3 / z; every factor
    is formed in log space and divided by F, which keeps e = 0.1 poles finite.
    """
    xp = ops_for(u)
    e1, e2 = param(params, 3), param(params, 4)
    l1, l2, l3 = _log_terms(u, params)
    log_a = xp.logaddexp(l1, l2)
    log_f = xp.logaddexp((e2 / e1) * log_a, l3)
    scale = math.log(2.0) - xp.log(e1)

    def component(log_t: Any, coord: Any, log_outer: Any, a: Any) -> Any:
        log_abs_coord = xp.log(xp.clamp_min(xp.abs(coord / a), _TINY_RATIO)) + xp.log(a)
        return xp.sign(coord) * xp.exp(scale + log_outer + log_t - log_abs_coord - log_f)

    outer_xy = (e2 / e1) * log_a - log_a
    gx = component(l1, u[..., 0], outer_xy, param(params, 0))
    gy = component(l2, u[..., 1], outer_xy, param(params, 1))
    gz = component(l3, u[..., 2], 0.0 * l3, param(params, 2))
    return xp.stack([gx, gy, gz])


def to_canonical(points: Any, pose: Any) -> Any:
    """Reporting-frame points (*batch, n, 3) → canonical frame of ``pose`` (*batch, 4, 4)."""
    rot = pose[..., :3, :3]
    return (points - pose[..., None, :3, 3]) @ rot


def from_canonical(u: Any, pose: Any) -> Any:
    """Canonical points (*batch, n, 3) → reporting frame of ``pose`` (*batch, 4, 4)."""
    return u @ pose[..., :3, :3].swapaxes(-1, -2) + pose[..., None, :3, 3]


def log_implicit_posed(points: Any, params: Any, pose: Any) -> Any:
    """log F(undeform(pose⁻¹ p)) at reporting-frame points (*batch, n); +inf-like (1e3)
    where the point is past a taper's tip."""
    xp = ops_for(points)
    u, valid = undeform(to_canonical(points, pose), params)
    return xp.where(valid, log_implicit(u, params), 1e3)


def inside(dsq: DSQ, points: np.ndarray) -> np.ndarray:
    """Occupancy of a posed DSQ: ``points`` (n, 3) in the reporting frame → (n,) bool."""
    points = np.asarray(points, dtype=np.float64)
    return log_implicit_posed(points, dsq.params, dsq.pose) <= 0.0


def inside_union(dsqs: list[DSQ], points: np.ndarray) -> np.ndarray:
    """Occupancy of a union of posed DSQs: (n, 3) → (n,) bool."""
    occupied = np.zeros(len(points), dtype=bool)
    for dsq in dsqs:
        occupied |= inside(dsq, points)
    return occupied
