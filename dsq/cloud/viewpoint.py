"""The viewpoint of a single-view cloud: where the sensor was, checked against the cloud.

numpy and scipy only, so the command line can refuse a bad ``--viewpoint`` before torch is imported.
"""

from __future__ import annotations

import numpy as np

from dsq.errors import DsqError

__all__ = ["MAX_VIEW_DISTANCE", "ViewpointError", "check_viewpoint"]


class ViewpointError(DsqError):
    """A viewpoint that cannot have seen the cloud (malformed, or inside it); one line."""


#: The farthest a sensor may be from the cloud's centre (m); a longer distance is a typo or
#: another unit.
MAX_VIEW_DISTANCE = 100.0
#: The convex hull of the points is grown by this fraction of the cloud's extent (and at
#: least :data:`MIN_HULL_MARGIN`) before the viewpoint is tested against it.
HULL_MARGIN = 0.05
MIN_HULL_MARGIN = 0.005
#: A real view sees its points at incidence angles below about 80°: a viewpoint from which
#: the median point is seen more edge-on than this cannot have taken the scan.
MAX_MEDIAN_INCIDENCE_DEG = 80.0
#: Points the median incidence is taken over. On 60 rendered test views (medians 27–72°) 500
#: read 0.9° RMS and at most 3.0° off the figure over 2000, and cost 2.6 ms instead of 8.5.
INCIDENCE_SAMPLES = 500


def check_viewpoint(points: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """``viewpoint`` (3,) as float64 if it can have seen ``points`` (n, 3); :class:`ViewpointError` otherwise.

    Refused: not three finite numbers; farther than :data:`MAX_VIEW_DISTANCE` from the cloud's
    centre; inside the points' convex hull grown by :data:`HULL_MARGIN` of the cloud's extent
    (at least :data:`MIN_HULL_MARGIN`); within 1 cm of a point; with a point beside or
    behind it (at a right angle or more from the cloud's centre); or seeing the median point
    more edge-on than :data:`MAX_MEDIAN_INCIDENCE_DEG` (the points face away from it).
    """
    viewpoint = np.asarray(viewpoint, dtype=np.float64)
    if viewpoint.shape != (3,) or not np.all(np.isfinite(viewpoint)):
        raise ViewpointError(f"viewpoint must be three finite numbers x,y,z, got {viewpoint.tolist()!r}")
    centre = points.mean(axis=0)
    offset = viewpoint - centre
    # The largest coordinate first: the norm of 1e300 would overflow.
    distance = float(np.linalg.norm(offset)) if np.abs(offset).max() <= MAX_VIEW_DISTANCE else np.inf
    if distance > MAX_VIEW_DISTANCE:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} is more than {MAX_VIEW_DISTANCE:g} m from the cloud; "
                             "a sensor that close is expected (coordinates in metres, in the cloud's frame)")
    extent = float(np.ptp(points, axis=0).max())
    margin = max(HULL_MARGIN * extent, MIN_HULL_MARGIN)
    if _hull_distance(points, viewpoint) <= margin:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} is inside the cloud (within {1000 * margin:.0f} mm of "
                             "the convex hull of its points); give the sensor's position in the cloud's frame")
    rays = points - viewpoint
    nearest = float(np.sqrt((rays * rays).sum(-1).min()))
    if nearest < 0.01:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} is {1000 * nearest:.1f} mm from a point of the cloud; "
                             "a sensor sees from further away")
    axis = (centre - viewpoint) / distance
    if float((rays @ axis).min()) <= 0.0:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)}: some points lie beside or behind it; "
                             "give the sensor's position in the cloud's frame")
    incidence = _median_incidence_deg(points, rays)
    if incidence > MAX_MEDIAN_INCIDENCE_DEG:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} sees the cloud's surface edge-on (median incidence "
                             f"{incidence:.0f}°, at most {MAX_MEDIAN_INCIDENCE_DEG:g}° for a real view): the points "
                             "face away from it; give the sensor's position in the cloud's frame")
    return viewpoint


def _hull_distance(points: np.ndarray, viewpoint: np.ndarray) -> float:
    """Signed distance (m) of ``viewpoint`` (3,) outside the convex hull of ``points`` (n, 3):
    negative inside. A flat cloud's hull is its plane's polygon (thickness 0)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points, qhull_options="QJ")  # joggled: a flat patch still gets a hull
    except (QhullError, ValueError):
        return float(np.linalg.norm(points - viewpoint, axis=1).min())
    # Facets n·x + d <= 0 inside, n unit: the largest n·v + d is the distance outside
    # (exact where the nearest feature is a facet, a lower bound near edges: conservative).
    return float((hull.equations[:, :3] @ viewpoint + hull.equations[:, 3]).max())


def _median_incidence_deg(points: np.ndarray, rays: np.ndarray, neighbours: int = 12) -> float:
    """Median angle (degrees) between the rays from the viewpoint, ``rays`` (n, 3), and the
    surface normals of ``points`` (n, 3), from a plane fit to each point's ``neighbours``
    nearest points (at most :data:`INCIDENCE_SAMPLES` points, evenly strided)."""
    from scipy.spatial import cKDTree

    step = max(1, len(points) // INCIDENCE_SAMPLES)
    sample, sample_rays = points[::step], rays[::step]
    k = min(neighbours, len(points))
    _, index = cKDTree(points).query(sample, k=k)
    local = points[index] - points[index].mean(axis=1, keepdims=True)  # (m, k, 3)
    _, vectors = np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))
    normals = vectors[:, :, 0]  # the smallest eigenvalue's vector
    cosine = np.abs(np.einsum("mi,mi->m", normals, sample_rays)) / np.linalg.norm(sample_rays, axis=1)
    return float(np.degrees(np.arccos(np.clip(np.median(cosine), 0.0, 1.0))))


def _xyz(v: np.ndarray) -> str:
    return ",".join(f"{x:.3g}" for x in v)
