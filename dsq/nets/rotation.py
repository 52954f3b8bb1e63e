"""The continuous 6D rotation representation (Zhou et al., CVPR 2019)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def rotation_from_6d(d6: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) from (B, 6): Gram–Schmidt on the two 3-vectors, which
    become the first two columns; the third is their cross product."""
    a, b = d6[..., :3], d6[..., 3:]
    x = F.normalize(a, dim=-1, eps=1e-8)
    y = F.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1, eps=1e-8)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def rotation_to_6d(rotation: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`rotation_from_6d` for proper rotations: (B, 3, 3) → (B, 6)."""
    return torch.cat([rotation[..., :, 0], rotation[..., :, 1]], dim=-1)
