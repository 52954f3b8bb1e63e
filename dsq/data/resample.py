"""Fixed-size resampling of point clouds (thesis §4.4).

Down-sampling is voxel based, so that the kept points cover the cloud evenly instead of
following the camera's pixel density: the voxel size is shrunk until at least ``count``
voxels are occupied, one random point is kept per voxel, and ``count`` of those are drawn.
Up-sampling keeps every point and adds random copies jittered by small Gaussian noise.

Everything is computed in float64 and returned in float64: a float32 cast of absolute
coordinates would quantise a cloud 3 km from the origin to 0.24 mm (float32 spacing there),
before any caller had centred it.
"""

from __future__ import annotations

import numpy as np

_MAX_ITERATIONS = 12


def _occupied_representatives(points: np.ndarray, voxel: float, order: np.ndarray) -> np.ndarray:
    """Indices (into ``points``) of one point per occupied voxel; the point kept in each voxel
    is the first one in the random ``order``."""
    cells = np.floor((points[order] - points.min(axis=0)) / voxel).astype(np.int64)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, first = np.unique(keys, return_index=True)
    return order[first]


def voxel_downsample(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices (count,) of an evenly spread subset of ``points`` (n, 3), n > count."""
    # Voxel cells are taken relative to the cloud's minimum, in float64: exact however far the
    # cloud is from the origin.
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    order = rng.permutation(n)
    extent = np.ptp(points, axis=0)
    # A partial view is a surface patch: occupied voxels ≈ area / voxel². Start from the two
    # largest extents as the patch size and correct with the same scaling law.
    area = np.prod(np.sort(extent)[1:]) + 1e-12
    voxel = np.sqrt(area / count)
    for _ in range(_MAX_ITERATIONS):
        kept = _occupied_representatives(points, voxel, order)
        if len(kept) >= count:
            return np.sort(rng.choice(kept, size=count, replace=False))
        voxel *= 0.9 * np.sqrt(len(kept) / count)
    # Voxels this small hold about one point each: a uniform subset is then equivalent.
    return np.sort(order[:count])


def resample(
    points: np.ndarray, count: int, rng: np.random.Generator, noise: float
) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``points`` (n, 3) to exactly ``count`` points.

    Returns the new points (count, 3) float64, in the frame of ``points`` (kept points are the
    input's values exactly), and ``source`` (count,) int64, the index of the original point
    each came from (so per-point labels follow with ``labels[source]``). Added copies are
    jittered by N(0, noise²) per coordinate (metres).
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        raise ValueError("cannot resample an empty point cloud")
    if n > count:
        source = voxel_downsample(points, count, rng)
        return points[source], source
    extra = rng.integers(0, n, size=count - n)
    source = np.concatenate([np.arange(n), extra])
    out = points[source]
    out[n:] += rng.normal(scale=noise, size=(count - n, 3))
    return out, source
