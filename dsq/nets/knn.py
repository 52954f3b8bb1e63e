"""k-nearest neighbours in feature space, for the dynamic graphs of DGCNN."""

from __future__ import annotations

import torch


def knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, N, k) of the k nearest points (self included) of every point of ``x``
    (B, N, C), by Euclidean distance: ``torch.cdist`` then ``topk``."""
    distances = torch.cdist(x, x)
    return distances.topk(k, dim=-1, largest=False).indices


def knn_naive(x: torch.Tensor, k: int) -> torch.Tensor:
    """Reference for :func:`knn`: explicit squared distances and a full sort. (B, N, k)."""
    diff = x[:, :, None, :] - x[:, None, :, :]
    d2 = (diff * diff).sum(-1)
    return d2.argsort(dim=-1, stable=True)[..., :k]


def gather_neighbours(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Features of the neighbours: ``x`` (B, N, C), ``idx`` (B, N, k) → (B, N, k, C)."""
    b, n, c = x.shape
    offset = torch.arange(b, device=x.device).view(b, 1, 1) * n
    return x.reshape(b * n, c)[(idx + offset).reshape(-1)].view(b, n, idx.shape[-1], c)


def neighbour_max(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Channel-wise maximum over each point's neighbours: ``features`` (B, N, C), ``idx``
    (B, N, k) → (B, N, C); equals ``gather_neighbours(features, idx).max(2).values``.

    The arg-max is found without autograd and only the winning features are gathered with
    it, so the backward pass scatters B·N·C gradients instead of B·N·k·C.
    """
    b, n, c = features.shape
    with torch.no_grad():
        winner = gather_neighbours(features, idx).max(dim=2).indices  # (B, N, C) in [0, k)
        source = idx.unsqueeze(-1).expand(b, n, idx.shape[-1], c).gather(2, winner.unsqueeze(2)).squeeze(2)
    return features.gather(1, source)
