"""Part-labelled triangle meshes on disk: binary PLY with a per-face ``part`` property."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dsq.atomic import atomic_file


@dataclass
class LabelledMesh:
    """``vertices`` (v, 3) float64, ``faces`` (f, 3) int64, ``face_part`` (f,) int64: index of
    the part (into the object's ``parts`` list) that each triangle belongs to."""

    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray


def save_labelled_mesh(path: str | Path, mesh: LabelledMesh) -> None:
    """Write ``mesh`` atomically as binary PLY (float32 vertices, uint8 ``part`` per face)."""
    if mesh.face_part.shape != (len(mesh.faces),):
        raise ValueError("face_part must have one entry per face")
    if len(mesh.faces) and (mesh.face_part.min() < 0 or mesh.face_part.max() > 255):
        raise ValueError("face_part must fit in uint8")
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    tm.face_attributes["part"] = mesh.face_part.astype(np.uint8)
    with atomic_file(path) as tmp:
        tmp.write_bytes(tm.export(file_type="ply", include_attributes=True))


def load_labelled_mesh(path: str | Path) -> LabelledMesh:
    """Read a mesh written by :func:`save_labelled_mesh`."""
    tm = trimesh.load(str(path), file_type="ply", process=False, force="mesh")
    raw = tm.metadata.get("_ply_raw", {}).get("face", {}).get("data")
    if raw is None or "part" not in raw.dtype.names:
        raise ValueError(f"{path}: PLY has no per-face 'part' property")
    return LabelledMesh(
        np.asarray(tm.vertices, dtype=np.float64),
        np.asarray(tm.faces, dtype=np.int64),
        np.asarray(raw["part"], dtype=np.int64).reshape(-1),
    )
