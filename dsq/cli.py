"""Command line (DESIGN.md §6):

- ``python -m dsq recognise CLOUD [CLOUD ...] [--out shapes.json] [--mesh out.ply] [--png out.png] [--table a,b,c,d]``
- ``python -m dsq grasp CLOUD [CLOUD ...] [--out grasps.json] [--table a,b,c,d | --table-normal x,y,z]``
- ``python -m dsq scene DEPTH --intrinsics K [--camera-pose T] [--out scene.json] [--png …] [--mesh …]``
  (docs/scene.md)

CLOUD is a PLY, PCD, XYZ or NPY point cloud of one object (any frame, metres). ``recognise``
writes (``--out``, ``--mesh``, ``--png``: all of them or none), then prints, the DSQ JSON
(DESIGN.md §2); ``grasp`` the ranked grasps in CLOUD's frame, best first, with the primitives
they were planned on. ``--table a,b,c,d`` is the plane n·x + d = 0 the object rests on (CLOUD's
frame, n pointing up, metres): the estimate is held above it and brought down onto it, and
``grasp`` keeps the hand clear of it; ``grasp``'s ``--table-normal`` is the shorthand for the
plane with that normal through the cloud's lowest point (used in the refinement only where the
viewpoint is above it). Bad input gets one line on stderr and exit status 2.

With several clouds the models load once and every cloud is checked before any is estimated;
the options apply to each (one sensor, one frame; a PCD's ``VIEWPOINT`` is read per file).
``--out``, ``--mesh`` and ``--png`` then name folders (one may serve all three): each holds
``<name>.json``, ``<name>.ply`` (meshes are PLY there) and ``<name>.png`` per cloud, named
after the cloud's file, so the names must differ; a folder must be new, empty or written by
an earlier run of the same command, and is replaced whole once every output is made. stdout
is a JSON object of the clouds' results keyed by their paths. The shared steps
(:func:`check_for_recognise`, :func:`check_for_grasp`, :func:`estimate`, :func:`plan`) are
what :mod:`dsq.api` runs too.

Arguments, output paths, the cloud and the model files are checked before torch is imported,
so a mistake is reported at once. A reader that closes stdout early (``| head``) is not an
error: the files are written before anything is printed.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, Sequence

import numpy as np

from dsq.atomic import MARKER, atomic_dir, check_output_dir, check_plain_name, lock_output
from dsq.cloud.io import PreparedCloud, check_points, pcd_viewpoint, prepare_cloud, read_cloud
from dsq.errors import DsqError
from dsq.estimate.table import TablePlane, TablePlaneError, check_table, parse_table
from dsq.outputs import OutputPathError, OutputSet, Writer
from dsq.seeding import rng_for

if TYPE_CHECKING:  # torch and the planner's libraries load only on the paths that use them
    from dsq.estimate.recognition import Recogniser
    from dsq.grasp.planner import Grasp
    from dsq.shape.primitive import DSQ


class UsageError(DsqError):
    """A command-line value that cannot be used (one line naming the option)."""


#: Mesh formats by suffix; the first is the one written into a folder (several clouds).
MESH_SUFFIXES = (".ply", ".stl", ".obj", ".off", ".glb")
CLOUDS_HELP = ("point cloud file (.ply, .pcd, .xyz, .npy), metres, one object each; with several, the models load "
               "once and --out, --mesh, --png name folders of <name>.json, .ply, .png")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m dsq", description="Deformable-superquadric shape recognition.")
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recognise", help="estimate the full shape of one object as DSQs")
    rec.add_argument("clouds", metavar="CLOUD", type=Path, nargs="+", help=CLOUDS_HELP)
    rec.add_argument("--out", type=Path, help="write the DSQ JSON here (several clouds: a folder)")
    rec.add_argument("--mesh", type=Path, help=f"write the union of the DSQs as a mesh ({', '.join(MESH_SUFFIXES)}; "
                                               "several clouds: a folder of PLY files)")
    rec.add_argument("--png", type=Path, help="write a picture of the cloud over the fitted shapes (.png; several "
                                              "clouds: a folder)")
    grasp = sub.add_parser("grasp", help="ranked antipodal grasps for one object on a table")
    grasp.add_argument("clouds", metavar="CLOUD", type=Path, nargs="+", help=CLOUDS_HELP)
    grasp.add_argument("--out", type=Path, help="write the grasps JSON here (several clouds: a folder)")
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
    _add_scene_parser(sub)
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


@dataclass(frozen=True)
class CheckedCloud:
    """One object's cloud after every check, with the planes its estimate and its grasps use.

    ``points`` (m, 3) float64 metres, outliers removed (``removed`` of the ``read`` points that
    came in); ``viewpoint`` (3,) where the sensor was, same frame, or None; ``table`` the plane
    the refinement rests the estimate on (None: none); ``support`` the plane the grasps keep the
    hand clear of (None: not checked for grasping); ``unused_support`` why the refinement does
    not use ``support`` (None: it does, or there is none).
    """

    points: np.ndarray
    viewpoint: np.ndarray | None
    removed: int
    read: int
    table: TablePlane | None = None
    support: TablePlane | None = None
    unused_support: str | None = None


def _prepare(points: np.ndarray, viewpoint: np.ndarray | None, remove_outliers: bool,
             source: str | Path | None) -> PreparedCloud:
    cloud = prepare_cloud(points, source=source, remove_outliers=remove_outliers)
    if viewpoint is not None:
        from dsq.cloud.viewpoint import check_viewpoint

        check_viewpoint(cloud.points, viewpoint)
    return cloud


def check_for_recognise(points: np.ndarray, viewpoint: np.ndarray | None, table: TablePlane | None, *,
                        remove_outliers: bool = True, source: str | Path | None = None) -> CheckedCloud:
    """``points`` (n, 3) checked as ``recognise`` checks a cloud: :func:`~dsq.cloud.io.prepare_cloud`
    (outliers removed when ``remove_outliers``), ``viewpoint`` (3,) (None: unknown) against what is
    left, then ``table`` (None: none) against both (:func:`~dsq.estimate.table.check_table`).
    ``source`` names the cloud in the one-line errors. numpy and scipy only: no torch, no open3d."""
    cloud = _prepare(points, viewpoint, remove_outliers, source)
    checked = None if table is None else check_table(table, cloud.points, viewpoint)
    return CheckedCloud(cloud.points, viewpoint, cloud.removed, cloud.read, table=checked)


def check_for_grasp(points: np.ndarray, viewpoint: np.ndarray | None, table: TablePlane | None,
                    normal: np.ndarray, *, remove_outliers: bool = True,
                    source: str | Path | None = None) -> CheckedCloud:
    """As :func:`check_for_recognise`, with ``grasp``'s planes: ``table`` bounds the grasps and the
    refinement; without it, the plane with the upward unit ``normal`` (3,) through the lowest
    point bounds the grasps, and the refinement uses it only where it passes the checks."""
    cloud = _prepare(points, viewpoint, remove_outliers, source)
    unused = None
    if table is not None:
        support = refining = check_table(table, cloud.points, viewpoint)
    else:
        # The shorthand's plane bounds the grasps as it always has; it informs the refinement only
        # where it passes the checks (a cloud in the camera's own frame with the default normal
        # has the camera under it).
        support = TablePlane.from_normal(normal, cloud.points)
        try:
            refining = check_table(support, cloud.points, viewpoint)
        except TablePlaneError as exc:
            refining, unused = None, str(exc)
    return CheckedCloud(cloud.points, viewpoint, cloud.removed, cloud.read, refining, support, unused)


def estimate(recogniser: Recogniser, checked: CheckedCloud) -> list[DSQ]:
    """The DSQs of ``checked``'s object, in its frame: ``recognise``'s estimate, and ``grasp``'s."""
    return recogniser.recognise(checked.points, checked.viewpoint, table=checked.table)


