"""Stage ``report``: ``python -m stages.report [--params params.yaml]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dsq.config import load_params
from dsq.errors import DsqError
from dsq.reporting import write_report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--reports", type=Path, default=Path("reports"))
    parser.add_argument("--thesis", type=Path, default=Path("references/thesis.yaml"))
    args = parser.parse_args(argv)
    try:
        write_report(args.reports, args.thesis, load_params(args.params))
    except (DsqError, OSError) as exc:  # bad input: one line; a bug keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.reports / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
