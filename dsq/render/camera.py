"""Pinhole depth camera, the fixed set of view directions, and look-at camera poses.

Conventions (OpenCV): camera z points forward along the optical axis, x to the right in the
image, y down. Pixel (u, v) has its centre at integer coordinates, so with ``cx = (W - 1) / 2``
the principal point is the image centre. A camera pose is the 4×4 transform that maps camera
coordinates into the object's mesh frame (camera-to-mesh); its translation is the optical
centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Golden angle in radians: successive Fibonacci-sphere points turn by it about the z axis.
_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics: image size in pixels, focal lengths and principal point in pixels.

    The default profile models the Azure Kinect depth camera in NFOV unbinned mode
    (640 × 576 pixels; with fx = fy = 504 px about 65° × 59° field of view).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def as_array(self) -> np.ndarray:
        """(6,) float64: fx, fy, cx, cy, width, height (the order stored in the view files)."""
        return np.array([self.fx, self.fy, self.cx, self.cy, self.width, self.height], np.float64)

    def matrix(self) -> np.ndarray:
        """(3, 3) float64 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) float64 (u, v) of camera-frame points (n, 3) with z > 0."""
        p = np.asarray(points_cam, dtype=np.float64)
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )


def view_directions(n: int) -> np.ndarray:
    """(n, 3) float64 unit vectors from the object centre towards the n cameras.

    A Fibonacci (golden-spiral) set: point i has z = 1 − (2i + 1)/n and azimuth i · golden
    angle, which spreads the cameras almost uniformly over the whole sphere, deterministically
    and without depending on the mesh frame's orientation. No point is exactly at a pole
    (|z| <= 1 − 1/n), and :func:`look_at` switches its up vector near the poles anyway.
    """
    if n < 1:
        raise ValueError("need at least one view direction")
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = i * _GOLDEN_ANGLE
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) float64 camera-to-mesh pose of a camera at ``eye`` (3,) looking at ``target`` (3,).

    The camera's z axis points at the target and its image y axis (down) points away from
    ``up`` (default mesh +z), so images come out upright. When the viewing direction is within
    about 8° of ``up`` the cross product would degenerate, so mesh +y is used as up instead.
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    z = target - eye
    norm = np.linalg.norm(z)
    if norm <= 0.0:
        raise ValueError("camera eye and target coincide")
    z = z / norm
    if abs(float(np.dot(z, up / np.linalg.norm(up)))) > 0.99:
        up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # completes a right-handed frame; points "down" in the image
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def camera_poses(centre: np.ndarray, distance: float, n: int) -> np.ndarray:
    """(n, 4, 4) float64 camera-to-mesh poses: camera i at ``centre + distance · dir_i``,
    looking at ``centre`` (3,), with dir_i from :func:`view_directions`."""
    centre = np.asarray(centre, dtype=np.float64)
    dirs = view_directions(n)
    return np.stack([look_at(centre + distance * d, centre) for d in dirs])