def estimate_many(recogniser: Recogniser, checked: Sequence[CheckedCloud]) -> list[list[DSQ]]:
    """:func:`estimate` of several checked clouds in one batch per step
    (:meth:`~dsq.estimate.recognition.Recogniser.recognise_many`; equal to it to float32
    rounding). The commands estimate several clouds one by one instead, so that each cloud's
    file is the one a run on it alone writes."""
    return recogniser.recognise_many([c.points for c in checked], [c.viewpoint for c in checked],
                                     [c.table for c in checked])


def plan(checked: CheckedCloud, dsqs: list[DSQ], max_grasps: int, seed: int = 0) -> list[Grasp]:
    """At most ``max_grasps`` collision-free grasps on ``dsqs`` (the estimate of ``checked``, a
    cloud of :func:`check_for_grasp`), clear of its support plane, best first; ``seed`` seeds the
    planner's surface samples (``grasp`` uses 0). As in the trials, grasps back off from the
    table up to :data:`dsq.grasp.planner.MAX_STANDOFF` and keep the cloud's points out of the
    hand."""
    from dsq.grasp.planner import tabletop_settings
    from dsq.grasp.selection import plan_grasps

    if checked.support is None:
        raise ValueError("plan needs a cloud checked by check_for_grasp (it has no support plane)")
    return plan_grasps(dsqs, checked.support.point, checked.support.normal, rng_for(seed),
                       tabletop_settings(max_grasps), observed=checked.points)


