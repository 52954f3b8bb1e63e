"""The objects of the grasping trials: the thesis's Table 4.3 household objects, each stood in
for by the synthesized object of the matching class whose size is closest, and users' own
meshes.

Reference sizes are the objects' outer dimensions (m), sorted ascending, as commonly
measured (a regulation baseball is 73–75 mm across, a tennis ball 65–69 mm, a Pringles can
75 × 230 mm, …); they only pick *which* synthesized object stands in, and the trial reports
the stand-in's own size. The match is the object of the class, preferring the test split
(never seen in training), with the smallest ‖log(extents / reference)‖ among those not already
standing in for another Table 4.3 object (when the class has enough).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import trimesh

from dsq.errors import DsqError
from dsq.objects.mesh_io import load_labelled_mesh
from dsq.objects.table import read_object_table
from dsq.shape.primitive import DSQ, primitives_from_json

#: Table 4.3 object → (synthesized class, sorted outer dimensions in metres).
THESIS_OBJECTS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "snack_box": ("box", (0.045, 0.12, 0.19)),
    "cube": ("box", (0.05, 0.05, 0.05)),
    "spam": ("box", (0.05, 0.09, 0.10)),
    "pringles": ("cylinder", (0.075, 0.075, 0.23)),
    "baseball": ("ellipsoid", (0.074, 0.074, 0.074)),
    "tennis_ball": ("ellipsoid", (0.067, 0.067, 0.067)),
    "apple": ("ellipsoid", (0.07, 0.075, 0.075)),
    "bottle": ("bottle", (0.065, 0.065, 0.22)),
    "screwdriver": ("screwdriver", (0.03, 0.03, 0.20)),
    "hammer": ("hammer", (0.03, 0.10, 0.28)),
    "dumbbell": ("dumbbell", (0.06, 0.06, 0.18)),
    "banana": ("truncated_torus", (0.035, 0.07, 0.18)),
    "mug": ("mug", (0.08, 0.10, 0.11)),
    "padlock": ("padlock", (0.03, 0.05, 0.08)),
}


class TrialObjectError(DsqError):
    """A trial object or mesh set that cannot be used (one line naming it)."""


@dataclass
class TrialObject:
    """One object of a trial set: its ``name``, ``cls``, ``set`` (``thesis`` or the name of a
    user mesh folder), ``parts`` (true DSQs in the object frame; empty for a user mesh),
    ``mesh`` (watertight, object frame), ``source`` (object id or file), ``extents`` (3,)
    sorted outer dimensions (m) and, for a user mesh, its convex ``pieces`` for collision."""

    name: str
    cls: str
    set: str
    parts: list[DSQ]
    mesh: trimesh.Trimesh
    source: str
    extents: np.ndarray
    pieces: list[trimesh.Trimesh] | None = None


def _extents(mesh: trimesh.Trimesh) -> np.ndarray:
    return np.sort(np.ptp(np.asarray(mesh.vertices), axis=0))


def match_thesis_objects(objects_dir: Path, root: Path = Path("."), names: Sequence[str] | None = None
                         ) -> list[TrialObject]:
    """The stand-in of each Table 4.3 object (all of :data:`THESIS_OBJECTS` by default), from
    ``objects_dir/objects.parquet``; :class:`TrialObjectError` when a class has no synthesized object."""
    rows = read_object_table(objects_dir, ("object_id", "class", "split", "parts", "mesh"))
    chosen = []
    for name in names or list(THESIS_OBJECTS):
        if name not in THESIS_OBJECTS:
            raise TrialObjectError(f"unknown trial object {name!r}; known: {', '.join(THESIS_OBJECTS)}")
        cls, reference = THESIS_OBJECTS[name]
        candidates = [r for r in rows if r["class"] == cls]
        if not candidates:
            raise TrialObjectError(f"no synthesized object of class {cls!r} to stand in for {name!r}")
        pool = [r for r in candidates if r["split"] == "test"] or candidates
        meshes = {r["object_id"]: load_labelled_mesh(root / r["mesh"]).to_trimesh() for r in pool}
        misfit = [float(np.linalg.norm(np.log(_extents(meshes[r["object_id"]]) / np.asarray(reference))))
                  for r in pool]
        order = np.argsort(misfit, kind="stable")
        # Distinct stand-ins where the class has enough objects (three balls, three boxes).
        unused = [i for i in order if pool[i]["object_id"] not in {c.source for c in chosen}]
        best = pool[int(unused[0] if unused else order[0])]
        mesh = meshes[best["object_id"]]
        chosen.append(TrialObject(name, cls, "thesis", primitives_from_json(best["parts"]), mesh,
                                  best["object_id"], _extents(mesh)))
    return chosen


#: Mesh files a user's trial set may hold.
MESH_SUFFIXES = (".obj", ".stl", ".ply")


def convex_pieces(mesh: trimesh.Trimesh, threshold: float = 0.05, max_hulls: int = 16) -> list[trimesh.Trimesh]:
    """Approximate convex decomposition of a watertight ``mesh`` by CoACD (concavity
    ``threshold``, at most ``max_hulls`` pieces; seeded, so deterministic)."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=threshold,
                            max_convex_hull=max_hulls, seed=0)
    return [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=False) for v, f in parts]


def load_mesh_set(folder: Path, scale: float = 1.0, name: str | None = None, threshold: float = 0.05,
                  max_hulls: int = 16) -> list[TrialObject]:
    """Every OBJ / STL / PLY mesh in ``folder`` (sorted by file name) as a trial object of
    set ``name`` (default: the folder's name): scaled by ``scale`` (to metres), centred on
    its bounding box, collision shapes by :func:`convex_pieces`. :class:`TrialObjectError` naming the
    file when a mesh cannot be read, is not watertight, or is not 5 mm – 30 cm across."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TrialObjectError(f"mesh set folder not found: {folder}")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise TrialObjectError(f"no {'/'.join(s[1:] for s in MESH_SUFFIXES)} meshes in {folder}")
    objects = []
    for path in files:
        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as exc:  # trimesh raises many kinds; one line is what users need
            raise TrialObjectError(f"{path}: cannot read mesh ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) * scale, np.asarray(mesh.faces))
        if not mesh.is_watertight:
            raise TrialObjectError(f"{path}: the mesh is not watertight (a trial needs a solid with a volume)")
        size = float(np.ptp(mesh.vertices, axis=0).max())
        if not 0.005 <= size <= 0.3:
            raise TrialObjectError(f"{path}: {size:.3g} m across after scale {scale:g}; expected 0.005-0.3 m (wrong scale?)")
        mesh.apply_translation(-0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)))
        objects.append(TrialObject(path.stem, "user", name or folder.name, [], mesh, path.name, _extents(mesh),
                                   convex_pieces(mesh, threshold, max_hulls)))
    return objects
