"""The class-agnostic completion network: occupancy of space around a partial cloud.

An occupancy network (Mescheder et al., CVPR 2019) reduced to what two CPU cores can train:
a PointNet encoder (per-point MLP, max-pooled, the pooled feature concatenated back and
pooled again) turns the visible points of the view frame (:mod:`dsq.completion.frame`), their
shadows on the table where it is known (:func:`with_shadows`), and the table's code into one
shape code; a residual MLP decoder, the shape code added to every
block, maps a query point of the same frame to the logit of "inside the object". Nothing in
it depends on a class: it is trained on meshes of every kind (:mod:`dsq.completion.data`).

With ``local_k`` > 0 the decoder also reads where the query lies against the visible points
near it (:func:`local_features`, in the manner of the local conditioning of IF-Nets and
convolutional occupancy networks): a global code alone blurs the edges and flat faces that
the visible points pin down.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

__all__ = ["CompletionNet", "build_completion_net", "local_features", "with_shadows"]


def with_shadows(points: torch.Tensor, table_code: torch.Tensor) -> torch.Tensor:
    """The encoder's input (B, 2n, 4) of clouds ``points`` (B, n, 3) with table codes (B, 5):
    the points flagged 0, then their orthogonal projections onto the table flagged 1 (the
    footprint a resting object stands on: the evidence the hull extruded to the table uses);
    without a table (code flag 0) the second half repeats the points, flagged 0, and adds
    nothing to the max-pooled code."""
    normal, offset, known = table_code[:, None, :3], table_code[:, None, 3:4], table_code[:, 4] > 0.5
    height = (points * normal).sum(-1, keepdim=True) + offset
    shadows = torch.where(known[:, None, None], points - height * normal, points)
    flags = torch.cat([torch.zeros_like(points[..., :1]), known[:, None, None].to(points.dtype).expand_as(points[..., :1])],
                      dim=1)
    return torch.cat([torch.cat([points, shadows], dim=1), flags], dim=-1)


def local_features(points: torch.Tensor, queries: torch.Tensor, table_code: torch.Tensor, k: int) -> torch.Tensor:
    """Per-query features (B, m, 2k + 2) of ``queries`` (B, m, 3) against the visible
    ``points`` (B, n ≥ k, 3), table codes (B, 5), all in the view frame:

    - the k smallest distances across the view (in x, y) to visible points, ascending;
    - the query's depth behind each of those k points (its z minus theirs): negative is in
      front of the seen surface, positive behind it (an orthographic reading of the view,
      which at the frame's scale differs little from the camera's rays);
    - the distance to the nearest visible point;
    - the query's height above the table (n'·q + d'; 0 where the table is unknown).

    Distances across and along the view axis do not change when the view turns about z or
    mirrors, so the features keep the training's augmentation honest."""
    across = torch.cdist(queries[..., :2], points[..., :2])
    distance, nearest = across.topk(k, dim=-1, largest=False)
    depth = torch.gather(points[..., 2][:, None, :].expand(-1, queries.shape[1], -1), 2, nearest)
    behind = queries[..., 2:3] - depth
    closest = torch.cdist(queries, points).min(dim=-1, keepdim=True).values
    height = ((queries * table_code[:, None, :3]).sum(-1, keepdim=True) + table_code[:, None, 3:4]) * table_code[:, None, 4:5]
    return torch.cat([distance, behind, closest, height], dim=-1)


class CompletionNet(nn.Module):
    """Encoder widths ``point_width`` (per point) and ``code`` (the shape code); decoder of
    ``blocks`` residual blocks of ``width``, reading the query and, with ``local_k`` > 0, its
    :func:`local_features` against that many neighbours."""

    def __init__(self, point_width: int = 128, code: int = 256, width: int = 128, blocks: int = 4,
                 local_k: int = 0) -> None:
        super().__init__()
        self.local_k = local_k
        self.points = nn.Sequential(nn.Linear(4, point_width // 2), nn.ReLU(), nn.Linear(point_width // 2, point_width),
                                    nn.ReLU())
        self.pooled = nn.Sequential(nn.Linear(2 * point_width, code), nn.ReLU(), nn.Linear(code, code))
        self.table = nn.Linear(5, code)
        self.query = nn.Linear(3 + (2 * local_k + 2 if local_k else 0), width)
        self.inject = nn.ModuleList([nn.Linear(code, width) for _ in range(blocks)])
        self.blocks = nn.ModuleList([nn.Sequential(nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, width))
                                     for _ in range(blocks)])
        self.out = nn.Linear(width, 1)

    def encode(self, points: torch.Tensor, table_code: torch.Tensor) -> torch.Tensor:
        """Shape codes (B, code) of clouds ``points`` (B, n, 3) with table codes (B, 5)."""
        per_point = self.points(with_shadows(points, table_code))
        pooled = per_point.max(dim=1, keepdim=True).values.expand_as(per_point)
        code = self.pooled(torch.cat([per_point, pooled], dim=-1)).max(dim=1).values
        return code + self.table(table_code)

    def decode(self, code: torch.Tensor, queries: torch.Tensor, points: torch.Tensor, table_code: torch.Tensor
               ) -> torch.Tensor:
        """Occupancy logits (B, m) of ``queries`` (B, m, 3) given shape codes (B, code) of the
        clouds ``points`` (B, n, 3) with table codes (B, 5)."""
        if self.local_k:
            queries = torch.cat([queries, local_features(points, queries, table_code, self.local_k)], dim=-1)
        h = self.query(queries)
        for inject, block in zip(self.inject, self.blocks):
            h = h + inject(code)[:, None]
            h = h + block(h)
        return self.out(torch.relu(h))[..., 0]

    def forward(self, points: torch.Tensor, table_code: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """Occupancy logits (B, m): clouds (B, n, 3), table codes (B, 5), queries (B, m, 3)."""
        return self.decode(self.encode(points, table_code), queries, points, table_code)


def build_completion_net(config: dict[str, Any]) -> CompletionNet:
    """The network a model file's ``config`` describes (keys ``point_width``, ``code``,
    ``width``, ``blocks``, ``local_k``; a file without ``local_k`` has no local features)."""
    return CompletionNet(int(config["point_width"]), int(config["code"]), int(config["width"]), int(config["blocks"]),
                         int(config.get("local_k", 0)))