def _load(args: argparse.Namespace, check: Callable[..., CheckedCloud]) -> list[tuple[Path, CheckedCloud]]:
    """Every cloud of ``args.clouds`` with ``check(points, viewpoint, source=cloud)`` of it.

    Cheap checks of every cloud first (its shape, values and count, the viewpoint's form), then
    the model files' presence, so those refusals come before torch is imported; then
    each cloud's outlier filter, geometric checks and viewpoint against the cloud. Notes for
    stderr go to ``args.notes``.
    """
    read = [(cloud, check_points(read_cloud(cloud), source=cloud), parse_viewpoint(args.viewpoint, cloud))
            for cloud in args.clouds]
    args.models, why = choose_models(args.models)
    args.notes = [f"models: {args.models} ({why})"]
    checked = []
    while read:
        cloud, points, viewpoint = read.pop(0)  # each cloud as read is let go once checked
        one = check(points, viewpoint, source=cloud)
        if one.removed:
            args.notes.append(f"{cloud}: removed {one.removed} of {one.read} points as outliers "
                              "(--keep-outliers keeps them)")
        checked.append((cloud, one))
    return checked


def _recogniser(args: argparse.Namespace):
    """The loaded networks of ``args.models``; the collector resumes once they are loaded."""
    from dsq.estimate.recognition import Recogniser

    recogniser = Recogniser.load(args.models, args.device)
    _resume_collector()
    return recogniser


def _finish(args: argparse.Namespace, outputs: OutputSet | _Outputs, text: str) -> int:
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


def _writer_of(folder: Path) -> str | None:
    """The writer that ``folder``'s dsq marker names (:data:`dsq.atomic.MARKER`), or None."""
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data.get("writer") if isinstance(data, dict) else None


