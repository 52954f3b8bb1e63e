"""The view frame of the completion network: where its inputs and queries live.

A partial cloud seen from a viewpoint is expressed in a frame that depends on nothing but
the view, so that one network serves every object, pose and size:

- origin at the centroid μ of the visible points;
- z along the viewing direction (from the viewpoint towards μ);
- x, y across it: with a known table, y points down the table's normal as seen across the
  view (the image's "down"); without one, any fixed perpendicular pair (training turns the
  clouds about z at random, so the network does not rely on it);
- unit length the 95th percentile s of the points' distances to μ (the visible extent; a
  percentile, so that a stray point does not change the scale).

The table enters the network as a code (5,): its unit normal n' (3,) and offset d' in this
frame (n'·q + d' = 0 for the frame's points q on the plane), and a flag 1; without a table
the code is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsq.estimate.table import TablePlane

__all__ = ["ViewFrame", "view_frame"]

#: Percentile of the points' distances to their centroid that is the frame's unit length.
SCALE_PERCENTILE = 95.0


@dataclass(frozen=True)
class ViewFrame:
    """``rotation`` (3, 3): rows are the frame's axes in the cloud's frame; ``origin`` (3,) the
    centroid μ; ``scale`` s (m); ``table_code`` (5,) float32 (module docstring)."""

    rotation: np.ndarray
    origin: np.ndarray
    scale: float
    table_code: np.ndarray

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """Points (m, 3) of the cloud's frame → the view frame (m, 3)."""
        return (np.asarray(points, np.float64) - self.origin) @ self.rotation.T / self.scale

    def from_frame(self, points: np.ndarray) -> np.ndarray:
        """Points (m, 3) of the view frame → the cloud's frame (m, 3)."""
        return np.asarray(points, np.float64) * self.scale @ self.rotation + self.origin


def _axes(direction: np.ndarray, up: np.ndarray | None) -> np.ndarray:
    """Rows x, y, z of a right-handed frame with z along ``direction`` (3,) and, when ``up``
    (3,) is given and not parallel to z, y along −up's part across z."""
    z = direction / np.linalg.norm(direction)
    down = None if up is None else -(up - (up @ z) * z)
    if down is None or np.linalg.norm(down) < 1e-6:
        helper = np.eye(3)[int(np.argmin(np.abs(z)))]
        down = helper - (helper @ z) * z
    y = down / np.linalg.norm(down)
    return np.stack([np.cross(y, z), y, z])


def view_frame(points: np.ndarray, viewpoint: np.ndarray, table: TablePlane | None = None) -> ViewFrame:
    """The view frame of ``points`` (n, 3) seen from ``viewpoint`` (3,), same frame, with the
    support plane ``table`` where it is known (module docstring)."""
    points = np.asarray(points, np.float64)
    origin = points.mean(axis=0)
    direction = origin - np.asarray(viewpoint, np.float64)
    if not np.linalg.norm(direction) > 0.0:
        raise ValueError("view_frame: the viewpoint is at the points' centroid")
    up = None if table is None else np.asarray(table.normal, np.float64)
    rotation = _axes(direction, up)
    scale = max(float(np.percentile(np.linalg.norm(points - origin, axis=1), SCALE_PERCENTILE)), 1e-6)
    code = np.zeros(5, np.float32)
    if table is not None:
        normal = rotation @ table.normal
        code[:3] = normal
        code[3] = (float(table.normal @ origin) + float(table.offset)) / scale
        code[4] = 1.0
    return ViewFrame(rotation, origin, scale, code)
