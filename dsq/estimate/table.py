"""The support plane an object rests on: n·x + d = 0, n unit and pointing up, in the cloud's frame.

The plane bounds the object from below and touches its lowest point, which is evidence for the
unseen underside (:mod:`dsq.estimate.visibility`). numpy only, so the command line can refuse a
bad ``--table`` before torch is imported. Finding a table in a cloud is :func:`fit_plane`, shared by
``dsq scene`` (:func:`dsq.scene.segmentation.fit_table`) and the trials' perception
(:func:`dsq.sim.perception.fit_table_plane`), which differ only in how they orient the plane and
what they refuse: :func:`ransac_plane`, :func:`refine_plane`, then :func:`least_squares_plane`
of the inliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsq.errors import DsqError

__all__ = ["MAX_BELOW_FRACTION", "TABLE_TOLERANCE", "TablePlane", "TablePlaneError", "check_table", "fit_plane",
           "least_squares_plane", "parse_table", "ransac_plane", "refine_plane"]


class TablePlaneError(DsqError):
    """A support plane that is malformed or contradicts the cloud or the viewpoint; one line."""


#: How far (m) a point may lie below the table before it counts as under it: a few standard
#: deviations of the sensor's depth noise (1.3 mm at 0.6 m, docs/rendering.md) plus the error
#: of a fitted plane.
TABLE_TOLERANCE = 0.005
#: The largest fraction of the points that may lie under the table (outliers the filter kept,
#: specks of the table itself); more and the plane cuts through the object.
MAX_BELOW_FRACTION = 0.02


@dataclass(frozen=True, eq=False)
class TablePlane:
    """The plane n·x + d = 0: ``normal`` n (3,) unit, pointing up (towards the camera), and
    ``offset`` d (m). A normal that is not unit is normalised, with the offset, on construction."""

    normal: np.ndarray
    offset: float

    def __post_init__(self) -> None:
        normal = np.asarray(self.normal, dtype=np.float64)
        offset = float(self.offset)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)) or not np.isfinite(offset):
            raise TablePlaneError(f"table plane must be four finite numbers a,b,c,d, got "
                                  f"{np.asarray(self.normal).tolist()!r}, {self.offset!r}")
        # The largest component first: the norm of 1e300 would overflow.
        size = float(np.abs(normal).max())
        length = size * float(np.linalg.norm(normal / size)) if size > 0 else 0.0
        if length < 1e-9:
            raise TablePlaneError(f"table plane's normal a,b,c must not be zero, got {_abcd(normal, offset)}")
        normal, offset = normal / length, offset / length
        if not np.isfinite(offset):
            raise TablePlaneError(f"table plane is too far from the origin, got {_abcd(normal, offset)}")
        normal.setflags(write=False)
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "offset", offset)

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed heights (n,) n·x + d of ``points`` (n, 3) above the plane (m, negative below)."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    def as_array(self) -> np.ndarray:
        """(a, b, c, d) (4,): the unit normal and the offset."""
        return np.append(self.normal, self.offset)

    @property
    def point(self) -> np.ndarray:
        """The point of the plane nearest the origin, −d·n (3,)."""
        return -self.offset * self.normal

    @classmethod
    def from_array(cls, values: np.ndarray) -> "TablePlane":
        """The plane a·x + b·y + c·z + d = 0 of ``values`` (4,), divided by |(a, b, c)|."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (4,) or not np.all(np.isfinite(values)):
            raise TablePlaneError(f"table plane must be four finite numbers a,b,c,d, got {values.tolist()!r}")
        return cls(values[:3], float(values[3]))

    @classmethod
    def from_normal(cls, normal: np.ndarray, points: np.ndarray) -> "TablePlane":
        """The plane with upward ``normal`` (3,) through the lowest of ``points`` (n, 3) along it."""
        plane = cls(np.asarray(normal, dtype=np.float64), 0.0)
        return cls(plane.normal, -float((np.asarray(points, dtype=np.float64) @ plane.normal).min()))