def _check_folder(option: str, folder: Path, command: str, suffixes: tuple[str, ...], clouds: list[Path]) -> None:
    """Refuse (one line) a folder that ``command`` may not replace whole with several clouds' outputs."""
    shown = f"{option} {folder}"
    if folder.suffix.lower() in suffixes:
        raise OutputPathError(f"{shown}: with several clouds {option} names a folder (each cloud's output goes in "
                              f"it as <name>{suffixes[0]}), not a {folder.suffix} file")
    if not folder.parent.is_dir():
        raise OutputPathError(f"{shown}: folder {folder.parent} does not exist")
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise OutputPathError(f"{shown}: is not a folder; with several clouds {option} names a folder")
    if folder.is_dir() and any(folder.iterdir()) and _writer_of(folder) != command:
        raise OutputPathError(f"{shown}: holds files `python -m dsq {command}` did not write; give a new or empty "
                              "folder, or one an earlier run of it wrote (it is replaced whole)")
    for cloud in clouds:
        if folder.resolve() in cloud.resolve().parents:
            raise OutputPathError(f"{shown}: holds the input cloud {cloud}; choose another folder")
    check_output_dir(folder, command)  # what else atomic_dir refuses: the working folder, the root
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".dsq-probe.", dir=folder.parent))
    except OSError as exc:
        raise OutputPathError(f"{shown}: cannot write in {folder.parent} ({exc.strerror or type(exc).__name__})") \
            from None
    lock_output(folder)


def _check_names(clouds: list[Path]) -> None:
    """Refuse clouds whose outputs in a folder would not be plain names or would share one."""
    seen: dict[str, Path] = {}
    for cloud in clouds:
        name = check_plain_name(cloud.stem, f"{cloud}: with several clouds the outputs are named after the file; name")
        # Case-folded: on a case-insensitive filesystem Box.json and box.json are one file.
        if name.lower() in seen:
            raise OutputPathError(f"{cloud}: its outputs would have the name of {seen[name.lower()]}'s ({name}); "
                                  "with several clouds each output is named after its cloud's file")
        seen[name.lower()] = cloud


class _Outputs:
    """The outputs of one ``recognise`` or ``grasp`` run, checked before any work and written
    all together or not at all.

    One cloud: the files ``--out``, ``--mesh``, ``--png`` name (:class:`~dsq.outputs.OutputSet`).
    Several: the folders they name (the same one may serve several options), each holding
    ``<name><suffix>`` per cloud and replaced whole by :func:`~dsq.atomic.atomic_dir` once every
    output is made; a folder must be new, empty or written by an earlier run of ``command``.
    """

    def __init__(self, command: str, clouds: list[Path], given: dict[str, tuple[Path | None, tuple[str, ...]]]):
        resolved = [cloud.resolve() for cloud in clouds]
        for i, cloud in enumerate(clouds):
            if resolved[i] in resolved[:i]:
                raise UsageError(f"{cloud}: the cloud is given twice")
        self.command, self.several = command, len(clouds) > 1
        self.files = OutputSet(inputs=tuple(clouds))
        self.folders: dict[str, Path] = {}
        self.suffixes: dict[str, str] = {}
        self._writers: dict[Path, tuple[str, Writer]] = {}
        for option, (path, suffixes) in given.items():
            if not self.several:
                self.files.add(option, path, suffixes)
            elif path is not None:
                _check_folder(option, path, command, suffixes, clouds)
                self.folders[option], self.suffixes[option] = self._same_or_apart(option, path), suffixes[0]
        if self.folders:
            _check_names(clouds)

    def _same_or_apart(self, option: str, folder: Path) -> Path:
        """``folder``, or the spelling an earlier option gave it; refused when one holds the other."""
        for other, taken in self.folders.items():
            if folder.resolve() == taken.resolve():
                return taken
            if taken.resolve() in folder.resolve().parents or folder.resolve() in taken.resolve().parents:
                raise OutputPathError(f"{option} {folder}: one of it and {other} {taken} holds the other; "
                                      "give one folder for both, or two apart")
        return folder

    def wants(self, option: str) -> bool:
        """Whether ``option`` was given."""
        return option in self.folders or option in self.files.targets

    def path(self, option: str, cloud: Path) -> Path:
        """Where ``option``'s output of ``cloud`` goes."""
        if option in self.folders:
            return self.folders[option] / f"{cloud.stem}{self.suffixes[option]}"
        return self.files.targets[option]

    def set(self, option: str, cloud: Path, writer: Writer) -> None:
        """Give ``option``'s output of ``cloud``: ``writer(tmp_path)`` writes it at commit time."""
        if option in self.folders:
            self._writers[self.path(option, cloud)] = (option, writer)
        else:
            self.files.set(option, writer)

    def commit(self) -> None:
        """Write every output (OSError: :class:`~dsq.outputs.OutputPathError`, nothing written)."""
        if not self.several:
            self.files.commit()
            return
        with contextlib.ExitStack() as stack:
            temporary = {folder: stack.enter_context(atomic_dir(folder, self.command))
                         for folder in dict.fromkeys(self.folders.values())}
            for path, (option, writer) in self._writers.items():
                try:
                    writer(temporary[path.parent] / path.name)
                except OSError as exc:
                    raise OutputPathError(f"{option} {path}: cannot write ({exc.strerror or type(exc).__name__}); "
                                          "nothing was written") from None


