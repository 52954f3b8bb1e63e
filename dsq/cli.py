"""Command line (DESIGN.md §6):

- ``python -m dsq recognise CLOUD [--out shapes.json] [--mesh out.ply] [--png out.png] [--table a,b,c,d]``
- ``python -m dsq grasp CLOUD [--out grasps.json] [--table a,b,c,d | --table-normal x,y,z]``

CLOUD is a PLY, PCD, XYZ or NPY point cloud of one object (any frame, metres). ``recognise``
writes (``--out``, ``--mesh``, ``--png``: all of them or none), then prints, the DSQ JSON
(DESIGN.md §2); ``grasp`` the ranked grasps in CLOUD's frame, best first, with the primitives
they were planned on. ``--table a,b,c,d`` is the plane n·x + d = 0 the object rests on (CLOUD's
frame, n pointing up, metres): the estimate is held above it and brought down onto it, and
``grasp`` keeps the hand clear of it; ``grasp``'s ``--table-normal`` is the shorthand for the
plane with that normal through the cloud's lowest point (used in the refinement only where the
viewpoint is above it). Bad input gets one line on stderr and exit status 2.

Arguments, output paths, the cloud and the model files are checked before torch is imported,
so a mistake is reported at once. A reader that closes stdout early (``| head``) is not an
error: the files are written before anything is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dsq.cloud.io import check_points, pcd_viewpoint, prepare_cloud, read_cloud
from dsq.errors import DsqError
from dsq.estimate.table import TablePlane, TablePlaneError, check_table, parse_table
from dsq.outputs import OutputSet
from dsq.seeding import rng_for


class UsageError(DsqError):
    """A command-line value that cannot be used (one line naming the option)."""


MESH_SUFFIXES = (".ply", ".stl", ".obj", ".off", ".glb")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m dsq", description="Deformable-superquadric shape recognition.")
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recognise", help="estimate the full shape of one object as DSQs")
    rec.add_argument("cloud", type=Path, help="point cloud file (.ply, .pcd, .xyz, .npy), metres")
    rec.add_argument("--out", type=Path, help="write the DSQ JSON here")
    rec.add_argument("--mesh", type=Path, help=f"write the union of the DSQs as a mesh ({', '.join(MESH_SUFFIXES)})")
    rec.add_argument("--png", type=Path, help="write a picture of the cloud over the fitted shapes (.png)")
    grasp = sub.add_parser("grasp", help="ranked antipodal grasps for one object on a table")
    grasp.add_argument("cloud", type=Path, help="point cloud file (.ply, .pcd, .xyz, .npy), metres")
    grasp.add_argument("--out", type=Path, help="write the grasps JSON here")
    grasp.add_argument("--table-normal", default=None,
                       help="the table's upward normal in CLOUD's frame, x,y,z (default 0,0,1); the table "
                            "plane passes through the cloud's lowest point along it, and the refinement uses it "
                            "where the viewpoint is above it (not with --table)")
    grasp.add_argument("--max-grasps", type=int, default=20, help="how many grasps to print (default 20)")
    table_help = ("the plane the object rests on, a,b,c,d for n·x + d = 0 in CLOUD's frame, n pointing up "
                  "(towards the sensor), metres; the refined estimate is held above it and brought down onto it{} "
                  "(default: {}). Write --table=-0.1,0,1,0 when it starts with a minus sign")
    rec.add_argument("--table", default=None, help=table_help.format("", "no table"))
    grasp.add_argument("--table", default=None, help=table_help.format(", and the grasps keep the hand clear of it",
                                                                       "the plane of --table-normal"))
    for command in (rec, grasp):
        command.add_argument("--viewpoint", default=None,
                             help="where the sensor was, x,y,z in CLOUD's frame (default: a PCD's VIEWPOINT, else "
                                  "0,0,0 as in a depth camera's own frame); the estimate is refined to agree with "
                                  "what that view saw; 'none' skips the refinement. Write --viewpoint=-0.3,0,0.5 "
                                  "when it starts with a minus sign")
        command.add_argument("--keep-outliers", action="store_true",
                             help="keep statistical outliers (by default they are removed, and their count said)")
        command.add_argument("--models", type=Path, default=None,
                             help="folder with seg.pt and fit.pt (default: data/models if trained there, else the "
                                  "weights shipped in the package)")
        command.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    return parser


def _three_numbers(text: str, option: str, alternative: str = "") -> np.ndarray:
    """``"x,y,z"`` → (3,) finite float64; ``UsageError`` naming ``option`` otherwise
    (``alternative``: what else the option accepts, for the message)."""
    try:
        values = np.array([float(v) for v in text.split(",")], dtype=np.float64)
    except ValueError:
        raise UsageError(f"{option} must be three numbers x,y,z{alternative}, got {text!r}") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise UsageError(f"{option} must be three finite numbers x,y,z{alternative}, got {text!r}")
    return values


def parse_normal(text: str) -> np.ndarray:
    """``"x,y,z"`` → unit vector (3,); ``UsageError`` naming the problem otherwise."""
    values = _three_numbers(text, "--table-normal")
    if np.linalg.norm(values) < 1e-9:
        raise UsageError(f"--table-normal must be three finite numbers x,y,z, not all zero, got {text!r}")
    return values / np.linalg.norm(values)


def parse_viewpoint(text: str | None, cloud: Path) -> np.ndarray | None:
    """``--viewpoint``: ``"x,y,z"`` → (3,), ``"none"`` → None, unset → the PCD's VIEWPOINT or the
    origin; ``UsageError`` naming the problem otherwise."""
    if text is None:
        from_file = pcd_viewpoint(cloud)
        return np.zeros(3) if from_file is None else from_file
    if text.strip().lower() == "none":
        return None
    return _three_numbers(text, "--viewpoint", " or 'none'")


#: Where ``dvc repro`` writes the trained models, relative to the working folder.
TRAINED_MODELS = Path("data/models")
#: The weights shipped inside the package (see its MODEL_CARD.md).
SHIPPED_MODELS = Path(__file__).resolve().parent / "weights"


def _has_models(folder: Path) -> bool:
    return (folder / "seg.pt").is_file() and (folder / "fit.pt").is_file()


def choose_models(given: Path | None) -> tuple[Path, str]:
    """The model folder to use and why: ``--models``, else ``data/models`` when trained, else
    the shipped weights; ``FileNotFoundError`` (one line) when the chosen folder lacks a file."""
    if given is not None:
        folder, why = given, "--models"
    elif _has_models(TRAINED_MODELS):
        folder, why = TRAINED_MODELS, "trained by dvc repro"
    else:
        folder, why = SHIPPED_MODELS, "shipped with dsq, see its MODEL_CARD.md"
    for name in ("seg.pt", "fit.pt"):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder / name}: model file not found (run `dvc repro` to train it, "
                                    f"or give --models)")
    return folder, why


def _load(args: argparse.Namespace) -> np.ndarray:
    """The checked cloud (n, 3) of ``args.cloud``, outliers removed unless ``--keep-outliers``.

    Cheap checks first (the cloud's shape, values and count, the viewpoint's form, the model
    files' presence), so those refusals come before open3d and torch are imported; then the
    outlier filter, the geometric checks and the viewpoint against the cloud. Notes for stderr
    go to ``args.notes``.
    """
    points = check_points(read_cloud(args.cloud), source=args.cloud)
    args.viewpoint = parse_viewpoint(args.viewpoint, args.cloud)
    args.models, why = choose_models(args.models)
    cloud = prepare_cloud(points, source=args.cloud, remove_outliers=not args.keep_outliers)
    if args.viewpoint is not None:
        from dsq.cloud.viewpoint import check_viewpoint

        check_viewpoint(cloud.points, args.viewpoint)
    args.notes = [f"models: {args.models} ({why})"]
    if cloud.removed:
        args.notes.append(f"{args.cloud}: removed {cloud.removed} of {cloud.read} points as outliers "
                          "(--keep-outliers keeps them)")
    return cloud.points


def _recogniser(args: argparse.Namespace):
    """The loaded networks of ``args.models``."""
    from dsq.estimate.recognition import Recogniser

    return Recogniser.load(args.models, args.device)


def _finish(args: argparse.Namespace, outputs: OutputSet, text: str) -> int:
    """Write every output, then the notes of :func:`_load` (stderr), then ``text`` (stdout):
    once the files are written nothing can fail any more."""
    outputs.commit()
    for note in args.notes:
        print(note, file=sys.stderr)
    _emit(text)
    return 0


def _emit(text: str) -> None:
    """Print ``text`` to stdout; a reader that has gone away (closed pipe) is not an error."""
    try:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        # Point stdout at /dev/null so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _write_text(text: str):
    return lambda tmp: tmp.write_text(text + "\n")


def grasp_command(args: argparse.Namespace) -> int:
    if args.table is not None and args.table_normal is not None:
        raise UsageError("give --table or --table-normal, not both")
    # Both forms are parsed before the cloud is read, so a malformed one is refused at once.
    plane = None if args.table is None else parse_table(args.table)
    normal = parse_normal("0,0,1" if args.table_normal is None else args.table_normal)
    if args.max_grasps < 1:
        raise UsageError(f"--max-grasps must be at least 1, got {args.max_grasps}")
    outputs = OutputSet(inputs=(args.cloud,))
    outputs.add("--out", args.out, (".json",))
    points = _load(args)
    if plane is not None:
        table = refining = check_table(plane, points, args.viewpoint)
    else:
        # The shorthand's plane bounds the grasps as it always has; it informs the refinement only
        # where it passes the checks (a cloud in the camera's own frame with the default normal
        # has the camera under it).
        table = TablePlane.from_normal(normal, points)
        try:
            refining = check_table(table, points, args.viewpoint)
        except TablePlaneError as exc:
            refining = None
            args.notes.append(f"--table-normal: the refinement does not use the table: {exc}")

    from dsq.grasp.planner import PlannerSettings
    from dsq.grasp.selection import plan_grasps

    recogniser = _recogniser(args)
    dsqs = recogniser.recognise(points, args.viewpoint, table=refining)
    grasps = plan_grasps(dsqs, table.point, table.normal, rng_for(0),
                         PlannerSettings(max_grasps=args.max_grasps))
    result: dict[str, Any] = {"grasps": [g.to_json() for g in grasps], "primitives": [d.to_json() for d in dsqs]}
    text = json.dumps(result, indent=2)
    if args.out:
        outputs.set("--out", _write_text(text))
    if not grasps:
        args.notes.append("no collision-free grasp fits the Panda hand on this object")
    return _finish(args, outputs, text)


def recognise_command(args: argparse.Namespace) -> int:
    plane = None if args.table is None else parse_table(args.table)  # refused before the cloud is read
    outputs = OutputSet(inputs=(args.cloud,))
    outputs.add("--out", args.out, (".json",))
    outputs.add("--mesh", args.mesh, MESH_SUFFIXES)
    outputs.add("--png", args.png, (".png",))
    points = _load(args)
    table = None if plane is None else check_table(plane, points, args.viewpoint)
    if table is not None and args.viewpoint is None:
        args.notes.append("--table is not used with --viewpoint none: it constrains the refinement only")

    from dsq.shape.primitive import primitives_to_json

    recogniser = _recogniser(args)
    dsqs = recogniser.recognise(points, args.viewpoint, table=table)
    text = primitives_to_json(dsqs)
    if args.out:
        outputs.set("--out", _write_text(text))
    if args.mesh:
        from dsq.shape.union import union_mesh

        mesh = union_mesh(dsqs)
        outputs.set("--mesh", lambda tmp: mesh.export(file_obj=str(tmp), file_type=args.mesh.suffix.lower()[1:]))
    if args.png:
        from dsq.visualise import cloud_and_shapes_png

        outputs.set("--png", lambda tmp: cloud_and_shapes_png(points, dsqs, tmp,
                                                               title=f"{args.cloud.name}: {len(dsqs)} parts"))
    return _finish(args, outputs, json.dumps(json.loads(text), indent=2))


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "recognise":
            return recognise_command(args)
        if args.command == "grasp":
            return grasp_command(args)
    except (DsqError, OSError) as exc:  # bad input; anything else is a bug and keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 2
