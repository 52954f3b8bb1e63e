"""Voxel IoU, the project's shape metric: the IoU of an estimated union of DSQs and the
ground-truth shape (the thesis's Tables 4.1 and 4.2).

Definition
----------
IoU(A, B) = |A ∩ B| / |A ∪ B|, counted on one regular grid of cubic voxels, occupancy
sampled at voxel centres:

* **Bounds.** The union of the two shapes' axis-aligned bounds: a mesh's vertex box, and for
  a DSQ the vertex box of a coarse :func:`~dsq.shape.surface.dsq_mesh`, padded by
  :data:`BOUNDS_PAD` of its diagonal (:func:`dsq_bounds`; a test checks it contains densely
  sampled surface points).
* **Voxels.** Edge ``h = L / resolution`` with L the longest side of that box (default
  resolution 64); ``ceil(extent / h) + 2`` voxels along each axis, centred on the box, so the
  longest side has ``resolution + 2`` voxels and one empty layer pads every side
  (:func:`voxel_grid`).
* **Occupancy.** A DSQ union analytically (:func:`dsq.shape.implicit.inside`, log F <= 0, a
  point counted once however many parts hold it); a triangle mesh, which must be watertight,
  by ray parity in open3d's ``RaycastingScene.compute_occupancy`` (:data:`MESH_RAYS` rays;
  a test checks it against an axis-aligned box on a grid aligned with its edges).
* Both shapes empty on the grid (possible only for shapes thinner than a voxel) gives 0.

Sampling at centres makes the error a surface effect that shrinks with the voxel edge: at 64
the IoU of concentric spheres is within 0.01 of (r1/r2)³, and a DSQ against its own
triangle mesh scores >= 0.97 (tests; in practice >= 0.995).

Batched fast path
-----------------
:func:`iou_dsq_pairs_torch` scores B single-DSQ pairs at once (validation of the fitting
network each epoch). Each pair gets its own grid of ``resolution³`` voxel centres,
``resolution`` along each axis of the union of two *analytic* conservative boxes
(:func:`conservative_bounds`: a box in the bending frame from a, k, b, alpha, posed, then
axis-aligned), so all pairs share one point count and the voxels are boxes rather than
cubes. At 32 it agrees with :func:`iou_dsqs` at 64 to within 0.03 (tests).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence, Union

import numpy as np
import open3d as o3d
import trimesh

from dsq.shape.deformation import deform
from dsq.shape.implicit import from_canonical, inside, log_implicit_posed
from dsq.shape.ops import ops_for, param
from dsq.shape.primitive import DSQ
from dsq.shape.surface import latitudes, longitudes, surface_point

#: Rays per point of the mesh occupancy vote (odd). open3d casts them along (1, 1, 1) with
#: 1e-3 jitter; on the 480 synthesised meshes at resolution 64 (37 M voxel centres) one ray
#: and a 3-ray vote disagreed at 6 points, for 2.7x the time, so one ray is the default.
MESH_RAYS = 1
#: Mesh resolution used for DSQ bounds.
BOUNDS_RESOLUTION = 8
#: Padding of a DSQ's coarse-mesh vertex box, as a fraction of its diagonal (each side).
BOUNDS_PAD = 0.02

MeshLike = Union[trimesh.Trimesh, tuple[np.ndarray, np.ndarray], str, Path, Any]


# --------------------------------------------------------------------------- grid


def voxel_grid(
    lo: np.ndarray, hi: np.ndarray, resolution: int = 64
) -> tuple[np.ndarray, np.ndarray, float]:
    """The module's voxel grid over the box ``lo`` (3,) – ``hi`` (3,).

    Returns ``centres`` (m, 3) float64 in C order of ``shape`` (i, j, k), ``shape`` (3,) int
    voxel counts (``ceil(extent / h) + 2``) and the voxel edge ``h = max(hi − lo) /
    resolution``.
    """
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    hi = np.asarray(hi, dtype=np.float64).reshape(3)
    if resolution < 1:
        raise ValueError(f"resolution must be >= 1, got {resolution}")
    extent = hi - lo
    longest = float(extent.max())
    if not np.all(np.isfinite(extent)) or longest <= 0.0 or np.any(extent < 0):
        raise ValueError(f"voxel_grid needs a non-empty finite box, got lo={lo}, hi={hi}")
    size = longest / resolution
    shape = np.ceil(extent / size - 1e-9).astype(np.int64).clip(min=1) + 2
    origin = 0.5 * (lo + hi) - 0.5 * shape * size
    axes = [origin[i] + (np.arange(shape[i]) + 0.5) * size for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, shape, size


def voxel_iou(occ_a: np.ndarray, occ_b: np.ndarray) -> float:
    """IoU of two occupancies (m,) bool on the same grid; 0 when both are empty."""
    union = int(np.count_nonzero(occ_a | occ_b))
    if union == 0:
        return 0.0
    return int(np.count_nonzero(occ_a & occ_b)) / union


# --------------------------------------------------------------------------- meshes


def _mesh_arrays(mesh: MeshLike) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (v, 3) float64, faces (f, 3) int64) of a Trimesh, a (vertices, faces) pair,
    a mesh file path, or anything with ``vertices`` and ``faces`` (e.g. ``LabelledMesh``)."""
    if isinstance(mesh, (str, Path)):
        mesh = trimesh.load(str(mesh), process=False, force="mesh")
    if isinstance(mesh, tuple):
        vertices, faces = mesh
    else:
        vertices, faces = mesh.vertices, mesh.faces
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise ValueError("mesh has no faces")
    return vertices, faces


