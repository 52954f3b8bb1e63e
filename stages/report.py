"""Stage ``report``: ``python -m stages.report [--params params.yaml]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.report.reporting import run_report_stage


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--reports", type=Path, default=Path("reports"))
    parser.add_argument("--thesis", type=Path, default=Path("references/thesis.yaml"))
    parser.add_argument("--objects", type=Path, default=Path("data/objects"))
    parser.add_argument("--views", type=Path, default=Path("data/views"))
    args = parser.parse_args(argv)
    try:
        run_report_stage(load_params(args.params), args.reports, args.thesis, args.objects, args.views)
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.reports / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
