"""The SDSFN training loss (thesis eq. 3.1.1).

L = mean_j δ(p_j)² + w · ‖z × z_gt‖², where p_j are the ground-truth *full* surface points
mapped into the predicted DSQ's canonical frame (so the unseen side is supervised too),
δ is the radial distance, and z, z_gt the predicted and true DSQ z axes (sign-free).

``relative=True`` divides each sample's δ by its object's size (the RMS distance of its
ground-truth surface from the surface centroid), so that a 3 cm object and a 20 cm object
weigh the same — the way voxel IoU, which is scale-free, weighs them. ``relative=False`` is
the thesis's form, δ in centimetres.
"""

from __future__ import annotations

import torch

from dsq.shape.deformation import undeform
from dsq.shape.implicit import radial_distance, to_canonical

#: Radial distances are soft-capped at this (m): points past a predicted cone's tip, or far
#: outside a bad early prediction, would otherwise dominate the loss by orders of magnitude.
DELTA_CAP = 0.05


def surface_radial_distance(surface: torch.Tensor, params: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Radial distance (B, M) of ``surface`` points (B, M, 3) to the posed DSQs (params (B, 8),
    pose (B, 4, 4)), soft-capped at :data:`DELTA_CAP` by ``cap·tanh(δ/cap)``."""
    u, _ = undeform(to_canonical(surface, pose), params)
    delta = radial_distance(u, params)
    return DELTA_CAP * torch.tanh(delta / DELTA_CAP)


def object_size(surface: torch.Tensor) -> torch.Tensor:
    """RMS distance (B,) of surface points (B, M, 3) from their centroid."""
    centred = surface - surface.mean(dim=1, keepdim=True)
    return centred.pow(2).sum(-1).mean(-1).sqrt().clamp_min(1e-4)


def fit_loss(
    params: torch.Tensor,
    pose: torch.Tensor,
    surface: torch.Tensor,
    z_true: torch.Tensor,
    z_weight: float,
    relative: bool = True,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Loss (scalar) and its terms; ``z_true`` (B, 3) unit axes; ``z_weight`` the thesis's
    w. The radial term is in cm² (``relative=False``) or in percent² of the object size
    (``relative=True``), both of order one; ``radial_cm2`` is always reported."""
    delta = surface_radial_distance(surface, params, pose)
    radial_cm2 = (100.0 * delta).pow(2).mean()
    if relative:
        radial = (10.0 * delta / object_size(surface)[:, None]).pow(2).mean()
    else:
        radial = radial_cm2
    z_pred = pose[:, :3, 2]
    axis = torch.linalg.cross(z_pred, z_true, dim=-1).pow(2).sum(-1).mean()
    return radial + z_weight * axis, {"radial_cm2": radial_cm2.detach(), "axis": axis.detach()}
