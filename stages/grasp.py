"""Stage ``grasp``: ``python -m stages.grasp [--params params.yaml]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.trials.grasp_stage import run_grasp_stage


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--out", type=Path, default=Path("reports/grasp"))
    args = parser.parse_args(argv)
    try:
        metrics = run_grasp_stage(load_params(args.params), args.models, args.out, progress=sys.stderr.isatty())
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({name: {m: round(v["success_rate"], 3) for m, v in methods.items()}
                      for name, methods in metrics["sets"].items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
