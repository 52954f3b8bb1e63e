"""Stage ``train_complete``: ``python -m stages.train_complete [--params params.yaml]``.

The class-agnostic completion network (:mod:`dsq.completion`) on views of pybullet_data's
``random_urdfs`` 100–999 and of stage ``synth``'s train-split objects."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--objects", type=Path, default=Path("data/objects"))
    parser.add_argument("--model", type=Path, default=Path("data/models/complete.pt"))
    parser.add_argument("--reports", type=Path, default=Path("reports/train"))
    parser.add_argument("--checkpoints", type=Path, default=Path("data/checkpoints"))
    args = parser.parse_args(argv)
    try:
        from dsq.completion.training import run_train_complete_stage

        params = load_params(args.params)
        metrics = run_train_complete_stage(params, args.objects, args.model, args.reports, args.checkpoints,
                                           progress=sys.stderr.isatty())
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: metrics[k] for k in ("val_iou", "val_accuracy", "train_seconds")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