def _note(args: argparse.Namespace, cloud: Path, text: str) -> None:
    """A note about one cloud, named when there are several."""
    args.notes.append(text if len(args.clouds) == 1 else f"{cloud}: {text}")


def _printed(results: dict[Path, Any]) -> str:
    """stdout: the one cloud's JSON object, or the clouds' objects keyed by their paths."""
    if len(results) == 1:
        return json.dumps(next(iter(results.values())), indent=2)
    return json.dumps({str(cloud): value for cloud, value in results.items()}, indent=2)


def grasp_command(args: argparse.Namespace) -> int:
    if args.table is not None and args.table_normal is not None:
        raise UsageError("give --table or --table-normal, not both")
    # Both forms are parsed before the cloud is read, so a malformed one is refused at once.
    plane = None if args.table is None else parse_table(args.table)
    normal = parse_normal("0,0,1" if args.table_normal is None else args.table_normal)
    if args.max_grasps < 1:
        raise UsageError(f"--max-grasps must be at least 1, got {args.max_grasps}")
    outputs = _Outputs("grasp", args.clouds, {"--out": (args.out, (".json",))})
    clouds = _load(args, lambda points, viewpoint, source: check_for_grasp(
        points, viewpoint, plane, normal, remove_outliers=not args.keep_outliers, source=source))
    for cloud, checked in clouds:
        if checked.unused_support is not None:
            _note(args, cloud, f"--table-normal: the refinement does not use the table: {checked.unused_support}")

    recogniser = _recogniser(args)
    results = {}
    for cloud, checked in clouds:
        dsqs = estimate(recogniser, checked)
        grasps = plan(checked, dsqs, args.max_grasps)
        results[cloud] = {"grasps": [g.to_json() for g in grasps], "primitives": [d.to_json() for d in dsqs]}
        if outputs.wants("--out"):
            outputs.set("--out", cloud, _write_text(json.dumps(results[cloud], indent=2)))
        if not grasps:
            _note(args, cloud, "no collision-free grasp fits the Panda hand on this object")
    return _finish(args, outputs, _printed(results))


def _mesh_writer(dsqs: list[DSQ], path: Path) -> Writer:
    from dsq.shape.union import union_mesh

    mesh = union_mesh(dsqs)
    return lambda tmp: mesh.export(file_obj=str(tmp), file_type=path.suffix.lower()[1:])


def _png_writer(cloud: Path, points: np.ndarray, dsqs: list[DSQ]) -> Writer:
    from dsq.visualise import cloud_and_shapes_png

    return lambda tmp: cloud_and_shapes_png(points, dsqs, tmp, title=f"{cloud.name}: {len(dsqs)} parts")


