"""The ceiling of a convex completion from one view: the true mesh's convex hull carved by the
space that the view sees to be empty.

A completion from one view can know only what the view shows: where the surface is, and that
the space in front of it (and around the silhouette) is empty. The true object's convex hull
with that free space removed is what a method would reach if it knew the object's convex
extent exactly and used the view's free space fully; the out-of-distribution tables report
each method's IoU as a fraction of it. It is a ceiling for convex guesses, not a bound on all
methods (a non-convex estimate can do better on a concave object).

Free space: a voxel centre x is seen empty when it projects, in front of the camera, into the
image and lies more than ``margin`` in front of the depth observed at its pixel, or at a pixel
that saw nothing (the ray passed the object). ``margin`` defaults to the visibility term's
(:data:`dsq.estimate.visibility.FREE_MARGIN`, three standard deviations of the depth noise),
so noise alone does not carve the true object.
"""

from __future__ import annotations

import numpy as np
import trimesh

from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import FREE_MARGIN
from dsq.metrics.iou import mesh_occupancy, voxel_grid, voxel_iou
from dsq.render.camera import Intrinsics

__all__ = ["ceiling_iou", "seen_empty"]


def seen_empty(points: np.ndarray, camera_pose: np.ndarray, intr: Intrinsics, pixels: np.ndarray,
               depth: np.ndarray, margin: float = FREE_MARGIN) -> np.ndarray:
    """(m,) bool: which of ``points`` (m, 3) the view saw to be empty (module docstring).

    ``camera_pose`` (4, 4) camera-to-world (OpenCV axes); ``pixels`` (n, 2) int (u, v) and
    ``depth`` (n,) camera-frame depths of the view's hits; every other pixel saw nothing.
    """
    image = np.full((intr.height, intr.width), np.inf)
    image[pixels[:, 1], pixels[:, 0]] = depth
    local = (np.asarray(points, np.float64) - camera_pose[:3, 3]) @ camera_pose[:3, :3]
    z = local[:, 2]
    front = z > 1e-9
    safe = np.where(front, z, 1.0)
    u = np.rint(intr.fx * local[:, 0] / safe + intr.cx).astype(np.int64)
    v = np.rint(intr.fy * local[:, 1] / safe + intr.cy).astype(np.int64)
    inside = front & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    observed = np.full(len(z), -np.inf)
    observed[inside] = image[v[inside], u[inside]]
    return inside & (z < observed - margin)


def ceiling_iou(mesh: trimesh.Trimesh, camera_pose: np.ndarray, intr: Intrinsics, pixels: np.ndarray,
                depth: np.ndarray, resolution: int = 64, table: TablePlane | None = None) -> float:
    """Voxel IoU with ``mesh`` of its convex hull carved by the view's free space
    (:func:`seen_empty`), on the :mod:`dsq.metrics.iou` grid over the mesh's bounds; on a known
    ``table`` the hull's part below it is cut off too."""
    lo, hi = mesh.bounds
    centres, _, _ = voxel_grid(lo, hi, resolution)
    truth = mesh_occupancy(mesh, centres)
    carved = mesh_occupancy(mesh.convex_hull, centres) & ~seen_empty(centres, camera_pose, intr, pixels, depth)
    if table is not None:
        carved &= table.height(centres) >= 0.0
    return voxel_iou(carved, truth)
