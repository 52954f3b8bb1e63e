"""Stage ``train_seg``: the segmentation network on the ``seg`` shards.

Loss: Hungarian-matched cross-entropy (:mod:`dsq.nets.matching`); validation metric: mean
point accuracy after matching; the best validation epoch is kept and then measured on the
test split. Runs in one process, or data-parallel under torchrun (:mod:`dsq.train.distributed`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from dsq import params_schema
from dsq.atomic import write_json
from dsq.config import Field
from dsq.nets.matching import matched_accuracy, matched_cross_entropy
from dsq.nets.model_file import save_model
from dsq.nets.segmentation import SegmentationNet, build_segmentation_net
from dsq.seeding import rng_for
from dsq.train.datasets import SegData, TrainingInputError, epoch_batches, epoch_sizes, fingerprint, load_seg
from dsq.train.distributed import Runtime, distributed_runtime, enter_stage
from dsq.train.loop import LoopConfig, run_epochs, write_curves
from dsq.train.runtime import configure_threads, seed_everything
from dsq.train.settings import TrainSegSettings

FIELDS: list[Field] = params_schema.TRAIN_SEG


def augment(points: torch.Tensor, rng: np.random.Generator, scale: float, jitter: float) -> torch.Tensor:
    """Random anisotropic scaling by 1 ± ``scale`` per axis and Gaussian jitter: (B, N, 3)."""
    b = points.shape[0]
    factors = torch.from_numpy(rng.uniform(1 - scale, 1 + scale, size=(b, 1, 3)).astype(np.float32))
    noise = torch.from_numpy(rng.normal(0, jitter, size=points.shape).astype(np.float32))
    return points * factors + noise


@torch.no_grad()
def evaluate(net: SegmentationNet, data: SegData, batch_size: int, device: torch.device) -> dict[str, Any]:
    """Mean matched loss and accuracy over ``data``, with per-class accuracy."""
    net.eval()
    losses, accuracies = [], []
    for start in range(0, len(data), batch_size):
        pts = data.points[start : start + batch_size].to(device)
        labels = data.labels[start : start + batch_size].to(device)
        logits = net(pts)
        losses.append(float(matched_cross_entropy(logits, labels)) * len(pts))
        accuracies.append(matched_accuracy(logits.argmax(-1), labels, net.max_parts).cpu())
    acc = torch.cat(accuracies).numpy()
    per_class = {c: float(acc[data.classes == c].mean()) for c in sorted(set(data.classes))}
    return {"loss": sum(losses) / len(data), "accuracy": float(acc.mean()), "per_class": per_class}


def run_train_seg_stage(params: dict[str, Any], shards: Path, model_path: Path, reports: Path,
                        checkpoint: Path | None, progress: bool = True,
                        command: Sequence[str] | None = None) -> dict[str, Any]:
    """Train, keep the best validation epoch, write the model, curves and test metrics.

    ``command``: the stage's command line (``[module, *argv]``), re-executed under torchrun
    when ``train_seg.launcher`` asks for it (:func:`dsq.train.distributed.enter_stage`). In a
    process started by torchrun (``WORLD_SIZE`` set) every rank trains its slice of each
    global batch; rank 0 alone validates, tests and writes, and returns the metrics, the
    other ranks write nothing and return ``{}``."""
    settings = TrainSegSettings.from_params(params)  # the whole stage checked before a relaunch
    folders = [reports, model_path.parent] + ([] if checkpoint is None else [checkpoint.parent])
    enter_stage(settings.launcher, "train_seg", command, folders)
    with distributed_runtime(settings.device) as runtime:
        return _train_seg(settings, shards, model_path, reports, checkpoint, progress, runtime)


def _train_seg(settings: TrainSegSettings, shards: Path, model_path: Path, reports: Path,
               checkpoint: Path | None, progress: bool, runtime: Runtime) -> dict[str, Any]:
    s = settings
    configure_threads(runtime.local_world_size)
    seed_everything(s.seed)
    device = runtime.device
    train, val, test = (load_seg(shards / "seg", split) for split in ("train", "val", "test"))
    if int(train.labels.max()) >= s.max_parts:
        raise TrainingInputError(f"train_seg.max_parts = {s.max_parts} but the data has {int(train.labels.max()) + 1} parts")
    runtime.check_batches("train_seg", s.batch_size, epoch_sizes(len(train), s.batch_size, count=s.samples_per_epoch))
    net = build_segmentation_net(s.section()).to(device)
    model = runtime.prepare(net)
    optimiser = torch.optim.AdamW(net.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=s.epochs)

    def batches(epoch: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        rng = rng_for(s.seed, "train_seg", epoch)
        out = []
        for idx in epoch_batches(len(train), s.batch_size, rng, count=s.samples_per_epoch):
            t = torch.as_tensor(idx)
            out.append((augment(train.points[t], rng, s.augment_scale, s.augment_jitter), train.labels[t]))
        return out

    def step(batch: tuple[torch.Tensor, torch.Tensor]) -> float:
        pts, labels = (x.to(device) for x in runtime.local(batch))
        loss = matched_cross_entropy(model(pts), labels)
        optimiser.zero_grad(set_to_none=True)
        runtime.backward(loss)
        optimiser.step()
        return runtime.loss_value(loss)

    def validation() -> dict[str, float]:
        result = evaluate(net, val, s.batch_size, device)
        return {"val_loss": result["loss"], "val_accuracy": result["accuracy"]}

    loop = LoopConfig(s.epochs, "val_accuracy", True, checkpoint,
                      identity={"params": s.section(), "seed": s.seed, "train": fingerprint(train.points, train.labels),
                                "val": fingerprint(val.points, val.labels)},
                      progress=progress, name="train_seg")
    result = run_epochs(net, optimiser, scheduler, batches, step, validation, loop, runtime)
    if not runtime.is_main:
        return {}
    net.load_state_dict(result.best_state)
    test_result = evaluate(net, test, s.batch_size, device)
    metrics = {
        "test_accuracy": test_result["accuracy"],
        "test_accuracy_per_class": test_result["per_class"],
        "best_epoch": result.best_epoch,
        "val_accuracy": result.best_metric,
        "samples": {"train": len(train), "val": len(val), "test": len(test)},
        "train_seconds": sum(r["seconds"] for r in result.history),
        "device": device.type,  # "cuda", not "cuda:<rank>": the same at every world size
    }
    save_model(model_path, "segmentation", s.model_config(), {"net": net.state_dict()}, metrics)
    write_curves(reports / "seg_curves.csv", result.history)
    write_json(metrics, reports / "seg_metrics.json")
    return metrics
