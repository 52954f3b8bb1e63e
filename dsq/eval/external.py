"""Objects no one in the project made: the out-of-distribution tables of stage ``evaluate``.

Watertight meshes that installed packages ship (pybullet_data's household and toy meshes and
its ``random_urdfs`` of :data:`EVALUATION_URDFS`), each scaled to a household size and seen
in one noisy view of the project's camera (stage ``render``'s intrinsics and noise), under
two protocols, each its own table:

- **free pose** (``free_pose``): the mesh turned to a seeded random 3-D orientation, seen from
  one of stage ``render``'s 16 viewpoints; no table.
- **tabletop** (``tabletop``): the mesh at rest on a table (z = 0) in one of its stable poses
  (trimesh's, drawn by their probabilities), a random yaw and a position in the grasp trials'
  placement area, seen from the grasp trials' fixed camera (:data:`TABLETOP_CAMERA`); the
  table plane is known to every method.

A multi-body mesh (teddy's 15 convex pieces, the random objects' 2–6 boxes and cylinders) is
the union of its bodies (:func:`body_union`): ray parity on the raw file would count the space
where two bodies touch or overlap as empty. Nothing is downloaded. None of these meshes, and
no ``random_urdfs`` 000–099, enter training (stage ``synth`` builds its objects from
primitives alone; ``tests/test_eval_external.py`` checks it).

Beside the methods, the naive completions of the visible points (:data:`NAIVE_SHAPES`: their
convex hull and bounding box, extruded to the table where it is known) and the ceiling of a
convex completion (:mod:`dsq.eval.ceiling`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from dsq import view_protocols
from dsq.body_union import MeshVolumeError
from dsq.body_union import body_union as union_of_bodies
from dsq.estimate.table import TablePlane
from dsq.render.camera import Intrinsics
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for

__all__ = ["EVALUATION_URDFS", "EXTERNAL_MESHES", "ExternalMeshError", "ExternalSample", "HOUSEHOLD_TOYS",
           "NAIVE_SHAPES", "PROTOCOLS", "SIZE_RANGE", "TABLETOP_CAMERA", "body_union", "external_mesh",
           "external_samples", "visible_box", "visible_hull"]

#: pybullet_data's household and toy meshes whose bodies are all watertight once their texture
#: seams are merged (animals, a ball, a ring, toy blocks, a tray, a stone, a traffic cone, …).
HOUSEHOLD_TOYS: tuple[str, ...] = (
    "bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "torus/torus_textured.obj", "soccerball.obj",
    "toys/shape_sorter.obj", "toys/cylinder.obj", "toys/prism.obj", "toys/concave_box.obj", "jenga/jenga.obj",
    "domino/domino.obj", "sphere_smooth.obj", "stone.obj", "tray/tray_textured.obj", "cube.obj",
    "racecar/meshes/cone.obj",
)
#: The fixed evaluation index list of pybullet_data's procedurally generated ``random_urdfs``
#: (all of 000–099 are reserved for evaluation; these are the ones scored).
EVALUATION_URDFS: tuple[int, ...] = tuple(range(24))
#: Every external mesh, in table order.
EXTERNAL_MESHES: tuple[str, ...] = HOUSEHOLD_TOYS + tuple(f"random_urdfs/{i:03d}/{i:03d}.obj"
                                                          for i in EVALUATION_URDFS)
#: The two protocols, each its own table (module docstring; :mod:`dsq.view_protocols`).
PROTOCOLS = view_protocols.PROTOCOLS
SIZE_RANGE, TABLETOP_CAMERA, PLACEMENT, TABLE = (view_protocols.SIZE_RANGE, view_protocols.TABLETOP_CAMERA,
                                                 view_protocols.PLACEMENT, view_protocols.TABLE)


class ExternalMeshError(MeshVolumeError):
    """An external mesh that is missing or not watertight; one line naming it."""


@dataclass
class ExternalSample:
    """One view of one external object under one protocol.

    ``name``: the mesh's path in pybullet_data; ``pose`` (4, 4) the similarity (scale ·
    rotation, translation) from the mesh file's frame (after :func:`body_union`) into the
    sample frame; ``mesh`` the object there; ``points`` (n, 3) the view; ``camera`` (3,) its
    optical centre; ``camera_pose`` (4, 4) camera-to-sample (OpenCV axes) and ``intrinsics``
    the camera's, ``pixels`` (n, 2)
    and ``depth`` (n,) the image positions and noisy depths of the points (for the carving of
    :mod:`dsq.eval.ceiling`); ``table`` the support plane (tabletop only)."""

    sample_id: str
    name: str
    protocol: str
    view: int
    pose: np.ndarray
    mesh: trimesh.Trimesh
    points: np.ndarray
    camera: np.ndarray
    camera_pose: np.ndarray
    intrinsics: Intrinsics
    pixels: np.ndarray
    depth: np.ndarray
    table: TablePlane | None = None


def body_union(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    """One watertight mesh for the union of the bodies of ``mesh`` (:func:`dsq.body_union.body_union`);
    :class:`ExternalMeshError` when a body is not a watertight volume."""
    try:
        return union_of_bodies(mesh, name)
    except MeshVolumeError as exc:
        raise ExternalMeshError(str(exc)) from None


@lru_cache(maxsize=64)
def external_mesh(name: str) -> trimesh.Trimesh:
    """The shipped mesh ``name`` in its file frame, texture seams merged, as the union of its
    bodies (cached: treat as read-only, copy before transforming)."""
    import pybullet_data

    path = Path(pybullet_data.getDataPath()) / name
    if not path.is_file():
        raise ExternalMeshError(f"{path}: external mesh not found (is pybullet installed?)")
    mesh = trimesh.load(str(path), force="mesh", process=True)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    return body_union(mesh, str(path))


@lru_cache(maxsize=64)
def _stable_poses(name: str) -> tuple[np.ndarray, np.ndarray]:
    return view_protocols.stable_poses(external_mesh(name))


def _sample(name: str, index: int, protocol: str, view: view_protocols.PosedView) -> ExternalSample:
    return ExternalSample(f"{protocol}/{name}/s{index:02d}", name, protocol, view.view, view.pose, view.mesh,
                          view.points, view.camera_pose[:3, 3].copy(), view.camera_pose, view.intrinsics,
                          view.pixels, view.depth, view.table)


def _free_pose_sample(name: str, index: int, seed: int, settings: RenderSettings) -> ExternalSample:
    view = view_protocols.free_pose_view(external_mesh(name), rng_for(seed, "external", name, index), settings,
                                         f"external-{name}-{index}")
    if view is None:
        raise ExternalMeshError(f"{name}: no view of free-pose sample {index} kept enough points")
    return _sample(name, index, "free_pose", view)


def _tabletop_sample(name: str, index: int, seed: int, settings: RenderSettings) -> ExternalSample:
    view = view_protocols.tabletop_view(external_mesh(name), _stable_poses(name), rng_for(seed, "tabletop", name, index),
                                        settings)
    return _sample(name, index, "tabletop", view)


def external_samples(seed: int, views_per_mesh: int, settings: RenderSettings,
                     names: tuple[str, ...] = EXTERNAL_MESHES,
                     protocols: tuple[str, ...] = PROTOCOLS) -> list[ExternalSample]:
    """``views_per_mesh`` samples of every mesh of ``names`` under each of ``protocols``
    (protocol by protocol), each its own scale, pose and view, drawn from
    ``rng_for(seed, "external" | "tabletop", name, index)``."""
    build = {"free_pose": _free_pose_sample, "tabletop": _tabletop_sample}
    unknown = sorted(set(protocols) - set(build))
    if unknown:
        raise ValueError(f"unknown protocol(s) {unknown}; expected {', '.join(PROTOCOLS)}")
    return [build[p](name, index, seed, settings) for p in protocols for name in names
            for index in range(views_per_mesh)]


def visible_hull(points: np.ndarray, table: TablePlane | None = None) -> trimesh.Trimesh | None:
    """The convex hull of the visible points (n, 3), extruded to the ``table`` where it is known
    (:func:`dsq.grasp.hull.support_hull`); None when it has no volume."""
    if table is None:
        return trimesh.convex.convex_hull(points)
    from dsq.grasp.hull import support_hull

    hull = support_hull(points, -table.offset * table.normal, table.normal)
    return None if hull is None else trimesh.Trimesh(hull.vertices, hull.faces, process=False)


def visible_box(points: np.ndarray, table: TablePlane | None = None) -> trimesh.Trimesh | None:
    """The minimum-volume oriented bounding box of the visible points (n, 3), as a mesh; on a
    known ``table`` the gravity-aligned box resting on it (:func:`dsq.grasp.obb.fit_support_box`)."""
    if table is None:
        transform, extents = trimesh.bounds.oriented_bounds(points)
        return trimesh.creation.box(extents=extents, transform=np.linalg.inv(transform))
    from dsq.grasp.obb import fit_support_box

    box = fit_support_box(points, -table.offset * table.normal, table.normal)
    return None if box is None else trimesh.creation.box(extents=box.extents, transform=box.pose)


#: The registry's naive completions (``kind == "points"`` methods of the out-of-distribution
#: tables) → the mesh each makes of the visible points and the table (None where unknown).
NAIVE_SHAPES: dict[str, Callable[[np.ndarray, TablePlane | None], trimesh.Trimesh | None]] = {
    "hull": visible_hull, "box": visible_box, "obb": visible_box,
}
