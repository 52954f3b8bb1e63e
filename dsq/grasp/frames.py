"""The gripper frame of DESIGN.md §6, built from a contact pair.

Origin midway between the fingertips (the contacts' midpoint), y along the closing direction,
z the approach direction (into the object), x = y × z. For one closing direction every z
perpendicular to it is a valid approach; :func:`gripper_poses` spins z about y in equal steps.
"""

from __future__ import annotations

import numpy as np


def perpendicular(axes: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit vector in ``axes`` (k, 3) → (k, 3).

    Projects whichever of the world x and z axes is less parallel to the axis, so the result
    is continuous in the axis except where that choice flips.
    """
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    use_x = np.abs(axes[:, 2]) >= np.abs(axes[:, 0])
    ref = np.where(use_x[:, None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    out = ref - np.einsum("ki,ki->k", ref, axes)[:, None] * axes
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def gripper_poses(centres: np.ndarray, closing: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Gripper poses (k, r, 4, 4) for k contact pairs and r spin angles about the closing axis.

    ``centres`` (k, 3) fingertip midpoints, ``closing`` (k, 3) unit closing directions (the
    pose's y), ``angles`` (r,) radians: z = cos θ z0 + sin θ (y × z0) with z0 = a fixed unit
    vector perpendicular to y, and x = y × z. Rotations are proper (det = +1).
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(closing, dtype=np.float64).reshape(-1, 3)
    angles = np.asarray(angles, dtype=np.float64).reshape(-1)
    z0 = perpendicular(y)
    x0 = np.cross(y, z0)
    c, s = np.cos(angles)[None, :, None], np.sin(angles)[None, :, None]
    z = c * z0[:, None, :] + s * x0[:, None, :]  # (k, r, 3)
    yy = np.broadcast_to(y[:, None, :], z.shape)
    x = np.cross(yy, z)
    poses = np.zeros((len(y), len(angles), 4, 4))
    poses[..., :3, 0], poses[..., :3, 1], poses[..., :3, 2] = x, yy, z
    poses[..., :3, 3] = centres[:, None, :]
    poses[..., 3, 3] = 1.0
    return poses


def approach_axes(poses: np.ndarray) -> np.ndarray:
    """Approach directions (the pose z axes) of gripper poses (g, 4, 4) → (g, 3)."""
    return np.asarray(poses)[..., :3, 2]
