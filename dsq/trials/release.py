"""Where to let go: the release pose over the bin, planned from what the robot knows.

The robot knows the grasp it executed, its own hand pose (forward kinematics) and the shape
it estimated before the grasp; it does not know where the object sits in the simulator. The
release assumes the object stayed in the hand where it was grasped: the estimated shape is
carried along with the hand, so its points at release are

    shape_now = grip_now · grasp⁻¹ · shape_at_perception.

The target puts the shape's bounding-box centre over the bin's centre and its lowest point
:data:`RELEASE_CLEARANCE` above the floor, or the fingertips :data:`RELEASE_CLEARANCE` above
the rim, whichever is higher (a tall object is not dropped from high up, and the hand never
meets the walls). A method without a shape estimate (``raw``, ``obb``, ``hull``) knows the
observed points and that the object rested on the table: its shape is the points and their
projection onto the table plane.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dsq.cloud.frames import apply_transform, invert_transform
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh

__all__ = ["FINGERTIP_BELOW_GRIP", "RELEASE_CLEARANCE", "known_shape", "release_grip_pose"]

#: How far (m) the fingertips reach below the grip point (the 17.5 mm pads put the tips 8.75 mm
#: below it; 10 mm keeps a margin).
FINGERTIP_BELOW_GRIP = 0.01
#: Clearance (m) of the released object above the bin's floor, or of the fingertips above its rim.
RELEASE_CLEARANCE = 0.03


def known_shape(dsqs: Sequence[DSQ], points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray,
                resolution: int = 12) -> np.ndarray:
    """(m, 3) points of the object's shape as the robot knows it (world frame, at perception):
    the vertices of the estimated DSQs' meshes when there is an estimate, else the observed
    ``points`` (n, 3) and their projection onto the table plane (``table_point`` (3,),
    unit ``table_normal`` (3,))."""
    if len(dsqs):
        return np.concatenate([np.asarray(dsq_mesh(d, resolution).vertices) for d in dsqs])
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(table_normal, dtype=np.float64)
    height = (pts - np.asarray(table_point, dtype=np.float64)) @ n
    return np.concatenate([pts, pts - height[:, None] * n])


def release_grip_pose(grip_now: np.ndarray, grasp_pose: np.ndarray, shape: np.ndarray, bin_center: Sequence[float],
                      floor_z: float, rim_z: float) -> np.ndarray:
    """The grip pose (4, 4) at which to open the hand over the bin.

    ``grip_now`` (4, 4): the hand's grip frame now (forward kinematics); ``grasp_pose``
    (4, 4): the grip frame at which the object was grasped; ``shape`` (m, 3): the known shape
    at perception (:func:`known_shape`); ``bin_center`` (2,) xy; ``floor_z``, ``rim_z``:
    heights of the bin's inner floor and of its rim. The orientation is kept; only the
    position changes.
    """
    carried = apply_transform(grip_now @ invert_transform(grasp_pose), np.asarray(shape, dtype=np.float64))
    centre = 0.5 * (carried.min(axis=0) + carried.max(axis=0))
    target = np.array(grip_now, dtype=np.float64)
    target[:2, 3] = np.asarray(bin_center, dtype=np.float64) - (centre[:2] - grip_now[:2, 3])
    hang = grip_now[2, 3] - carried[:, 2].min()  # how far the shape reaches below the grip point
    target[2, 3] = max(floor_z + RELEASE_CLEARANCE + hang, rim_z + RELEASE_CLEARANCE + FINGERTIP_BELOW_GRIP)
    return target
