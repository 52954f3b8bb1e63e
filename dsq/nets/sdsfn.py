"""SDSFN: the supervised deformable-superquadric fitting network (thesis §3.1).

Input: the visible points of one primitive in their canonical (PCA) frame, (B, N, 3).
Output: DSQ parameters (B, 8) inside the DESIGN.md §2 ranges and a pose (B, 4, 4) in that
frame. The cloud is divided by its RMS radius before the backbone and sizes / translations
are multiplied back, so the network sees every object at unit scale.

Bounding by smooth squashing:
- a_i = soft_clamp(s · exp(raw), 0.005, 0.3), with a softplus clamp of 2 mm sharpness;
- e_i = 0.1 + 1.8 σ(raw); k = tanh(raw);
- bending as a *curvature vector* κ = (κx, κy) in the cross-section plane: b = b_max ·
  tanh(|κ|) and alpha = atan2(κy, κx), with b_max = min(0.95 / (max(a1, a2)(1 + |k|)),
  0.95 π / a3), so the bent shape stays clear of its bending axis and within ±0.95π of
  bending angle, where the inverse deformation is unique. Unlike a separate (b, alpha) pair,
  whose alpha gradient vanishes as b → 0, the gradient with respect to κ is of order one in
  every direction even for an unbent prediction: the network can start bending towards
  whichever side lowers the loss. This is what lets one network learn the truncated torus
  with the other five families (the thesis needed a separate network for it);
- rotation from the 6D representation, initialised at the identity (the canonical frame
  already puts the longest axis on z).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from dsq.nets.dgcnn import DGCNN, mlp
from dsq.nets.rotation import rotation_from_6d, rotation_to_6d

A_MIN, A_MAX = 0.005, 0.3
E_MIN, E_MAX = 0.1, 1.9
_SHARPNESS = 1.0 / 0.002  # 1/m: the a-clamp bends over within ~2 mm of its bounds
_RAW = 3 + 2 + 1 + 2 + 3 + 6  # a, e, k, κ, translation, rotation (6D)


def soft_clamp(x: torch.Tensor, lo: float, hi: float, sharpness: float = _SHARPNESS) -> torch.Tensor:
    """Smooth, monotone map of ℝ onto (lo, hi) that is ≈ identity well inside the interval."""
    y = lo + F.softplus(x - lo, beta=sharpness) - F.softplus(x - hi, beta=sharpness)
    return y.clamp(lo, hi)  # only rounding can step outside


def bending_limit(a: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Largest curvature (B,) for semi-axes ``a`` (B, 3) and taper ``k`` (B,)."""
    side = 0.95 / (torch.maximum(a[:, 0], a[:, 1]) * (1.0 + k.abs()))
    return torch.minimum(side, 0.95 * math.pi / a[:, 2])


class SDSFN(nn.Module):
    """``points`` (B, N, 3) → ``params`` (B, 8), ``pose`` (B, 4, 4).

    ``bending=False`` fixes b = 0 (the "straight" network of the thesis's two-network variant).
    """

    def __init__(self, widths: Sequence[int] = (64, 64, 128, 256), k: int = 20, embedding: int = 1024,
                 head: Sequence[int] = (512, 256), bending: bool = True, dropout: float = 0.0) -> None:
        super().__init__()
        self.backbone = DGCNN(3, widths, k, embedding)
        self.head = mlp([self.backbone.global_dim, *head, _RAW], dropout)
        self.bending = bending
        last = self.head[-1]
        nn.init.zeros_(last.weight)
        with torch.no_grad():
            last.bias.zero_()  # a = RMS radius, e = 1, k = 0, t = 0
            # κ starts small but not zero: at κ = 0 exactly, |κ| and atan2 have no gradient,
            # so an unbent start could never learn to bend.
            last.bias[6] = 0.1
            last.bias[11] = 1.0  # 6D rotation = identity
            last.bias[15] = 1.0

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        scale = points.pow(2).sum(-1).mean(-1).sqrt().clamp_min(1e-3)  # (B,)
        _, pooled = self.backbone(points / scale[:, None, None])
        raw = self.head(pooled)
        return decode(raw, scale, self.bending)


def build_sdsfn(cfg: dict[str, Any], bending: bool) -> SDSFN:
    """One SDSFN as described by a ``train_fit`` section (or a model file's config)."""
    return SDSFN(cfg["widths"], cfg["k"], cfg["embedding"], cfg["head"], bending=bending)