def mesh_bounds(mesh: MeshLike) -> tuple[np.ndarray, np.ndarray]:
    """Vertex box of a mesh: ``lo`` (3,), ``hi`` (3,)."""
    vertices, _ = _mesh_arrays(mesh)
    return vertices.min(axis=0), vertices.max(axis=0)


def mesh_occupancy(mesh: MeshLike, points: np.ndarray, nsamples: int = MESH_RAYS) -> np.ndarray:
    """Inside test of a watertight triangle mesh: ``points`` (m, 3) → (m,) bool.

    Ray parity (open3d ``RaycastingScene.compute_occupancy``), majority of ``nsamples``
    (odd) rays; points are cast in float32.
    """
    vertices, faces = _mesh_arrays(mesh)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    query = o3d.core.Tensor(np.ascontiguousarray(np.asarray(points).reshape(-1, 3), dtype=np.float32))
    occ = scene.compute_occupancy(query, nsamples=nsamples).numpy()
    return occ.reshape(-1) > 0.5


# --------------------------------------------------------------------------- DSQs


def _single_bounds(dsq: DSQ) -> tuple[np.ndarray, np.ndarray]:
    """Padded vertex box of the coarse mesh of one DSQ (the vertices of
    :func:`~dsq.shape.surface.dsq_mesh` at :data:`BOUNDS_RESOLUTION`, without building it)."""
    eta = latitudes(dsq.params[3], BOUNDS_RESOLUTION)
    omega = longitudes(dsq.params[4], BOUNDS_RESOLUTION)
    ee, oo = np.meshgrid(eta, omega, indexing="ij")
    u = surface_point(ee.ravel(), oo.ravel(), dsq.params)
    v = from_canonical(deform(u, dsq.params), dsq.pose)
    lo, hi = v.min(axis=0), v.max(axis=0)
    pad = BOUNDS_PAD * float(np.linalg.norm(hi - lo)) + 1e-6
    return lo - pad, hi + pad


