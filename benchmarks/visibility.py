"""Ablation of the visibility-consistent refinement: IoU with each term, and the bent-tube
hypotheses, switched off.

    python -m benchmarks.visibility [--split val] [--per-class 4] [--steps 20]

On ``--per-class`` objects of every primitive class of ``--split`` (``val`` for tuning; ``test``
for the figures in docs/recognition.md), one seeded view each: SDSFN on the whole cloud, then
:func:`dsq.estimate.hypotheses.refine_with_hypotheses` from the view's camera with all four terms and the
tube hypotheses, then without the tubes, and with each of free space, silhouette and prior
switched off, and with the surface term alone. Prints the mean voxel IoU (64³) per variant and
class, the median time of the full variant, and the hardware.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from benchmarks.data_pipeline import hardware
from dsq.estimate.hypotheses import refine_with_hypotheses
from dsq.estimate.recognition import Recogniser
from dsq.estimate.visibility import REFINE_LR, REFINE_STEPS, VisibilityWeights
from dsq.eval.samples import test_samples
from dsq.metrics.iou import iou_dsqs_mesh
from dsq.objects.primitives import FAMILIES


def variants(full: VisibilityWeights) -> dict[str, tuple[VisibilityWeights, bool]]:
    """The full weighting with tube hypotheses, and each ablation: (weights, tubes)."""
    return {
        "all four terms + tubes": (full, True),
        "all four terms, no tubes": (full, False),
        "no free space": (replace(full, free=0.0), True),
        "no silhouette": (replace(full, silhouette=0.0), True),
        "no prior": (replace(full, prior=0.0), True),
        "surface only": (replace(full, free=0.0, silhouette=0.0), True),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--objects", type=Path, default=Path("data/objects"))
    parser.add_argument("--views", type=Path, default=Path("data/views"))
    parser.add_argument("--split", default="val", choices=("val", "test"))
    parser.add_argument("--per-class", type=int, default=4)
    parser.add_argument("--steps", type=int, default=REFINE_STEPS)
    parser.add_argument("--lr", type=float, default=REFINE_LR)
    defaults = VisibilityWeights()
    parser.add_argument("--free", type=float, default=defaults.free, help="free-space weight of the full variant")
    parser.add_argument("--silhouette", type=float, default=defaults.silhouette)
    parser.add_argument("--prior", type=float, default=defaults.prior)
    parser.add_argument("--surface", type=float, default=defaults.surface)
    args = parser.parse_args()
    VARIANTS = variants(VisibilityWeights(args.surface, args.free, args.silhouette, args.prior))

    torch.set_num_threads(2)
    recogniser = Recogniser.load(args.models, "cpu")
    samples = test_samples(args.objects, args.views, 0, 1, split=args.split)
    chosen = [s for cls in FAMILIES for s in [x for x in samples if x.cls == cls][: args.per_class]]
    ious: dict[str, dict[str, list[float]]] = {name: {} for name in ["SDSFN", *VARIANTS]}
    seconds = []
    for sample in chosen:
        with torch.no_grad():
            whole = recogniser.fit_parts(sample.points, np.zeros(len(sample.points), dtype=np.int64))
        ious["SDSFN"].setdefault(sample.cls, []).append(iou_dsqs_mesh(whole, sample.mesh, 64))
        labels = np.zeros(len(sample.points), dtype=np.int64)
        for name, (weights, tubes) in VARIANTS.items():
            began = time.perf_counter()
            refined = refine_with_hypotheses(sample.points, labels, whole, sample.camera, args.steps, args.lr,
                                             weights, tubes)
            if name == "all four terms + tubes":
                seconds.append(time.perf_counter() - began)
            ious[name].setdefault(sample.cls, []).append(iou_dsqs_mesh(refined, sample.mesh, 64))
    table = {name: {**{c: round(float(np.mean(v)), 3) for c, v in per.items()},
                    "mean": round(float(np.mean([x for v in per.values() for x in v])), 3)}
             for name, per in ious.items()}
    print(json.dumps({"split": args.split, "samples": len(chosen), "steps": args.steps, "lr": args.lr,
                      "surface": args.surface, "free": args.free, "silhouette": args.silhouette,
                      "prior": args.prior,
                      "iou": table, "refine_ms_median": round(1000 * float(np.median(seconds)), 1),
                      "hardware": hardware()}, indent=2))


if __name__ == "__main__":
    main()
