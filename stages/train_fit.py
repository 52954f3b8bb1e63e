"""Stage ``train_fit``: ``python -m stages.train_fit [--params params.yaml]``.

Data-parallel: ``torchrun --nproc_per_node N -m stages.train_fit [...]``, or
``train_fit.launcher: {kind: torchrun, nproc_per_node: N}`` in the params, with which this
command re-executes itself under torchrun (how ``dvc repro`` runs it)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.train.fitting import run_train_fit_stage


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--shards", type=Path, default=Path("data/shards"))
    parser.add_argument("--objects", type=Path, default=Path("data/objects"))
    parser.add_argument("--model", type=Path, default=Path("data/models/fit.pt"))
    parser.add_argument("--reports", type=Path, default=Path("reports/train"))
    parser.add_argument("--checkpoints", type=Path, default=Path("data/checkpoints/fit"))
    args = parser.parse_args(argv)
    try:
        params = load_params(args.params)
        metrics = run_train_fit_stage(params, args.shards, args.objects, args.model, args.reports,
                                      args.checkpoints, progress=sys.stderr.isatty(),
                                      command=["stages.train_fit", *(sys.argv[1:] if argv is None else argv)])
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if metrics:  # ranks other than 0 return none
        print(json.dumps({k: metrics[k] for k in ("test_iou_mesh_mean_over_primitives", "test_iou_dsq_mean", "train_seconds")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
