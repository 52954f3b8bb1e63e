"""Analytic outward surface normals of the deformed superquadric (thesis eqs. 2.2.20–2.2.22).

The deformed surface is G(p) = F(D⁻¹(p)) = 1, so ∇G = J⁻ᵀ ∇F with J = dD/du. We use the
cofactor form det(J) J⁻ᵀ ∇F (columns c1×c2, c2×c0, c0×c1 of J), which is finite even where J
is singular (a cone's tip) and has the same direction wherever det J > 0.
"""

from __future__ import annotations

from typing import Any

from dsq.shape.deformation import deformation_jacobian
from dsq.shape.implicit import log_implicit_gradient
from dsq.shape.ops import ops_for


def deformed_normals(u: Any, params: Any) -> Any:
    """Unit outward normals of the deformed surface at D(u), for undeformed points ``u``
    (*batch, n, 3) → (*batch, n, 3), in the canonical frame."""
    xp = ops_for(u)
    g = log_implicit_gradient(u, params)
    jac = deformation_jacobian(u, params)
    c0, c1, c2 = jac[..., :, 0], jac[..., :, 1], jac[..., :, 2]
    n = (
        xp.cross(c1, c2) * g[..., 0, None]
        + xp.cross(c2, c0) * g[..., 1, None]
        + xp.cross(c0, c1) * g[..., 2, None]
    )
    length = xp.sqrt((n * n).sum(-1) + 1e-30)
    return n / length[..., None]