def decode(raw: torch.Tensor, scale: torch.Tensor, bending: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Network outputs (B, 17) and input scales (B,) → params (B, 8) and pose (B, 4, 4)."""
    a = soft_clamp(scale[:, None] * torch.exp(raw[:, 0:3].clamp(-6, 6)), A_MIN, A_MAX)
    e = E_MIN + (E_MAX - E_MIN) * torch.sigmoid(raw[:, 3:5])
    k = torch.tanh(raw[:, 5])
    kappa = raw[:, 6:8]
    if bending:
        magnitude = torch.sqrt(kappa.pow(2).sum(-1) + 1e-12) - 1e-6  # smooth |κ|, 0 at κ = 0
        b = bending_limit(a, k) * torch.tanh(magnitude)
        # The tiny offset keeps atan2's gradient finite at κ = 0, where b = 0 makes alpha moot.
        alpha = torch.atan2(kappa[:, 1], kappa[:, 0] + 1e-9)
    else:
        b, alpha = torch.zeros_like(k), torch.zeros_like(k)
    params = torch.stack([a[:, 0], a[:, 1], a[:, 2], e[:, 0], e[:, 1], k, b, alpha], dim=-1)
    pose = torch.zeros(raw.shape[0], 4, 4, dtype=raw.dtype, device=raw.device)
    pose[:, :3, :3] = rotation_from_6d(raw[:, 11:17])
    pose[:, :3, 3] = scale[:, None] * raw[:, 8:11]
    pose[:, 3, 3] = 1.0
    return params, pose


#: How far inside its open interval a bounded parameter is pulled before inverting a squashing
#: function: e = 0.1 (boxes) or k = −1 (cones) lie on the bounds, where logit / atanh diverge.
_ENCODE_MARGIN = 1e-4
#: Smallest curvature-vector length produced by :func:`encode`: at κ = 0 the bending has no
#: gradient (see :class:`SDSFN`), so an optimiser started from an unbent shape could not bend.
KAPPA_FLOOR = 1e-2


#: The smallest size (m) that :func:`decode` produces from a positive pre-clamp value, plus a
#: margin: soft_clamp(A_MIN / 10).
_A_REACHABLE = float(soft_clamp(torch.tensor(A_MIN / 10, dtype=torch.float64), A_MIN, A_MAX))


def _inverse_soft_clamp(y: torch.Tensor, lo: float, sharpness: float = _SHARPNESS) -> torch.Tensor:
    """Inverse of :func:`soft_clamp` away from its upper bound: lo + softplus⁻¹(y − lo)."""
    v = (y - lo).clamp_min(1e-9) * sharpness
    return lo + (v + torch.log(-torch.expm1(-v))) / sharpness


def encode(params: torch.Tensor, pose: torch.Tensor, scale: torch.Tensor, bending: bool = True) -> torch.Tensor:
    """Inverse of :func:`decode`: params (B, 8), pose (B, 4, 4) and input scales (B,) → raw
    outputs (B, 17), so that ``decode(encode(p, T, s), s)`` returns (p, T) for parameters
    inside the §2 ranges. Parameters on a bound come back within about 2e-4 of it, and an
    unbent shape gets a curvature vector of length :data:`KAPPA_FLOOR` (b ≈ 0.01·b_max)
    pointing along alpha, so optimisation can start from any DSQ."""
    # decode cannot reach a < soft_clamp(0) (≈ A_MIN + 0.16 mm): the inverse there would be
    # the log of a non-positive number, so sizes at or near the lower bound are lifted to it.
    a = params[:, 0:3].clamp_min(_A_REACHABLE)
    raw_a = torch.log(_inverse_soft_clamp(a, A_MIN) / scale[:, None])
    unit_e = ((params[:, 3:5] - E_MIN) / (E_MAX - E_MIN)).clamp(_ENCODE_MARGIN, 1 - _ENCODE_MARGIN)
    k = params[:, 5].clamp(-1 + _ENCODE_MARGIN, 1 - _ENCODE_MARGIN)
    raw = torch.zeros(params.shape[0], _RAW, dtype=params.dtype, device=params.device)
    raw[:, 0:3] = raw_a
    raw[:, 3:5] = torch.logit(unit_e)
    raw[:, 5] = torch.atanh(k)
    if bending:
        limit = bending_limit(a, torch.tanh(raw[:, 5]))
        magnitude = torch.atanh((params[:, 6] / limit).clamp(0.0, 1 - _ENCODE_MARGIN))
        length = torch.sqrt((magnitude + 1e-6).pow(2) - 1e-12).clamp_min(KAPPA_FLOOR)
        raw[:, 6] = length * torch.cos(params[:, 7])
        raw[:, 7] = length * torch.sin(params[:, 7])
    raw[:, 8:11] = pose[:, :3, 3] / scale[:, None]
    raw[:, 11:17] = rotation_to_6d(pose[:, :3, :3])
    return raw
