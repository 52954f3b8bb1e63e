"""Evaluation speed: the whole ``evaluate`` stage, and the time per sample of each method.

    python -m benchmarks.evaluation [--params params.yaml] [--workers N]

Runs the stage's code path (``dsq.eval.evaluation.run_evaluate_stage``) on the current ``data/`` and
models into a temporary folder, so ``reports/eval`` is left alone, and prints the stage's wall
time, the median milliseconds per sample of every method, the sample counts and the hardware.
Target (small profile, 2 cores): the whole stage in at most 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from dsq.config import load_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--workers", type=int, default=None, help="override evaluate.workers")
    args = parser.parse_args()

    from dsq.eval.evaluation import run_evaluate_stage

    params = load_params(args.params)
    if args.workers is not None:
        params["evaluate"]["workers"] = args.workers
    with tempfile.TemporaryDirectory() as tmp:
        metrics = run_evaluate_stage(params, Path("data/objects"), Path("data/views"), Path("data/models"),
                                     Path(tmp) / "eval")
    print(json.dumps({
        "profile": params.get("profile"),
        "stage_seconds": round(metrics["seconds"], 1),
        "target_seconds": 600,
        "samples": {"primitives": metrics["primitives"]["count"], "objects": metrics["objects"]["count"]},
        "median_ms_per_sample": {t: {m: round(v, 1) for m, v in metrics[t]["time_ms_median"].items()}
                                 for t in ("primitives", "objects")},
        "mean_iou": {t: {m: round(v, 3) for m, v in metrics[t]["iou_mean"].items()} for t in ("primitives", "objects")},
        "workers": metrics["workers"],
        "hardware": metrics["hardware"],
    }, indent=2))


if __name__ == "__main__":
    main()
