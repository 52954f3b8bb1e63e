"""Objects no one in the project made: the out-of-distribution table of stage ``evaluate``.

Watertight meshes that installed packages ship (pybullet_data's), each scaled to a household
size and turned to a seeded random orientation, rendered by the project's camera (stage
``render``'s settings and noise), one seeded view per sample. Nothing is downloaded. Beside
the methods, two naive completions of the visible points: their convex hull and their
oriented bounding box (:func:`visible_hull`, :func:`visible_box`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dsq.errors import DsqError
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for

__all__ = ["EXTERNAL_MESHES", "ExternalSample", "NAIVE_SHAPES", "external_mesh", "external_samples", "visible_box",
           "visible_hull"]

#: pybullet_data meshes (relative to ``pybullet_data.getDataPath()``) that are watertight once
#: their texture seams are merged: free-form animals, a ball, a torus, toys and three of its
#: procedurally generated random objects.
EXTERNAL_MESHES: tuple[str, ...] = (
    "bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "torus/torus_textured.obj", "soccerball.obj",
    "toys/shape_sorter.obj", "toys/cylinder.obj", "random_urdfs/000/000.obj", "random_urdfs/001/001.obj",
    "random_urdfs/003/003.obj",
)
#: Longest side (m) of a scaled external object: uniform in this range, seeded per sample.
SIZE_RANGE = (0.08, 0.18)


class ExternalMeshError(DsqError):
    """An external mesh that is missing or not watertight; one line naming it."""


@dataclass
class ExternalSample:
    """One view of one external object: ``name`` (the mesh's path in pybullet_data), ``pose``
    (4, 4) the similarity (scale · rotation, translation) from the shipped mesh's file frame
    into the sample frame, ``mesh`` the object there, ``points`` (n, 3) the view, ``camera``
    (3,) its optical centre."""

    sample_id: str
    name: str
    view: int
    pose: np.ndarray
    mesh: trimesh.Trimesh
    points: np.ndarray
    camera: np.ndarray


def external_mesh(name: str) -> trimesh.Trimesh:
    """The shipped mesh ``name`` in its file frame, texture seams merged, checked watertight."""
    import pybullet_data

    path = Path(pybullet_data.getDataPath()) / name
    if not path.is_file():
        raise ExternalMeshError(f"{path}: external mesh not found (is pybullet installed?)")
    mesh = trimesh.load(str(path), force="mesh", process=True)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    if not mesh.is_volume:
        raise ExternalMeshError(f"{path}: not a watertight volume, cannot score IoU against it")
    return mesh


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))


def external_samples(seed: int, views_per_mesh: int, settings: RenderSettings,
                     names: tuple[str, ...] = EXTERNAL_MESHES) -> list[ExternalSample]:
    """``views_per_mesh`` samples of every mesh of ``names``, each its own scale, orientation and
    view, all drawn from ``rng_for(seed, "external", name, index)``."""
    from dsq.render.views import render_mesh

    samples = []
    for name in names:
        base = external_mesh(name)
        for index in range(views_per_mesh):
            rng = rng_for(seed, "external", name, index)
            pose = _random_rotation(rng)
            pose[:3, :3] *= rng.uniform(*SIZE_RANGE) / float(base.extents.max())
            pose[:3, 3] = -pose[:3, :3] @ base.bounding_box.centroid
            mesh = base.copy().apply_transform(pose)
            labelled = LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))
            views, _ = render_mesh(labelled, f"external-{name}-{index}", settings)
            view = views[int(rng.integers(len(views)))]
            samples.append(ExternalSample(f"external/{name}/s{index:02d}", name, view.view, pose, mesh,
                                          view.points.astype(np.float64), view.camera_pose[:3, 3].copy()))
    return samples


def visible_hull(points: np.ndarray) -> trimesh.Trimesh:
    """The convex hull of the visible points (n, 3): the naive completion that adds nothing."""
    return trimesh.convex.convex_hull(points)


def visible_box(points: np.ndarray) -> trimesh.Trimesh:
    """The oriented bounding box of the visible points (n, 3), as a mesh."""
    transform, extents = trimesh.bounds.oriented_bounds(points)
    return trimesh.creation.box(extents=extents, transform=np.linalg.inv(transform))


#: The registry's naive completions (``kind == "points"`` methods of the external table) →
#: the mesh each makes of the visible points.
NAIVE_SHAPES = {"hull": visible_hull, "box": visible_box}