def check_table(plane: TablePlane, points: np.ndarray, viewpoint: np.ndarray | None = None,
                tolerance: float = TABLE_TOLERANCE) -> TablePlane:
    """``plane`` if the object seen as ``points`` (n, 3) can rest on it, seen from ``viewpoint``
    (3,) (None: unknown); :class:`TablePlaneError` otherwise.

    Refused: the viewpoint is not above the plane (the normal points away from the camera, or
    the camera is under the table), or more than :data:`MAX_BELOW_FRACTION` of the points lie
    more than ``tolerance`` (m) below it (it cuts through the object).
    """
    # The viewpoint first: a plane given with its sign flipped also has the points under it,
    # and "faces away" names that mistake.
    if viewpoint is not None:
        above = float(plane.height(np.asarray(viewpoint, dtype=np.float64)[None])[0])
        if above <= 0.0:
            raise TablePlaneError(f"table plane {_abcd(plane.normal, plane.offset)} faces away from the viewpoint "
                                  f"(which is {1000 * -above:.0f} mm below it): the camera must be above the table, "
                                  "n pointing up towards it")
    below = float(np.mean(plane.height(points) < -tolerance))
    if below > MAX_BELOW_FRACTION:
        raise TablePlaneError(f"table plane {_abcd(plane.normal, plane.offset)} cuts through the cloud: "
                              f"{100 * below:.0f}% of its points lie more than {1000 * tolerance:g} mm below it "
                              "(n·x + d = 0 in the cloud's frame, n pointing up, metres)")
    return plane


#: Points every RANSAC hypothesis is first counted on (:func:`ransac_plane`).
RANSAC_SCREEN_POINTS = 2000
#: Hypotheses with the best screening counts that are then counted on every point.
RANSAC_FINALISTS = 16


def ransac_plane(points: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator
                 ) -> tuple[np.ndarray, float, np.ndarray]:
    """The largest plane of ``points`` (n, 3, n >= 3) by RANSAC: ``iterations`` planes through
    three points drawn from ``rng``, the one with the most points within ``threshold`` m wins.

    Every hypothesis is counted on :data:`RANSAC_SCREEN_POINTS` points drawn from ``rng``, the
    :data:`RANSAC_FINALISTS` best again on all n (ties: the earliest hypothesis): counting 1000
    hypotheses on 30,000 points would cost 30 million distances, and the plane a caller wants
    (the largest) is far ahead on any sample. Collinear or repeated triples are skipped.
    Returns the unit normal (3,) (either orientation), the offset d of n·x + d = 0 and the
    inlier mask (n,) bool. Deterministic for a given generator state; numpy only, where
    open3d's ``segment_plane`` costs its import (0.4–0.5 s of ``dsq scene``'s start-up) and runs
    its iterations on several threads, so that a seeded call may pick another plane each run."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if points.ndim != 2 or points.shape[1] != 3 or n < 3:
        raise ValueError(f"ransac_plane needs (n >= 3, 3) points, got shape {points.shape}")
    triples = rng.integers(0, n, size=(int(iterations), 3))
    first = points[triples[:, 0]]
    normals = np.cross(points[triples[:, 1]] - first, points[triples[:, 2]] - first)
    length = np.linalg.norm(normals, axis=1)
    usable = length > 1e-12
    if not usable.any():
        raise ValueError("ransac_plane: every drawn triple of points is collinear")
    normals = normals[usable] / length[usable, None]
    offsets = -np.einsum("hi,hi->h", normals, first[usable])
    screen = points[rng.choice(n, size=min(RANSAC_SCREEN_POINTS, n), replace=False)]
    screened = (np.abs(screen @ normals.T + offsets) < threshold).sum(axis=0)  # (h,)
    finalists = np.sort(np.argsort(-screened, kind="stable")[:RANSAC_FINALISTS])
    counts = (np.abs(points @ normals[finalists].T + offsets[finalists]) < threshold).sum(axis=0)
    best = int(finalists[int(np.argmax(counts))])
    normal, offset = normals[best], float(offsets[best])
    return normal, offset, np.abs(points @ normal + offset) < threshold


def least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit normal (3,) and offset of the least-squares plane of ``points`` (n >= 3, 3): the
    normal is the smallest singular vector of the centred points (either orientation)."""
    centroid = points.mean(axis=0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][2]
    return normal, float(-normal @ centroid)


