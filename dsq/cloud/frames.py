"""The canonical (PCA) frame of a partial point cloud (thesis §3.1).

Centre at the centroid; axes from the covariance: the largest-variance direction becomes z,
the smallest becomes y, and x = y × z keeps the frame right-handed. Eigenvectors have no
intrinsic sign, so the sign of z and of y (the cloud's thickness direction, roughly the view
direction for a partial cloud) is flipped so that the cloud's third moment along that axis is
non-negative: the heavier tail points to +axis. This makes the frame a function of the cloud's
shape alone — rotating the input leaves the canonical points unchanged.
"""

from __future__ import annotations

import numpy as np

#: Third moments smaller than this (relative to σ³) count as zero; the sign then falls back
#: to making the eigenvector's largest component positive, which is still deterministic.
_SKEW_TOL = 1e-6


def _oriented(axis: np.ndarray, coords: np.ndarray) -> np.ndarray:
    m3 = np.mean(coords**3)
    scale = np.mean(coords**2) ** 1.5 + 1e-30
    if abs(m3) / scale > _SKEW_TOL:
        return axis * np.sign(m3)
    return axis * np.sign(axis[np.argmax(np.abs(axis))])


def canonical_frame(points: np.ndarray) -> np.ndarray:
    """The transform ``canonical_from_input`` (4, 4) for ``points`` (n, 3), n >= 3."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise ValueError(f"canonical_frame needs an (n >= 3, 3) cloud, got shape {points.shape}")
    centre = points.mean(axis=0)
    centred = points - centre
    _, vectors = np.linalg.eigh(centred.T @ centred / len(points))  # ascending eigenvalues
    z = _oriented(vectors[:, 2], centred @ vectors[:, 2])
    y = _oriented(vectors[:, 0], centred @ vectors[:, 0])
    x = np.cross(y, z)
    rotation = np.stack([x, y, z])  # rows: canonical axes in input coordinates
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -rotation @ centre
    return transform


def apply_transform(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to ``points`` (n, 3) → (n, 3)."""
    return points @ transform[:3, :3].T + transform[:3, 3]


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    inverse = np.eye(4)
    inverse[:3, :3] = transform[:3, :3].T
    inverse[:3, 3] = -transform[:3, :3].T @ transform[:3, 3]
    return inverse
