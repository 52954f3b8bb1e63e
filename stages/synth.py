"""Stage ``synth``: ``python -m stages.synth [--params params.yaml] [--out data/objects]``.

Writes the procedural objects (see :mod:`dsq.objects.synthesis`). Exit status: 0 on
success, 2 for bad params or an output folder it may not replace, 1 when an object cannot be
generated; errors are one line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dsq.atomic import OutputError
from dsq.config import ParamError, load_params
from dsq.objects.synthesis import SynthError, synthesise_objects


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stages.synth", description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"), help="params file (default params.yaml)")
    parser.add_argument("--out", type=Path, default=Path("data/objects"), help="output folder (default data/objects)")
    args = parser.parse_args(argv)
    try:
        summary = synthesise_objects(load_params(args.params), args.out)
    except (ParamError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SynthError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(
        f"synth: {summary.total_objects} objects in {args.out} "
        f"({summary.total_regenerations} regenerations, {summary.seconds:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