def refine_plane(points: np.ndarray, normal: np.ndarray, offset: float, scale: float, iterations: int = 200,
                 tolerance: float = 1e-13) -> tuple[np.ndarray, float]:
    """A plane (unit ``normal`` (3,), ``offset``) of ``points`` (n, 3) refined by iteratively
    reweighted least squares with Tukey's biweight (residual scale ``scale`` m, the points
    within 2 ``scale`` of the start), until a step moves it less than ``tolerance``. From any
    start near the same plane it converges to the same plane: the result does not hang on which
    of RANSAC's near-equal hypotheses won. Returns the normal, oriented like the start's, and
    the offset."""
    near = points[np.abs(points @ normal + offset) < 2.0 * scale]
    for _ in range(iterations if len(near) >= 3 else 0):
        weights = np.clip(1.0 - ((near @ normal + offset) / scale) ** 2, 0.0, None) ** 2
        if weights.sum() <= 0.0:
            break
        centroid = weights @ near / weights.sum()
        centred = near - centroid
        new = np.linalg.eigh((centred * weights[:, None]).T @ centred)[1][:, 0]
        new = new if new @ normal >= 0 else -new
        new_offset = -new @ centroid
        step = max(float(np.abs(new - normal).max()), abs(new_offset - offset))
        normal, offset = new, new_offset
        if step < tolerance:
            break
    return normal, offset


def fit_plane(points: np.ndarray, sample: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator,
              candidates: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The largest plane of a cloud: :func:`ransac_plane` on ``sample`` (m, 3) (or on its rows
    ``candidates`` (k,) int, where earlier planes were set aside), :func:`refine_plane` on the
    whole ``sample``, then :func:`least_squares_plane` of the inliers of ``points`` (n, 3): the
    points within ``threshold`` m (when at least three), oriented like the refined plane.

    Returns the unit normal (3,), the offset d of n·x + d = 0, the inlier mask (n,) of
    ``points`` and RANSAC's inlier mask (k,) of its hypotheses' points; ValueError (from
    :func:`ransac_plane`) when no three of them span a plane. The orientation is the caller's
    to choose (the camera above, or a normal's hint)."""
    normal, offset, found = ransac_plane(sample if candidates is None else sample[candidates], threshold,
                                         iterations, rng)
    normal, offset = refine_plane(sample, normal, offset, threshold)
    inliers = np.abs(points @ normal + offset) < threshold
    if inliers.sum() >= 3:
        fitted, fitted_offset = least_squares_plane(points[inliers])
        normal, offset = (fitted, fitted_offset) if fitted @ normal >= 0 else (-fitted, -fitted_offset)
    return normal, offset, inliers, found


def parse_table(text: str) -> TablePlane:
    """``--table "a,b,c,d"`` → the plane a·x + b·y + c·z + d = 0; :class:`TablePlaneError` otherwise."""
    try:
        values = np.array([float(v) for v in text.split(",")], dtype=np.float64)
    except ValueError:
        raise TablePlaneError(f"--table must be four numbers a,b,c,d (n·x + d = 0), got {text!r}") from None
    if values.shape != (4,) or not np.all(np.isfinite(values)):
        raise TablePlaneError(f"--table must be four finite numbers a,b,c,d (n·x + d = 0), got {text!r}")
    if np.abs(values[:3]).max() < 1e-9:
        raise TablePlaneError(f"--table's normal a,b,c must not be zero, got {text!r}")
    return TablePlane.from_array(values)


def _abcd(normal: np.ndarray, offset: float) -> str:
    return ",".join(f"{x:.3g}" for x in (*normal, offset))
