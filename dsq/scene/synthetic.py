"""Rendered tabletop frames with known answers: a table (a thin box) with objects on it, seen
by the project's ray caster (:mod:`dsq.render.raycast`) and depth-noise model
(:mod:`dsq.render.noise`), with each pixel's true owner; and the mask IoU of found objects
against those owners. The tests and ``benchmarks/scene.py`` build their frames here.

World frame: z up, the table's top face is the plane z = 0, objects stand on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh

from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics, look_at
from dsq.render.noise import noisy_depth
from dsq.render.raycast import box_corners, build_scene, cast_views, face_normals

__all__ = [
    "KINECT_NFOV",
    "NO_RETURN",
    "TABLE",
    "TabletopFrame",
    "household_objects",
    "mask_ious",
    "orbit_pose",
    "render_tabletop",
]

#: The Azure Kinect NFOV unbinned depth camera the render stage models (640 × 576 px).
KINECT_NFOV = Intrinsics(640, 576, 504.0, 504.0, 319.5, 287.5)
#: Label of a pixel that sees nothing.
NO_RETURN = -1
#: Label of a pixel that sees the table; object k (0-based) has label k + 1.
TABLE = 0


@dataclass(frozen=True)
class TabletopFrame:
    """One rendered frame: ``depth`` (H, W) float64 camera-frame z in metres (0: no return);
    ``labels`` (H, W) int64 the owner of each pixel (:data:`NO_RETURN`, :data:`TABLE`, or
    k + 1 for object k); ``camera_pose`` (4, 4) camera-to-world (OpenCV axes);
    ``intrinsics``; ``objects`` how many objects stand on the table."""

    depth: np.ndarray
    labels: np.ndarray
    camera_pose: np.ndarray
    intrinsics: Intrinsics
    objects: int

    def mask(self, index: int) -> np.ndarray:
        """(H, W) bool: the pixels of object ``index`` (0-based)."""
        return self.labels == index + 1


def orbit_pose(distance: float = 0.7, elevation: float = math.radians(40.0), azimuth: float = 0.0,
               target: Sequence[float] = (0.0, 0.0, 0.05)) -> np.ndarray:
    """(4, 4) camera-to-world pose of a camera ``distance`` m from ``target`` (3,), raised
    ``elevation`` rad above the table and turned ``azimuth`` rad about world z, looking at
    the target, image upright."""
    direction = np.array([-math.cos(elevation) * math.cos(azimuth), -math.cos(elevation) * math.sin(azimuth),
                          math.sin(elevation)])
    target = np.asarray(target, dtype=np.float64)
    return look_at(target + distance * direction, target)


def _labelled(meshes: Sequence[trimesh.Trimesh]) -> LabelledMesh:
    """One triangle soup of ``meshes``, each face labelled with its mesh's index."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
    faces = np.concatenate([np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(meshes, offsets)])
    parts = np.concatenate([np.full(len(m.faces), i, dtype=np.int64) for i, m in enumerate(meshes)])
    return LabelledMesh(vertices, faces, parts)


def render_tabletop(
    objects: Sequence[trimesh.Trimesh],
    camera_pose: np.ndarray,
    intrinsics: Intrinsics = KINECT_NFOV,
    rng: np.random.Generator | None = None,
    noise_scale: float = 1.0,
    table_size: tuple[float, float] = (1.2, 0.9),
    table: bool = True,
) -> TabletopFrame:
    """Ray-cast the depth frame of ``objects`` (world-frame meshes) standing on a
    ``table_size`` m table (a 4 cm box whose top is z = 0; left out when not ``table``),
    seen from ``camera_pose`` (4, 4) camera-to-world, every pixel cast. ``rng`` draws the
    axial noise (one standard normal per hit pixel, row-major); none when ``noise_scale``
    is 0."""
    meshes = list(objects)
    if table:
        slab = trimesh.creation.box(extents=(*table_size, 0.04))
        slab.apply_translation((0.0, 0.0, -0.02))
        meshes = [slab, *meshes]
    mesh = _labelled(meshes)
    if not table:
        mesh.face_part += 1
    pose = np.asarray(camera_pose, dtype=np.float64)
    corners = box_corners(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0))
    (hits,) = cast_views(build_scene(mesh, nthreads=1), pose[None], intrinsics, corners, face_normals(mesh),
                         full_image=True)
    if noise_scale > 0.0 and rng is None:
        raise ValueError("render_tabletop needs an rng when noise_scale > 0")
    depth = np.zeros((intrinsics.height, intrinsics.width))
    labels = np.full(depth.shape, NO_RETURN, dtype=np.int64)
    u, v = hits.pixels[:, 0], hits.pixels[:, 1]
    depth[v, u] = noisy_depth(hits.depth, noise_scale, rng)
    labels[v, u] = mesh.face_part[hits.faces]
    return TabletopFrame(depth, labels, pose, intrinsics, len(objects))