def dsq_bounds(dsqs: Sequence[DSQ]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box ``lo`` (3,), ``hi`` (3,) containing a union of posed DSQs: the vertex
    box of each coarse mesh padded by :data:`BOUNDS_PAD` of its diagonal."""
    if len(dsqs) == 0:
        raise ValueError("dsq_bounds needs at least one DSQ")
    boxes = [_single_bounds(d) for d in dsqs]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def dsq_occupancy(
    dsqs: Sequence[DSQ],
    points: np.ndarray,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """Occupancy of a union of DSQs at ``points`` (m, 3) → (m,) bool; the same as
    :func:`dsq.shape.implicit.inside_union`, but each DSQ is evaluated only on the points
    inside its own bounds box (``boxes``: one (lo, hi) per DSQ; computed if omitted)."""
    points = np.asarray(points, dtype=np.float64)
    occupied = np.zeros(len(points), dtype=bool)
    for i, dsq in enumerate(dsqs):
        lo, hi = _single_bounds(dsq) if boxes is None else boxes[i]
        idx = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1) & ~occupied)
        if idx.size:
            occupied[idx] = inside(dsq, points[idx])
    return occupied


def _union_box(boxes: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


# --------------------------------------------------------------------------- IoU


def iou_dsqs_mesh(dsqs: Sequence[DSQ], mesh: MeshLike, resolution: int = 64) -> float:
    """Voxel IoU of a union of posed DSQs and a watertight mesh (same frame); 0 for an empty
    list. ``mesh``: Trimesh, (vertices (v, 3), faces (f, 3)), path, or ``LabelledMesh``."""
    vertices, faces = _mesh_arrays(mesh)
    boxes = [_single_bounds(d) for d in dsqs]
    lo, hi = _union_box(boxes + [(vertices.min(axis=0), vertices.max(axis=0))])
    centres, _, _ = voxel_grid(lo, hi, resolution)
    occ_mesh = mesh_occupancy((vertices, faces), centres)
    occ_dsq = dsq_occupancy(dsqs, centres, boxes)
    return voxel_iou(occ_dsq, occ_mesh)


def iou_meshes(a: MeshLike, b: MeshLike, resolution: int = 64) -> float:
    """Voxel IoU of two watertight meshes (same frame) on the module's grid over both bounds."""
    lo, hi = _union_box([mesh_bounds(a), mesh_bounds(b)])
    centres, _, _ = voxel_grid(lo, hi, resolution)
    return voxel_iou(mesh_occupancy(a, centres), mesh_occupancy(b, centres))


def iou_dsqs(a: Sequence[DSQ], b: Sequence[DSQ], resolution: int = 64) -> float:
    """Voxel IoU of two unions of posed DSQs (same frame); 0 if one is empty."""
    if len(a) == 0 and len(b) == 0:
        raise ValueError("iou_dsqs needs at least one DSQ")
    if len(a) == 0 or len(b) == 0:
        return 0.0
    boxes_a = [_single_bounds(d) for d in a]
    boxes_b = [_single_bounds(d) for d in b]
    centres, _, _ = voxel_grid(*_union_box(boxes_a + boxes_b), resolution)
    return voxel_iou(dsq_occupancy(a, centres, boxes_a), dsq_occupancy(b, centres, boxes_b))


# --------------------------------------------------------------------------- batched torch


def bending_frame_box(params: Any) -> tuple[Any, Any, Any]:
    """A conservative box around the deformed DSQ from its parameters alone (numpy or torch):
    ``angle`` (*batch,) of the box frame about canonical z, ``centre`` (*batch, 3) and
    ``half`` (*batch, 3) in that frame.

    The frame is the bending frame, canonical axes turned by alpha about z (by 0 when b = 0,
    where the box is then exactly (a1(1+|k|), a2(1+|k|), a3)). The tapered cross-section is
    within |x| <= a1 f, |y| <= a2 f, f = 1 + |k|, so in the bending frame within |x'| <= hx =
    f(a1|cos α| + a2|sin α|), |y'| <= hy = f(a1|sin α| + a2|cos α|). Bending maps (x', z) to
    X' = (1 − cos bz)/b + x' cos bz and Z = sin(bz)(1/b − x'), so X' lies in [−hx, sag + hx]
    with sag = (1 − cos b·a3)/b (2/b past half a turn), Y' = y', and |Z| <= a3 sinc(b·a3) +
    hx sin(b·a3) (1/b + hx past a quarter turn).
    """
    xp = ops_for(params)
    a1, a2, a3 = param(params, 0), param(params, 1), param(params, 2)
    k, b = xp.abs(param(params, 5)), param(params, 6)
    bent = b > 0.0
    angle = xp.where(bent, param(params, 7), 0.0 * b)
    grow = 1.0 + k
    ca, sa = xp.abs(xp.cos(angle)), xp.abs(xp.sin(angle))
    hx = grow * (a1 * ca + a2 * sa)
    hy = grow * (a1 * sa + a2 * ca)
    gamma = b * a3
    b_safe = xp.where(b > 1e-9, b, 1.0 + 0.0 * b)
    # (1 − cos γ)/b = a3 sin(γ/2) sinc(γ/2) and sin(γ)/b = a3 sinc(γ): smooth through b = 0.
    sag = xp.where(gamma <= math.pi, a3 * xp.sin(gamma / 2) * xp.sinc(gamma / 2), 2.0 / b_safe)
    quarter = gamma <= math.pi / 2
    hz = xp.where(quarter, a3 * xp.sinc(gamma), 1.0 / b_safe) + hx * xp.where(
        quarter, xp.sin(gamma), 1.0 + 0.0 * gamma
    )
    zero = 0.0 * a1
    centre = xp.stack([0.5 * sag, zero, zero])[..., 0, :]
    half = xp.stack([hx + 0.5 * sag, hy, hz])[..., 0, :]
    return angle[..., 0], centre, half


def conservative_bounds(params: Any, pose: Any) -> tuple[Any, Any]:
    """Reporting-frame axis-aligned box ``lo``, ``hi`` (*batch, 3) containing each posed DSQ,
    from :func:`bending_frame_box` (numpy or torch; ``params`` (*batch, 8), ``pose``
    (*batch, 4, 4))."""
    xp = ops_for(params)
    angle, centre, half = bending_frame_box(params)
    c, s = xp.cos(angle), xp.sin(angle)
    zero, one = 0.0 * c, 1.0 + 0.0 * c
    rz = xp.stack([xp.stack([c, -s, zero]), xp.stack([s, c, zero]), xp.stack([zero, zero, one])], axis=-2)
    rot = pose[..., :3, :3] @ rz
    mid = (rot @ centre[..., None])[..., 0] + pose[..., :3, 3]
    reach = (xp.abs(rot) @ half[..., None])[..., 0]
    return mid - reach, mid + reach


def iou_dsq_pairs_torch(
    params_a: Any,
    pose_a: Any,
    params_b: Any,
    pose_b: Any,
    resolution: int = 32,
    chunk: int = 16,
) -> Any:
    """Voxel IoU of B pairs of single DSQs at once: ``params_*`` (B, 8), ``pose_*`` (B, 4, 4)
    torch tensors → (B,) tensor (dtype and device of ``params_a``; no gradient).

    Each pair's grid has ``resolution`` voxels along each axis of the union of the two
    :func:`conservative_bounds` boxes (box-shaped voxels, centres sampled); ``chunk`` pairs
    are evaluated at a time to bound memory (about 0.5 kB per voxel centre and pair).
    """
    import torch

    dtype, device = params_a.dtype, params_a.device
    pose_a, params_b, pose_b = (t.to(dtype=dtype, device=device) for t in (pose_a, params_b, pose_b))
    axis = (torch.arange(resolution, dtype=dtype, device=device) + 0.5) / resolution
    unit = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)
    out = torch.empty(params_a.shape[0], dtype=dtype, device=device)
    with torch.no_grad():
        for s in range(0, params_a.shape[0], chunk):
            sl = slice(s, s + chunk)
            lo_a, hi_a = conservative_bounds(params_a[sl], pose_a[sl])
            lo_b, hi_b = conservative_bounds(params_b[sl], pose_b[sl])
            lo, hi = torch.minimum(lo_a, lo_b), torch.maximum(hi_a, hi_b)
            points = lo[:, None, :] + unit[None] * (hi - lo)[:, None, :]
            occ_a = log_implicit_posed(points, params_a[sl], pose_a[sl]) <= 0.0
            occ_b = log_implicit_posed(points, params_b[sl], pose_b[sl]) <= 0.0
            inter = (occ_a & occ_b).sum(dim=-1).to(dtype)
            union = (occ_a | occ_b).sum(dim=-1).to(dtype)
            out[sl] = torch.where(union > 0, inter / union.clamp_min(1.0), torch.zeros_like(union))
    return out
