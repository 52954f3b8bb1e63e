"""Concave creases of a depth frame: where two surfaces meet in a valley seen from the camera.

Objects that lie against each other at one depth (a pile) leave no depth jump between them;
what parts them in the image is the crease along which they touch, a line where the surface
folds away from the camera. :func:`concavity` measures the fold at every pixel:

- the frame is smoothed first, by a Gaussian of :data:`CREASE_SMOOTHING` pixels normalised over
  each surface (normalised convolution, so pixels off it, the table's or another object's
  across a depth jump, do not pull its depth);
- for a pixel p and each of four image directions d (along rows, columns and both diagonals),
  the camera-frame points P(p − s·d), P(p), P(p + s·d) at a step of s = :data:`CREASE_STEP`
  pixels give the deviation of P(p) from the line of the outer two, its component along p's
  viewing ray, divided by half their distance. The three points of a plane are collinear
  whatever the perspective (they lie on the line where the plane meets the plane through the
  camera and the three pixels), so a plane measures 0; a convex edge (a box's rim) measures
  below 0 across it; a crease whose two sides turn by an angle φ measures about tan(φ/2)
  across it (times the cosine between the fold's bisector and the ray);
- a pixel's concavity is the largest over the directions whose three pixels lie on one
  surface: one depth-connected component (no depth jump between them,
  :data:`dsq.scene.segmentation.DEPTH_JUMP`), each smoothed on its own.

:func:`crease_pixels` marks the pixels above :data:`CREASE_CONCAVITY`, widened by one pixel so
that no 4-connected path leaks through a crease one pixel thin.
"""

from __future__ import annotations

import numpy as np

from dsq.render.camera import Intrinsics

__all__ = [
    "CREASE_CONCAVITY",
    "CREASE_SMOOTHING",
    "CREASE_STEP",
    "concavity",
    "crease_pixels",
]

#: Pixels between the centre and each of the three points of the concavity test: at 0.9 m and
#: a 504 px focal length, 5.4 mm, over which the smoothed depth noise (1.4 mm at 0.7 m before
#: smoothing) moves the measure by about 0.1.
CREASE_STEP = 3
#: A crease is a fold of at least about 2·atan(0.3) ≈ 33° (docstring): the line along which two
#: objects touch, the rim where a mug's handle meets its body. A sphere of 3 cm radius seen at
#: 0.9 m folds over the test's 5.4 mm half chord by about 10° (0.09), and is no crease. Chosen on
#: the first frames of 20 packed and 20 pile scenes of the clear-table benchmark's seeds 7 and 8,
#: not the stage's (``python -m benchmarks.clutter_segmentation --thresholds …``, docs/scene.md):
#: 0.2, 0.25, 0.3, 0.35, 0.4 parted 85, 86, 85, 84, 83 of the piles' 94 objects (depth jumps
#: alone: 52) into masks of IoU ≥ .5, with 124, 118, 107, 106, 102 masks in all; the packed
#: scenes' 95 of 99 at every one (depth jumps alone: 98).
CREASE_CONCAVITY = 0.3
#: Standard deviation (pixels) of the Gaussian that smooths the depth first (docstring).
CREASE_SMOOTHING = 1.5
#: The four directions (du, dv) of the test: along rows, along columns and both diagonals.
_DIRECTIONS = ((1, 0), (0, 1), (1, 1), (1, -1))


def _as_surfaces(surfaces: np.ndarray) -> np.ndarray:
    """(H, W) int64 surface labels (−1: none) of ``surfaces``: labels as they are, or a bool
    mask as one surface."""
    surfaces = np.asarray(surfaces)
    if surfaces.dtype == bool:
        return np.where(surfaces, 0, -1).astype(np.int64)
    return surfaces.astype(np.int64, copy=False)


def _smoothed(depth: np.ndarray, surfaces: np.ndarray, sigma: float) -> np.ndarray:
    """``depth`` (H, W) smoothed by a Gaussian of ``sigma`` pixels normalised over each of the
    ``surfaces`` (H, W) int64 (−1: none) on its own, so no surface is blended with another
    across the depth jump between them; 0 off every surface."""
    from scipy.ndimage import find_objects, gaussian_filter

    out = np.zeros(depth.shape, dtype=np.float64)
    if sigma <= 0.0:
        return np.where(surfaces >= 0, depth, 0.0)
    reach = int(np.ceil(4.0 * sigma))
    for label, box in enumerate(find_objects(surfaces + 1)):  # one crop per surface
        if box is None:
            continue
        rows = slice(max(0, box[0].start - reach), min(depth.shape[0], box[0].stop + reach))
        cols = slice(max(0, box[1].start - reach), min(depth.shape[1], box[1].stop + reach))
        own = surfaces[rows, cols] == label
        # Zeros beyond the image, as off the surface: a reflected border would fold it.
        weight = gaussian_filter(own.astype(np.float64), sigma, mode="constant")
        total = gaussian_filter(np.where(own, depth[rows, cols], 0.0), sigma, mode="constant")
        out[rows, cols] = np.where(own, total / np.maximum(weight, 1e-12), out[rows, cols])
    return out


