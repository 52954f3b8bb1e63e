"""Stage ``train_complete``: the completion network on views of the training meshes.

The training set (:mod:`dsq.completion.data`) is built once at the stage's start, split by
mesh (the last tenth of each source validates). Each step draws ``batch_size`` views and
``batch_queries`` of each view's labelled queries, turns every view by a random angle about
the viewing axis and mirrors half of them (the frame's x, y are arbitrary without a table:
the network must not depend on them; the table's code turns along), and takes one Adam step
on the binary cross-entropy of the occupancy logits. An epoch is ``steps_per_epoch`` steps;
after each, the validation IoU of the predicted occupancy at the validation queries picks the
best weights (:func:`dsq.train.loop.run_epochs`: resumable, checkpoint per epoch).

Outputs: the model file (kind ``completion``; its config is the network's and the frame's),
``complete_metrics.json`` and ``complete_curves.csv``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Iterable

import torch

from dsq import params_schema
from dsq.completion.data import CompletionSet, build_set, split_sources, training_sources
from dsq.completion.net import CompletionNet
from dsq.config import ParamError, validate
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for

__all__ = ["TrainCompleteSettings", "run_train_complete_stage", "turn_batch"]


@dataclass(frozen=True)
class TrainCompleteSettings:
    """The ``train_complete`` section and the top-level seed (params.yaml documents each key)."""

    urdfs: int
    max_objects: int
    views: int
    points: int
    queries: int
    batch_size: int
    batch_queries: int
    epochs: int
    steps_per_epoch: int
    lr: float
    point_width: int
    code: int
    width: int
    blocks: int
    local_k: int
    workers: int
    seed: int = params_schema.from_key(params_schema.SEED.key)

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "TrainCompleteSettings":
        """Validate the stage's fields and build the settings (one-line ParamError if not)."""
        validate(params, params_schema.TRAIN_COMPLETE)
        settings = params_schema.build_settings(cls, params, "train_complete")
        if settings.local_k > settings.points:
            raise ParamError(f"train_complete.local_k {settings.local_k} exceeds train_complete.points {settings.points}")
        return settings

    def network(self) -> dict[str, int]:
        """The network's description (the model file's config)."""
        return {"point_width": self.point_width, "code": self.code, "width": self.width, "blocks": self.blocks,
                "local_k": self.local_k, "input_points": self.points}

    def identity(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "workers"}


def turn_batch(points: torch.Tensor, table: torch.Tensor, queries: torch.Tensor, angle: torch.Tensor,
               mirror: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Points (B, n, 3), table codes (B, 5) and queries (B, q, 3) turned by ``angle`` (B,)
    about the frame's z and, where ``mirror`` (B,) bool, mirrored in x: the same views, as
    another (possibly reflected) camera roll would give them. The table's offset is kept."""
    c, s = torch.cos(angle), torch.sin(angle)
    turn = torch.zeros(len(angle), 3, 3, dtype=points.dtype)
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1], turn[:, 2, 2] = c, -s, s, c, 1.0
    turn[mirror, 0] *= -1.0
    table = table.clone()
    table[:, :3] = (turn @ table[:, :3, None])[..., 0]
    return points @ turn.transpose(1, 2), table, queries @ turn.transpose(1, 2)


def _tensors(data: CompletionSet) -> dict[str, torch.Tensor]:
    return {"points": torch.from_numpy(data.points), "table": torch.from_numpy(data.table),
            "queries": torch.from_numpy(data.queries), "inside": torch.from_numpy(data.inside).float()}


def _batches(s: TrainCompleteSettings, size: int, queries: int, epoch: int) -> Iterable[tuple[torch.Tensor, ...]]:
    rng = rng_for(s.seed, "train_complete-batches", epoch)
    for _ in range(s.steps_per_epoch):
        views = torch.from_numpy(rng.integers(0, size, s.batch_size))
        picks = torch.from_numpy(rng.integers(0, queries, (s.batch_size, s.batch_queries)))
        angle = torch.from_numpy(rng.uniform(-math.pi, math.pi, s.batch_size)).float()
        mirror = torch.from_numpy(rng.random(s.batch_size) < 0.5)
        yield views, picks, angle, mirror


def occupancy_iou(logits: torch.Tensor, inside: torch.Tensor) -> float:
    """IoU of the predicted (logit > 0) and true occupancy (B, q) over all queries."""
    predicted, truth = logits > 0, inside > 0.5
    union = (predicted | truth).sum().item()
    return float((predicted & truth).sum().item() / union) if union else 0.0


def run_train_complete_stage(params: dict[str, Any], objects_dir: Path | None, model_path: Path, reports: Path,
                             checkpoints: Path | None, progress: bool = False) -> dict[str, Any]:
    """Build the training set, train, write the model file, metrics and curves; return the metrics."""
    from dsq.atomic import write_json
    from dsq.nets.model_file import save_model
    from dsq.train.loop import LoopConfig, run_epochs, write_curves
    from dsq.train.runtime import configure_threads, seed_everything

    s = TrainCompleteSettings.from_params(params)
    render = RenderSettings.from_params(params)
    started = time.perf_counter()
    train_sources, val_sources = split_sources(training_sources(s.urdfs, objects_dir, s.max_objects))
    build = dict(views=s.views, points=s.points, queries=s.queries, seed=s.seed, render=render, workers=s.workers)
    train, val = build_set(train_sources, **build), build_set(val_sources, **build)
    data_seconds = time.perf_counter() - started
    configure_threads()
    seed_everything(s.seed)
    net = CompletionNet(s.point_width, s.code, s.width, s.blocks, s.local_k)
    optimiser = torch.optim.Adam(net.parameters(), lr=s.lr)
    t, v = _tensors(train), _tensors(val)

    def step(batch: tuple[torch.Tensor, ...]) -> float:
        views, picks, angle, mirror = batch
        queries = torch.gather(t["queries"][views], 1, picks[..., None].expand(-1, -1, 3))
        points, table, queries = turn_batch(t["points"][views], t["table"][views], queries, angle, mirror)
        logits = net(points, table, queries)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, torch.gather(t["inside"][views], 1, picks))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        return float(loss.item())

    def validate_net() -> dict[str, float]:
        logits = torch.cat([net(v["points"][i:i + 64], v["table"][i:i + 64], v["queries"][i:i + 64])
                            for i in range(0, len(val), 64)])
        return {"val_iou": occupancy_iou(logits, v["inside"]),
                "val_accuracy": float(((logits > 0) == (v["inside"] > 0.5)).float().mean().item())}

    config = LoopConfig(s.epochs, "val_iou", True, None if checkpoints is None else checkpoints / "complete.pt",
                        {**s.identity(), "train": len(train), "val": len(val)}, progress, "train_complete")
    result = run_epochs(net, optimiser, None, lambda epoch: _batches(s, len(train), s.queries, epoch), step,
                        validate_net, config)
    metrics = {
        "val_iou": result.best_metric, "best_epoch": result.best_epoch,
        "val_accuracy": next(r["val_accuracy"] for r in result.history if r["epoch"] == result.best_epoch),
        "views": {"train": len(train), "val": len(val)},
        "meshes": {"train": int(len(set(train.mesh.tolist()))), "val": int(len(set(val.mesh.tolist())))},
        "data_seconds": data_seconds, "train_seconds": sum(r["seconds"] for r in result.history),
    }
    save_model(model_path, "completion", s.network(), {"net": result.best_state}, metrics)
    reports.mkdir(parents=True, exist_ok=True)
    write_curves(reports / "complete_curves.csv", result.history)
    write_json(metrics, reports / "complete_metrics.json")
    return metrics
