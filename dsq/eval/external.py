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

from dsq.errors import DsqError
from dsq.estimate.table import TablePlane
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics, look_at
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
#: The two protocols, each its own table (module docstring).
PROTOCOLS: tuple[str, ...] = ("free_pose", "tabletop")
#: Longest side (m) of a scaled external object: uniform in this range, seeded per sample.
SIZE_RANGE = (0.08, 0.18)
#: The grasp trials' fixed camera (:mod:`dsq.sim.scene`): eye and target (m, world frame,
#: table top z = 0), and their placement area x, y (m) (:class:`dsq.trials.trial.TrialSettings`);
#: a test checks both against the trials'.
TABLETOP_CAMERA = (np.array([1.2, 0.0, 0.6]), np.array([0.5, 0.0, 0.0]))
PLACEMENT = ((0.45, 0.6), (-0.12, 0.12))
#: The table of the tabletop protocol: z = 0, normal up.
TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)


class ExternalMeshError(DsqError):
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
    """One watertight mesh for the union of the bodies (connected components) of ``mesh``
    (manifold3d's boolean union). Raises :class:`ExternalMeshError` when a body is not a
    watertight volume."""
    bodies = mesh.split(only_watertight=False, repair=False)  # repair would quietly fill holes
    if not all(b.is_volume for b in bodies):
        raise ExternalMeshError(f"{name}: a body is not a watertight volume, cannot score IoU against it")
    if len(bodies) == 1:
        return mesh
    import manifold3d

    solids = [manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(b.vertices, np.float64),
                                                  tri_verts=np.asarray(b.faces, np.uint32))) for b in bodies]
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh()
    # process=False: merging near-coincident vertices of touching bodies would pinch edges.
    return trimesh.Trimesh(np.asarray(union.vert_properties)[:, :3], np.asarray(union.tri_verts), process=False)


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
    """trimesh's stable resting poses (k, 4, 4) of mesh ``name`` on z = 0 and their
    probabilities (k,), normalised."""
    transforms, probabilities = trimesh.poses.compute_stable_poses(external_mesh(name))
    return np.asarray(transforms), np.asarray(probabilities) / float(np.sum(probabilities))


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))


def _labelled(mesh: trimesh.Trimesh) -> LabelledMesh:
    return LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))


def _free_pose_sample(name: str, index: int, seed: int, settings: RenderSettings) -> ExternalSample:
    from dsq.render.views import render_mesh

    base = external_mesh(name)
    rng = rng_for(seed, "external", name, index)
    pose = _random_rotation(rng)
    pose[:3, :3] *= rng.uniform(*SIZE_RANGE) / float(base.extents.max())
    pose[:3, 3] = -pose[:3, :3] @ base.bounding_box.centroid
    mesh = base.copy().apply_transform(pose)
    views, _ = render_mesh(_labelled(mesh), f"external-{name}-{index}", settings)
    view = views[int(rng.integers(len(views)))]
    return ExternalSample(f"free_pose/{name}/s{index:02d}", name, "free_pose", view.view, pose, mesh,
                          view.points.astype(np.float64), view.camera_pose[:3, 3].copy(), view.camera_pose, settings.intrinsics,
                          view.pixels, view.depth)


def _tabletop_sample(name: str, index: int, seed: int, settings: RenderSettings) -> ExternalSample:
    from dsq.render.noise import noisy_depth
    from dsq.render.raycast import box_corners, build_scene, cast_views, face_normals, unproject

    base = external_mesh(name)
    rng = rng_for(seed, "tabletop", name, index)
    transforms, probabilities = _stable_poses(name)
    rest = transforms[int(rng.choice(len(transforms), p=probabilities))]
    scale = rng.uniform(*SIZE_RANGE) / float(base.extents.max())
    yaw = trimesh.transformations.rotation_matrix(rng.uniform(-np.pi, np.pi), [0.0, 0.0, 1.0])
    pose = yaw @ np.diag([scale, scale, scale, 1.0]) @ rest  # resting on z = 0, scaled about it
    mesh = base.copy().apply_transform(pose)
    shift = np.eye(4)  # the bounding box's centre to a random place of the placement area
    shift[:2, 3] = [rng.uniform(*PLACEMENT[0]), rng.uniform(*PLACEMENT[1])] - mesh.bounds.mean(axis=0)[:2]
    pose = shift @ pose
    mesh.apply_transform(shift)
    labelled = _labelled(mesh)
    camera_pose = look_at(*TABLETOP_CAMERA)
    intr = settings.intrinsics
    hits = cast_views(build_scene(labelled, nthreads=1), camera_pose[None], intr,
                      box_corners(*mesh.bounds), face_normals(labelled))[0]
    depth = noisy_depth(hits.depth, settings.noise_scale, rng)
    points = unproject(hits.pixels, depth, camera_pose, intr)
    return ExternalSample(f"tabletop/{name}/s{index:02d}", name, "tabletop", 0, pose, mesh, points,
                          camera_pose[:3, 3].copy(), camera_pose, intr, hits.pixels, depth, TABLE)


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
