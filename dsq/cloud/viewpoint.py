"""The viewpoint of a single-view cloud: where the sensor was, checked against the cloud.

Pure numpy, so the command line can refuse a bad ``--viewpoint`` before torch is imported.
"""

from __future__ import annotations

import numpy as np

from dsq.errors import DsqError

__all__ = ["ViewpointError", "check_viewpoint"]


class ViewpointError(DsqError):
    """A viewpoint that cannot have seen the cloud (malformed, or inside it); one line."""


def check_viewpoint(points: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """``viewpoint`` (3,) as float64 if it can have seen ``points`` (n, 3); :class:`ViewpointError` otherwise.

    Refused: not three finite numbers, inside the cloud's bounding box, within 1 cm of a
    point, or with a point behind it (at a right angle or more from the cloud's centre).
    """
    viewpoint = np.asarray(viewpoint, dtype=np.float64)
    if viewpoint.shape != (3,) or not np.all(np.isfinite(viewpoint)):
        raise ViewpointError(f"viewpoint must be three finite numbers x,y,z, got {viewpoint.tolist()!r}")
    lo, hi = points.min(axis=0), points.max(axis=0)
    if np.all(viewpoint >= lo) and np.all(viewpoint <= hi):
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} is inside the cloud (its bounding box "
                             f"{_xyz(lo)} .. {_xyz(hi)}); give the sensor's position in the cloud's frame")
    rays = points - viewpoint
    nearest = float(np.sqrt((rays * rays).sum(-1).min()))
    if nearest < 0.01:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)} is {1000 * nearest:.1f} mm from a point of the cloud; "
                             "a sensor sees from further away")
    axis = points.mean(axis=0) - viewpoint
    axis /= np.linalg.norm(axis)
    if float((rays @ axis).min()) <= 0.0:
        raise ViewpointError(f"viewpoint {_xyz(viewpoint)}: some points lie beside or behind it; "
                             "give the sensor's position in the cloud's frame")
    return viewpoint


def _xyz(v: np.ndarray) -> str:
    return ",".join(f"{x:.3g}" for x in v)
