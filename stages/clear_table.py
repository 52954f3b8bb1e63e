"""Stage ``clear_table``: ``python -m stages.clear_table [--params params.yaml]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.clutter.stage import run_clear_table_stage
from dsq.config import load_params
from dsq.errors import DsqError


def _rounded(rate: float | None) -> float | None:
    return None if rate is None else round(rate, 3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--out", type=Path, default=Path("reports/clear_table"))
    parser.add_argument("--logs", type=Path, default=Path("data/clear_table/logs"))
    args = parser.parse_args(argv)
    try:
        metrics = run_clear_table_stage(load_params(args.params), args.models, args.out, args.logs,
                                        progress=sys.stderr.isatty())
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({layout: {m: {"success": _rounded(v["success_rate"]), "cleared": _rounded(v["cleared_rate"])}
                               for m, v in methods.items()}
                      for layout, methods in metrics["layouts"].items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
