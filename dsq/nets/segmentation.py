"""Segmentation network (thesis §3.1): per-point membership over up to M parts."""

from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from dsq.nets.dgcnn import DGCNN


class SegmentationNet(nn.Module):
    """``points`` (B, N, 3) canonical frame → part logits (B, N, max_parts).

    Part indices are arbitrary (the loss matches them to the ground truth), so the network
    only has to group points, not name the parts.
    """

    def __init__(self, max_parts: int = 4, widths: Sequence[int] = (64, 64, 128, 256), k: int = 20,
                 embedding: int = 1024, head: Sequence[int] = (256, 128), dropout: float = 0.3) -> None:
        super().__init__()
        self.backbone = DGCNN(3, widths, k, embedding)
        # The first head layer acts on [per-point features, global feature]; split into two
        # linear maps so the global part is computed once per cloud rather than per point.
        self.point_in = nn.Linear(self.backbone.point_dim, head[0], bias=False)
        self.global_in = nn.Linear(self.backbone.global_dim, head[0], bias=False)
        layers: list[nn.Module] = [nn.BatchNorm1d(head[0]), nn.LeakyReLU(0.2)]
        if dropout:
            layers.append(nn.Dropout(dropout))
        for i in range(len(head) - 1):
            layers += [nn.Conv1d(head[i], head[i + 1], 1, bias=False), nn.BatchNorm1d(head[i + 1]), nn.LeakyReLU(0.2)]
        layers.append(nn.Conv1d(head[-1], max_parts, 1))
        self.head = nn.Sequential(*layers)
        self.max_parts = max_parts

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        per_point, pooled = self.backbone(points)
        first = self.point_in(per_point) + self.global_in(pooled).unsqueeze(1)  # (B, N, H)
        return self.head(first.transpose(1, 2)).transpose(1, 2)


def build_segmentation_net(cfg: dict[str, Any]) -> SegmentationNet:
    """The network described by a ``train_seg`` section (or a model file's config)."""
    return SegmentationNet(cfg["max_parts"], cfg["widths"], cfg["k"], cfg["embedding"], cfg["head"], cfg["dropout"])
