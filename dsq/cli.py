"""Command line: ``python -m dsq recognise CLOUD [--out shapes.json] [--mesh out.ply] [--png out.png]``.

CLOUD is a PLY, PCD, XYZ or NPY point cloud of one object (any frame, metres). The DSQ JSON
(DESIGN.md §2) is printed and, with ``--out``, written. Bad input gets one line on stderr
and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dsq.atomic import atomic_file
from dsq.cloud_io import CloudError, load_cloud
from dsq.shape.primitive import primitives_to_json


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m dsq", description="Deformable-superquadric shape recognition.")
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recognise", help="estimate the full shape of one object as DSQs")
    rec.add_argument("cloud", type=Path, help="point cloud file (.ply, .pcd, .xyz, .npy), metres")
    rec.add_argument("--out", type=Path, help="write the DSQ JSON here")
    rec.add_argument("--mesh", type=Path, help="write the union of the DSQs as a PLY mesh")
    rec.add_argument("--png", type=Path, help="write a picture of the cloud over the fitted shapes")
    rec.add_argument("--models", type=Path, default=Path("data/models"), help="folder with seg.pt and fit.pt")
    rec.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    return parser


def recognise_command(args: argparse.Namespace) -> int:
    from dsq.recognition import Recogniser

    points = load_cloud(args.cloud)
    recogniser = Recogniser.load(args.models, args.device)
    dsqs = recogniser.recognise(points)
    text = primitives_to_json(dsqs)
    print(json.dumps(json.loads(text), indent=2))
    if args.out:
        with atomic_file(args.out) as tmp:
            tmp.write_text(text + "\n")
    if args.mesh:
        from dsq.shape.union import union_mesh

        with atomic_file(args.mesh) as tmp:
            tmp.write_bytes(union_mesh(dsqs).export(file_type="ply"))
    if args.png:
        from dsq.visualise import cloud_and_shapes_png

        cloud_and_shapes_png(points, dsqs, args.png, title=f"{args.cloud.name}: {len(dsqs)} parts")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "recognise":
            return recognise_command(args)
    except (CloudError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 2