def recognise_command(args: argparse.Namespace) -> int:
    plane = None if args.table is None else parse_table(args.table)  # refused before the cloud is read
    outputs = _Outputs("recognise", args.clouds, {"--out": (args.out, (".json",)), "--mesh": (args.mesh, MESH_SUFFIXES),
                                                  "--png": (args.png, (".png",))})
    clouds = _load(args, lambda points, viewpoint, source: check_for_recognise(
        points, viewpoint, plane, remove_outliers=not args.keep_outliers, source=source))
    if plane is not None and all(checked.viewpoint is None for _, checked in clouds):
        args.notes.append("--table is not used with --viewpoint none: it constrains the refinement only")

    from dsq.shape.primitive import primitives_to_json

    recogniser = _recogniser(args)
    results = {}
    for cloud, checked in clouds:
        dsqs = estimate(recogniser, checked)
        text = primitives_to_json(dsqs)
        if outputs.wants("--out"):
            outputs.set("--out", cloud, _write_text(text))
        if outputs.wants("--mesh"):
            outputs.set("--mesh", cloud, _mesh_writer(dsqs, outputs.path("--mesh", cloud)))
        if outputs.wants("--png"):
            outputs.set("--png", cloud, _png_writer(cloud, checked.points, dsqs))
        results[cloud] = json.loads(text)
    return _finish(args, outputs, _printed(results))


def _add_scene_parser(sub: Any) -> None:
    """The ``scene`` subcommand: a depth frame of a table with objects → every object's DSQs and grasps."""
    scene = sub.add_parser("scene", help="objects on a table in one depth frame: their DSQs and ranked grasps")
    scene.add_argument("depth", type=Path, help="depth frame: 16-bit PNG (millimetres unless --depth-scale), .npy or "
                                                ".npz (metres; npz key 'depth'), or an organised .pcd")
    scene.add_argument("--intrinsics", type=Path, required=True,
                       help="camera intrinsics, JSON or YAML: ROS CameraInfo (K, width, height), ROS "
                            "camera_calibration (camera_matrix, image_width, image_height) or open3d "
                            "PinholeCameraIntrinsic (intrinsic_matrix, width, height)")
    scene.add_argument("--camera-pose", type=Path, default=None,
                       help="4x4 camera-to-robot transform (JSON/YAML nested list or .npy); the results are then "
                            "in the robot's frame (default: the camera's, OpenCV axes)")
    scene.add_argument("--depth-scale", type=float, default=None,
                       help="metres per depth unit (default: 0.001 for PNG, 1 for the others)")
    scene.add_argument("--out", type=Path, help="write the scene JSON here (docs/scene.md)")
    scene.add_argument("--png", type=Path, help="write the depth frame with the objects, estimates and best grasps")
    scene.add_argument("--mesh", type=Path, help=f"write the union of all objects' DSQs ({', '.join(MESH_SUFFIXES)})")
    scene.add_argument("--max-grasps", type=int, default=20, help="grasps kept per object (default 20)")
    scene.add_argument("--no-creases", dest="creases", action="store_false",
                       help="part objects at depth jumps only, not at concave creases (a lone object's handle stays "
                            "on it; objects that touch merge)")
    scene.add_argument("--models", type=Path, default=None,
                       help="folder with seg.pt and fit.pt (default: data/models if trained there, else the "
                            "weights shipped in the package)")
    scene.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))


