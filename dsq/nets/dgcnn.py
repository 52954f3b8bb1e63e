"""DGCNN (Wang et al. 2019, thesis §2.3.2): stacked EdgeConv layers on dynamic k-NN graphs.

EdgeConv: for each point x_i and its k nearest neighbours x_j (in the current feature space),
h_i = max_j MLP([x_j − x_i, x_i]). The graph is rebuilt after every layer, so later layers
group points by learned features rather than by position.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from dsq.nets.knn import knn, neighbour_max


class EdgeConv(nn.Module):
    """One EdgeConv layer with the linear edge function of DGCNN (eq. 8 of Wang et al.):
    h_i = act(norm(max_j θ·(x_j − x_i) + φ·x_i)), (B, N, C_in) → (B, N, C_out).

    Because the edge function is linear, max_j θ·(x_j − x_i) + φ·x_i
    = max_j (θ·x_j) + (φ − θ)·x_i: both projections are computed once per point and only the
    projected features are gathered over the k neighbours — k times fewer multiply-adds than
    a 1×1 convolution over all edges. Normalisation and the (monotone) activation follow the
    max, so batch statistics are taken over points rather than edges.
    """

    def __init__(self, in_dim: int, out_dim: int, k: int) -> None:
        super().__init__()
        self.k = k
        self.theta = nn.Linear(in_dim, out_dim, bias=False)
        self.phi = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = nn.BatchNorm1d(out_dim)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idx = knn(x, min(self.k, x.shape[1]))
        projected = self.theta(x)  # (B, N, C_out)
        h = neighbour_max(projected, idx) - projected + self.phi(x)
        return self.act(self.norm(h.transpose(1, 2)).transpose(1, 2))


class DGCNN(nn.Module):
    """Backbone: ``points`` (B, N, in_dim) → per-point features (B, N, sum(widths)) and a
    global feature (B, 2·embedding) (max and mean pooling of an embedding of all layers)."""

    def __init__(self, in_dim: int = 3, widths: Sequence[int] = (64, 64, 128, 256), k: int = 20,
                 embedding: int = 1024) -> None:
        super().__init__()
        dims = [in_dim, *widths]
        self.layers = nn.ModuleList(EdgeConv(dims[i], dims[i + 1], k) for i in range(len(widths)))
        self.point_dim = sum(widths)
        self.embed = nn.Sequential(
            nn.Conv1d(self.point_dim, embedding, kernel_size=1, bias=False),
            nn.BatchNorm1d(embedding),
            nn.LeakyReLU(0.2),
        )
        self.global_dim = 2 * embedding

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = []
        x = points
        for layer in self.layers:
            x = layer(x)
            features.append(x)
        per_point = torch.cat(features, dim=-1)  # (B, N, point_dim)
        embedded = self.embed(per_point.transpose(1, 2))  # (B, E, N)
        pooled = torch.cat([embedded.max(dim=-1).values, embedded.mean(dim=-1)], dim=-1)
        return per_point, pooled


def mlp(dims: Sequence[int], dropout: float = 0.0) -> nn.Sequential:
    """Fully connected head: Linear–BatchNorm–LeakyReLU blocks, a plain Linear last."""
    layers: list[nn.Module] = []
    for i in range(len(dims) - 2):
        layers += [nn.Linear(dims[i], dims[i + 1], bias=False), nn.BatchNorm1d(dims[i + 1]), nn.LeakyReLU(0.2)]
        if dropout:
            layers.append(nn.Dropout(dropout))
    layers.append(nn.Linear(dims[-2], dims[-1]))
    return nn.Sequential(*layers)
