"""Stage ``evaluate``: ``python -m stages.evaluate [--params params.yaml]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.eval.evaluation import run_evaluate_stage


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--objects", type=Path, default=Path("data/objects"))
    parser.add_argument("--views", type=Path, default=Path("data/views"))
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--out", type=Path, default=Path("reports/eval"))
    args = parser.parse_args(argv)
    try:
        metrics = run_evaluate_stage(load_params(args.params), args.objects, args.views, args.models, args.out,
                                     progress=sys.stderr.isatty())
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = {t: metrics[t]["iou_mean"] for t in ("primitives", "objects") if t in metrics}
    print(json.dumps({**summary, "seconds": round(metrics["seconds"], 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