#: Household sizes (m) of the primitives :func:`household_objects` draws: box sides and
#: heights, cylinder radii and heights, sphere radii (a mug to a cereal box's width).
BOX_SIDE, BOX_HEIGHT = (0.04, 0.09), (0.05, 0.18)
CYLINDER_RADIUS, CYLINDER_HEIGHT = (0.025, 0.045), (0.06, 0.18)
SPHERE_RADIUS = (0.03, 0.05)


def _primitive(kind: int, rng: np.random.Generator) -> trimesh.Trimesh:
    """A box, upright cylinder or sphere of household size, standing on z = 0, centred on z."""
    if kind == 0:
        mesh = trimesh.creation.box(extents=(*rng.uniform(*BOX_SIDE, 2), rng.uniform(*BOX_HEIGHT)))
    elif kind == 1:
        mesh = trimesh.creation.cylinder(radius=rng.uniform(*CYLINDER_RADIUS), height=rng.uniform(*CYLINDER_HEIGHT),
                                         sections=48)
    else:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(*SPHERE_RADIUS))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * math.pi), (0, 0, 1)))
    mesh.apply_translation((0.0, 0.0, -mesh.bounds[0, 2]))
    return mesh


def household_objects(count: int, rng: np.random.Generator, radius: float = 0.2, gap: float = 0.03,
                      tries: int = 200) -> list[trimesh.Trimesh]:
    """``count`` seeded primitives (boxes, upright cylinders, spheres at household sizes)
    standing on z = 0 within ``radius`` m of the origin, their footprints' circumscribed
    circles at least ``gap`` m apart (rejection sampling, ``tries`` draws per object)."""
    placed: list[trimesh.Trimesh] = []
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for _ in range(count):  # a handful of objects; each draw is vectorised over the placed ones
        mesh = _primitive(int(rng.integers(3)), rng)
        reach = float(np.linalg.norm(mesh.vertices[:, :2], axis=1).max())
        for _ in range(tries):
            centre = rng.uniform(-radius, radius, 2)
            if np.linalg.norm(centre) > radius:
                continue
            if not centres or np.all(np.linalg.norm(np.array(centres) - centre, axis=1)
                                     >= np.array(radii) + reach + gap):
                break
        else:
            raise ValueError(f"cannot place {count} objects {gap} m apart within {radius} m")
        mesh.apply_translation((*centre, 0.0))
        placed.append(mesh)
        centres.append(centre)
        radii.append(reach)
    return placed


def mask_ious(found: np.ndarray, labels: np.ndarray, objects: int) -> np.ndarray:
    """(objects,) for each true object (label k + 1 of ``labels`` (H, W)) the best IoU of its
    pixels with a found mask: ``found`` (m, H, W) bool, or (H, W) int64 with the found index
    of each pixel (−1: none). 0 for an object no mask overlaps."""
    found = np.asarray(found)
    if found.dtype == bool:
        index = np.where(found.any(axis=0), found.argmax(axis=0), -1) if len(found) else \
            np.full(labels.shape, -1)
        masks = len(found)
    else:
        index, masks = found, int(found.max(initial=-1)) + 1
    truth = np.where(labels >= 1, labels - 1, -1)
    joint = np.bincount((index.ravel() + 1) * (objects + 1) + truth.ravel() + 1,
                        minlength=(masks + 1) * (objects + 1)).reshape(masks + 1, objects + 1)
    inter = joint[1:, 1:]  # (masks, objects)
    union = joint[1:, :].sum(axis=1)[:, None] + joint[:, 1:].sum(axis=0)[None, :] - inter
    iou = np.divide(inter, union, out=np.zeros(inter.shape), where=union > 0)
    return iou.max(axis=0, initial=0.0)
