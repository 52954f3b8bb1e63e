"""Off-screen depth rendering by ray casting (open3d ``RaycastingScene``, Embree; no display).

Only the pixels that can see the object are cast: the mesh's axis-aligned bounding box is
projected into each view and the rays of that pixel rectangle are built in numpy. The ray of
pixel (u, v) has camera-frame direction ((u − cx)/fx, (v − cy)/fy, 1), so the returned hit
distance ``t_hit`` *is* the camera-frame depth z of the hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics

# Pixels of slack around the projected box, so float rounding can never clip a silhouette.
_WINDOW_MARGIN = 1
# A box corner closer than this to the camera plane (m) makes projection meaningless; the
# whole image is cast instead (only when the camera is at or inside the object's box).
_MIN_CORNER_DEPTH = 1e-6


@dataclass
class ViewHits:
    """Exact first hits of one view (before noise), n = number of pixels that hit the mesh.

    ``pixels`` (n, 2) int32 (u, v) in row-major pixel order; ``depth`` (n,) float64 camera-frame
    z, metres; ``faces`` (n,) int64 index of the hit triangle; ``normals`` (n, 3) float64 unit
    normal of the hit triangle in the mesh frame (outward for consistently wound meshes).
    """

    pixels: np.ndarray
    depth: np.ndarray
    faces: np.ndarray
    normals: np.ndarray


def build_scene(mesh: LabelledMesh, nthreads: int = 0) -> o3d.t.geometry.RaycastingScene:
    """A ray-casting scene holding ``mesh`` (vertices (v, 3), faces (f, 3)) as geometry 0;
    ``nthreads`` bounds the threads Embree uses (0: all cores)."""
    scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(mesh.faces, dtype=np.uint32)),
    )
    return scene


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) float64 corners of the axis-aligned box with corners ``lo`` (3,) and ``hi`` (3,)."""
    sel = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)
    return np.where(sel, np.asarray(hi, np.float64), np.asarray(lo, np.float64))


def pixel_window(corners: np.ndarray, pose: np.ndarray, intr: Intrinsics) -> tuple[int, int, int, int]:
    """Pixel rectangle ``(u0, u1, v0, v1)`` (half-open) that contains the projection of the
    points ``corners`` (k, 3), mesh frame, seen from camera ``pose`` (4, 4) camera-to-mesh.

    The projection of a convex hull is the hull of its projected corners, so casting only
    this rectangle loses no hit. Empty (0, 0, 0, 0) when the box cannot be seen; the whole
    image when the box straddles the camera plane (camera at or inside the box).
    """
    rot, eye = pose[:3, :3], pose[:3, 3]
    cam = (np.asarray(corners, np.float64) - eye) @ rot  # rows: R^T (p - eye)
    if np.all(cam[:, 2] <= 0.0):  # entirely behind the camera
        return 0, 0, 0, 0
    if np.any(cam[:, 2] < _MIN_CORNER_DEPTH):  # straddles the camera plane: no finite bound
        return 0, intr.width, 0, intr.height
    uv = intr.project(cam)
    u0 = int(np.floor(uv[:, 0].min())) - _WINDOW_MARGIN
    u1 = int(np.floor(uv[:, 0].max())) + 1 + _WINDOW_MARGIN
    v0 = int(np.floor(uv[:, 1].min())) - _WINDOW_MARGIN
    v1 = int(np.floor(uv[:, 1].max())) + 1 + _WINDOW_MARGIN
    u0, u1 = max(u0, 0), min(u1, intr.width)
    v0, v1 = max(v0, 0), min(v1, intr.height)
    if u0 >= u1 or v0 >= v1:
        return 0, 0, 0, 0
    return u0, u1, v0, v1


def window_pixels(window: tuple[int, int, int, int]) -> np.ndarray:
    """(m, 2) int32 pixel coordinates (u, v) of a window, row-major (v outer, u inner)."""
    u0, u1, v0, v1 = window
    vv, uu = np.meshgrid(np.arange(v0, v1, dtype=np.int32), np.arange(u0, u1, dtype=np.int32), indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def pixel_directions(pixels: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(m, 3) float64 camera-frame ray directions ((u − cx)/fx, (v − cy)/fy, 1) of ``pixels``
    (m, 2); scaled so that the ray parameter equals the depth z."""
    px = np.asarray(pixels, dtype=np.float64)
    return np.stack(
        [(px[:, 0] - intr.cx) / intr.fx, (px[:, 1] - intr.cy) / intr.fy, np.ones(len(px))], axis=1
    )


def unproject(pixels: np.ndarray, depth: np.ndarray, pose: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(n, 3) float64 mesh-frame points at camera-frame depth ``depth`` (n,) on the rays of
    ``pixels`` (n, 2), for camera ``pose`` (4, 4) camera-to-mesh."""
    cam = pixel_directions(pixels, intr) * np.asarray(depth, np.float64)[:, None]
    return cam @ pose[:3, :3].T + pose[:3, 3]


def cast_views(
    scene: o3d.t.geometry.RaycastingScene,
    poses: np.ndarray,
    intr: Intrinsics,
    corners: np.ndarray,
    normals: np.ndarray,
    nthreads: int = 0,
    full_image: bool = False,
) -> list[ViewHits]:
    """First hits for every camera in ``poses`` (k, 4, 4), cast in one Embree call.

    ``corners`` (8, 3): the mesh's bounding-box corners, which bound the pixel windows;
    ``normals`` (f, 3): unit face normals of the mesh (looked up per hit, so degenerate
    triangles cannot produce NaN normals); ``full_image`` casts every pixel (the slow reference
    used by tests). Returns one :class:`ViewHits` per pose.
    """
    whole = (0, intr.width, 0, intr.height)
    pixel_sets = [window_pixels(whole if full_image else pixel_window(corners, p, intr)) for p in poses]
    sizes = [len(p) for p in pixel_sets]
    # all views' rays in one buffer and one Embree call: per-call overhead dominates small views
    rays = np.empty((sum(sizes), 6), dtype=np.float32)
    start = 0
    for pose, pix in zip(poses, pixel_sets):
        stop = start + len(pix)
        rays[start:stop, :3] = pose[:3, 3]
        rays[start:stop, 3:] = pixel_directions(pix, intr) @ pose[:3, :3].T
        start = stop
    if len(rays):
        ans = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=nthreads)
        t_hit = ans["t_hit"].numpy()
        prim = ans["primitive_ids"].numpy()
    else:
        t_hit, prim = np.empty(0, np.float32), np.empty(0, np.uint32)
    hit = np.isfinite(t_hit)
    out, start = [], 0
    for pix in pixel_sets:
        stop = start + len(pix)
        mask = hit[start:stop]
        faces = prim[start:stop][mask].astype(np.int64)
        depth = t_hit[start:stop][mask].astype(np.float64)
        out.append(ViewHits(pix[mask], depth, faces, normals[faces]))
        start = stop
    return out


def face_normals(mesh: LabelledMesh) -> np.ndarray:
    """(f, 3) float64 unit normals (v1 − v0) × (v2 − v0) of the mesh's faces; zero for
    degenerate triangles."""
    tri = mesh.vertices[mesh.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)