def concavity(depth: np.ndarray, surfaces: np.ndarray, intrinsics: Intrinsics, step: int = CREASE_STEP,
              smoothing: float = CREASE_SMOOTHING) -> np.ndarray:
    """(H, W) float64 concavity of every pixel of ``surfaces`` in ``depth`` (H, W) m seen with
    ``intrinsics`` (module docstring): > 0 in a valley, ≤ 0 where the surface is convex (< 0
    where it is convex in every direction, a sphere), 0 on a plane, off the surfaces and where
    no direction's three pixels lie on one surface. ``surfaces`` (H, W): int64 labels, −1
    for none (the depth-connected components of
    :func:`dsq.scene.segmentation.depth_components`: no test spans a depth jump, and the
    smoothing keeps to each), or a bool mask, one surface."""
    labels = _as_surfaces(surfaces)
    out = np.zeros(labels.shape, dtype=np.float64)
    ys, xs = np.nonzero(labels >= 0)
    if len(ys) == 0:
        return out
    s = int(step)
    z = _smoothed(np.asarray(depth, dtype=np.float64), labels, smoothing)
    height, width = labels.shape

    def point(y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(n, 3) camera-frame points of the smoothed depth at pixels (y, x)."""
        depth_at = z[y, x]
        return np.stack([(x - intrinsics.cx) / intrinsics.fx * depth_at,
                         (y - intrinsics.cy) / intrinsics.fy * depth_at, depth_at], axis=1)

    centre = point(ys, xs)
    rays = centre / np.maximum(np.linalg.norm(centre, axis=1, keepdims=True), 1e-12)
    own = labels[ys, xs]
    best = np.full(len(ys), -np.inf)
    for du, dv in _DIRECTIONS:
        du, dv = du * s, dv * s
        # Only the surfaces' pixels are measured, their neighbours p ± (du, dv) gathered.
        yp, xp, ym, xm = ys + dv, xs + du, ys - dv, xs - du
        inside = (yp >= 0) & (yp < height) & (xp >= 0) & (xp < width) & (ym >= 0) & (ym < height) & \
            (xm >= 0) & (xm < width)
        yp, xp, ym, xm = (np.clip(a, 0, n - 1) for a, n in ((yp, height), (xp, width), (ym, height), (xm, width)))
        valid = inside & (labels[yp, xp] == own) & (labels[ym, xm] == own)
        plus, minus = point(yp, xp), point(ym, xm)
        chord = plus - minus
        half = 0.5 * np.linalg.norm(chord, axis=1)
        along = chord / np.maximum(2.0 * half, 1e-12)[:, None]
        offset = centre - 0.5 * (plus + minus)
        # The deviation off the chord's line (P(p) of a plane lies on it, though not midway).
        offset -= np.sum(offset * along, axis=1, keepdims=True) * along
        deviation = np.sum(offset * rays, axis=1)
        np.maximum(best, np.where(valid, deviation / np.maximum(half, 1e-12), -np.inf), out=best)
    out[ys, xs] = np.where(np.isfinite(best), best, 0.0)
    return out


def crease_pixels(depth: np.ndarray, surfaces: np.ndarray, intrinsics: Intrinsics,
                  threshold: float = CREASE_CONCAVITY) -> np.ndarray:
    """(H, W) bool: the pixels of ``surfaces`` (H, W) (labels or a mask, :func:`concavity`)
    whose :func:`concavity` in ``depth`` (H, W) m exceeds ``threshold``, widened by one pixel
    (4-neighbours) within their surface."""
    labels = _as_surfaces(surfaces)
    crease = concavity(depth, labels, intrinsics) > threshold
    # Widened into the 4-neighbours that lie on the crease pixel's own surface.
    padded = np.pad(np.where(crease, labels, -2), 1, constant_values=-2)
    beside = np.zeros(labels.shape, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        beside |= padded[dy:dy + labels.shape[0], dx:dx + labels.shape[1]] == labels
    return crease | beside