def _scene(args: argparse.Namespace) -> int:
    """``python -m dsq scene``: files checked, the frame read and segmented (its refusals come
    before torch is imported), then the networks loaded and every object recognised and grasped
    (docs/scene.md)."""
    import time

    from dsq.scene.calibration import read_camera_pose, read_intrinsics
    from dsq.scene.frame_io import check_depth, read_depth

    if args.max_grasps < 1:
        raise UsageError(f"--max-grasps must be at least 1, got {args.max_grasps}")
    outputs = OutputSet(inputs=tuple(p for p in (args.depth, args.intrinsics, args.camera_pose) if p is not None))
    outputs.add("--out", args.out, (".json",))
    outputs.add("--png", args.png, (".png",))
    outputs.add("--mesh", args.mesh, MESH_SUFFIXES)
    intrinsics = read_intrinsics(args.intrinsics)
    pose = None if args.camera_pose is None else read_camera_pose(args.camera_pose)
    depth = check_depth(read_depth(args.depth, args.depth_scale), intrinsics, args.depth)
    args.models, why = choose_models(args.models)
    args.notes = [f"models: {args.models} ({why})"]

    from dsq.scene.pipeline import complete_scene
    from dsq.scene.report import scene_json, scene_mesh
    from dsq.scene.segmentation import SceneError, segment_depth

    began = time.perf_counter()
    try:
        segmentation = segment_depth(depth, intrinsics, creases=args.creases)
    except SceneError as exc:
        raise SceneError(f"{args.depth}: {exc}") from None
    timings = {"segment": time.perf_counter() - began}
    result = complete_scene(segmentation, intrinsics, _recogniser(args), pose, args.max_grasps, 0, timings)
    text = json.dumps(scene_json(result), indent=2)
    if args.out:
        outputs.set("--out", _write_text(text))
    if args.mesh:
        mesh = scene_mesh(result)
        outputs.set("--mesh", lambda tmp: mesh.export(file_obj=str(tmp), file_type=args.mesh.suffix.lower()[1:]))
    if args.png:
        from dsq.scene.picture import scene_png

        title = f"{args.depth.name}: {len(result.objects)} objects, {len(result.ranking)} grasps"
        outputs.set("--png", lambda tmp: scene_png(result, depth, tmp, title))
    args.notes += [f"{args.depth}: {note}" for note in result.notes]
    args.notes += [f"object {k}: {obj.note}" for k, obj in enumerate(result.objects) if obj.note]
    args.notes.append(f"scene: {len(result.objects)} objects, {len(result.ranking)} grasps in the {result.frame} frame; "
                      + ", ".join(f"{name} {seconds:.2f} s" for name, seconds in result.timings.items()))
    return _finish(args, outputs, text)


def main(argv: list[str] | None = None) -> int:
    # Idle OpenMP threads (torch's, open3d's) sleep instead of spinning, unless the user chose:
    # on a shared CPU spinning threads hold the cores the working ones wait for (one estimate on
    # 2 shared cores: 3-9 s instead of 0.2-0.3 s). The numbers are the same. Read as torch loads.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    args = _parser().parse_args(argv)
    try:
        if args.command == "recognise":
            return recognise_command(args)
        if args.command == "grasp":
            return grasp_command(args)
        if args.command == "scene":
            return _scene(args)
    except (DsqError, OSError) as exc:  # bad input; anything else is a bug and keeps its traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 2


#: True while :func:`run` has the cyclic garbage collector paused for the imports.
_collector_paused = False


def run(argv: list[str] | None = None) -> NoReturn:
    """``python -m dsq``: :func:`main` (``argv``, default the process's arguments) as a process
    of its own, ended by :func:`exit_with`.

    The cyclic garbage collector is paused until the networks are loaded: torch's import and
    the models' make some 170,000 objects, all kept until exit, and the collections
    they would trigger find no garbage (0.2–0.3 s of the command's 2 s on 2 cores). A collector
    the caller had switched off stays off."""
    global _collector_paused
    if gc.isenabled():
        gc.disable()
        _collector_paused = True
    exit_with(main(argv))


def _resume_collector() -> None:
    """End :func:`run`'s pause of the collector, if there is one. What the imports made
    is frozen first (:func:`gc.freeze`): it lives until exit, so later collections need not walk
    it."""
    global _collector_paused
    if _collector_paused:
        gc.freeze()
        gc.enable()
        _collector_paused = False


def exit_with(status: int) -> NoReturn:
    """End the process with ``status``, as ``python -m dsq`` does after :func:`main`.

    Every output is written and closed by then. The interpreter's exit would still
    garbage-collect the millions of objects torch's import made (0.5–0.6 s on 2 cores);
    frozen (:func:`gc.freeze`), they are skipped. Only for a process that ends here: in a
    process that goes on, frozen objects are never collected."""
    gc.freeze()
    sys.exit(status)
