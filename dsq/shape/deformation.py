"""Tapering and bending of a superquadric (DESIGN.md §2), their inverses and Jacobian.

All functions take canonical points ``u`` (*batch, n, 3) and parameters ``params`` (*batch, 8)
(order ``a1, a2, a3, e1, e2, k, b, alpha``) as numpy arrays or torch tensors. The deformation
is D = D_bend ∘ D_taper. Bending is written with sinc forms so that b → 0 is smooth: no 1/b
appears anywhere, and torch gradients stay finite at b = 0.
"""

from __future__ import annotations

from typing import Any

from dsq.shape.ops import ops_for, param

#: Below this curvature (1/m) the inverse bend uses its first-order form; the error is
#: O(b² z³) ≈ 1e-13 m for household sizes.
_SMALL_B = 1e-6
#: Taper factors at or below this are "outside" (the cone tip and beyond).
_MIN_TAPER = 1e-9


def _rotate_z(x: Any, y: Any, angle: Any) -> tuple[Any, Any]:
    """Rotate (x, y) by ``angle`` about z."""
    xp = ops_for(x)
    c, s = xp.cos(angle), xp.sin(angle)
    return c * x - s * y, s * x + c * y


def taper_factor(z: Any, params: Any) -> Any:
    """Cross-section scale ``k z / a3 + 1`` at height ``z`` (*batch, n)."""
    return param(params, 5) * z / param(params, 2) + 1.0


def taper(u: Any, params: Any) -> Any:
    """Apply the linear taper along z: (*batch, n, 3) → (*batch, n, 3)."""
    xp = ops_for(u)
    f = taper_factor(u[..., 2], params)
    return xp.stack([f * u[..., 0], f * u[..., 1], u[..., 2]])


def untaper(p: Any, params: Any) -> tuple[Any, Any]:
    """Undo the taper. Returns points (*batch, n, 3) and ``valid`` (*batch, n): False where the
    taper factor is <= 0, i.e. past a cone's tip, which is outside the shape."""
    xp = ops_for(p)
    f = taper_factor(p[..., 2], params)
    valid = f > _MIN_TAPER
    f_safe = xp.clamp_min(f, _MIN_TAPER)
    return xp.stack([p[..., 0] / f_safe, p[..., 1] / f_safe, p[..., 2]]), valid


def bend(u: Any, params: Any) -> Any:
    """Bend with curvature ``b`` in the plane at angle ``alpha`` about z (*batch, n, 3)."""
    xp = ops_for(u)
    b, alpha = param(params, 6), param(params, 7)
    # Into the bending plane: rotate by -alpha so that bending happens in x'–z.
    xr, yr = _rotate_z(u[..., 0], u[..., 1], -alpha)
    z = u[..., 2]
    gamma = z * b
    # X' = 1/b − cos γ (1/b − x') = (1 − cos γ)/b + x' cos γ, with (1 − cos γ)/b = z sin(γ/2) sinc(γ/2)
    xb = z * xp.sin(gamma / 2) * xp.sinc(gamma / 2) + xr * xp.cos(gamma)
    # Z = sin γ (1/b − x') = z sinc γ − x' sin γ
    zb = z * xp.sinc(gamma) - xr * xp.sin(gamma)
    xo, yo = _rotate_z(xb, yr, alpha)
    return xp.stack([xo, yo, zb])


def unbend(p: Any, params: Any) -> Any:
    """Inverse of :func:`bend` (*batch, n, 3); exact for bending angles in (−π, π]."""
    xp = ops_for(p)
    b, alpha = param(params, 6), param(params, 7)
    xr, yr = _rotate_z(p[..., 0], p[..., 1], -alpha)
    zz = p[..., 2]
    w = 1.0 - b * xr  # b (1/b − X')
    s = xp.sqrt((b * zz) ** 2 + w**2)  # b · distance from the bending axis
    # x' = 1/b − sqrt(Z² + (1/b − X')²), rewritten without 1/b.
    x_u = (2.0 * xr - b * (zz**2 + xr**2)) / (1.0 + s)
    big = b > _SMALL_B
    b_safe = xp.where(big, b, 1.0)
    z_u = xp.where(big, xp.atan2(b * zz, w) / b_safe, zz / s)
    xo, yo = _rotate_z(x_u, yr, alpha)
    return xp.stack([xo, yo, z_u])


def deform(u: Any, params: Any) -> Any:
    """Canonical undeformed points → deformed points, taper then bend (*batch, n, 3)."""
    return bend(taper(u, params), params)


def undeform(p: Any, params: Any) -> tuple[Any, Any]:
    """Deformed points → undeformed points (*batch, n, 3) and ``valid`` (*batch, n)."""
    return untaper(unbend(p, params), params)


def _matrix(rows: list[list[Any]], xp: Any) -> Any:
    return xp.stack([xp.stack(row) for row in rows], axis=-2)


def deformation_jacobian(u: Any, params: Any) -> Any:
    """Jacobian dD/du of the deformation at undeformed points ``u``: (*batch, n, 3, 3).

    J = R(α) J_bend' R(−α) · J_taper, with J_bend' the Jacobian of bending in the x'–z plane.
    """
    xp = ops_for(u)
    k, a3, b, alpha = param(params, 5), param(params, 2), param(params, 6), param(params, 7)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    zero, one = 0.0 * z, 1.0 + 0.0 * z
    f = taper_factor(z, params)
    j_taper = _matrix([[f, zero, k * x / a3], [zero, f, k * y / a3], [zero, zero, one]], xp)

    t = taper(u, params)
    xr, _ = _rotate_z(t[..., 0], t[..., 1], -alpha)
    gamma = t[..., 2] * b
    c, s = xp.cos(gamma), xp.sin(gamma)
    lever = 1.0 - b * xr
    j_bend = _matrix([[c, zero, s * lever], [zero, one, zero], [-s, zero, c * lever]], xp)
    ca, sa = xp.cos(alpha) + 0.0 * z, xp.sin(alpha) + 0.0 * z
    rot = _matrix([[ca, -sa, zero], [sa, ca, zero], [zero, zero, one]], xp)
    rot_inv = _matrix([[ca, sa, zero], [-sa, ca, zero], [zero, zero, one]], xp)
    return rot @ j_bend @ rot_inv @ j_taper
