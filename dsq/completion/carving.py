"""What one view of a cloud says is empty, from the points and the viewpoint alone.

The same rule as the evaluation's ceiling (:func:`dsq.eval.ceiling.seen_empty`), without the
depth image, which a user's cut-out cloud does not come with: a query point is seen empty
when, seen from the viewpoint, it falls outside the cloud's silhouette (farther than
``tolerance`` from every observed point's direction: the ray passed the object), or when it
lies more than ``margin`` in front of the observed point in its direction. Directions are
compared as image-plane positions (x/z, y/z) of a camera looking at the centroid; the
tolerance is :data:`dsq.estimate.visibility.SILHOUETTE_TOLERANCE` times the points' median
spacing there, as in the refinement's silhouette term. Space around the cloud is assumed to
lie inside the camera's field of view.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dsq.estimate.visibility import FREE_MARGIN, SILHOUETTE_TOLERANCE

__all__ = ["FreeSpace"]


class FreeSpace:
    """The free space of one view: ``points`` (n, 3) seen from ``viewpoint`` (3,); camera
    axes ``rotation`` (3, 3) (rows; z towards the points)."""

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray, rotation: np.ndarray,
                 margin: float = FREE_MARGIN) -> None:
        self.viewpoint = np.asarray(viewpoint, np.float64)
        self.rotation = np.asarray(rotation, np.float64)
        self.margin = margin
        image, self.depth = self._project(np.asarray(points, np.float64))
        self.tree = cKDTree(image)
        spacing = float(np.median(self.tree.query(image, k=2)[0][:, 1])) if len(image) > 1 else 0.0
        self.tolerance = SILHOUETTE_TOLERANCE * spacing

    def _project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        local = (points - self.viewpoint) @ self.rotation.T
        depth = local[:, 2]
        return local[:, :2] / np.where(depth > 1e-9, depth, 1.0)[:, None], depth

    def seen_empty(self, queries: np.ndarray) -> np.ndarray:
        """(m,) bool: which of ``queries`` (m, 3) the view saw to be empty (module docstring);
        points behind the camera are not."""
        image, depth = self._project(np.asarray(queries, np.float64))
        distance, nearest = self.tree.query(image)
        ahead = depth > 1e-9
        outside = distance > self.tolerance
        in_front = depth < self.depth[nearest] - self.margin
        return ahead & (outside | in_front)
