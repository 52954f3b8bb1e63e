"""Concave creases of a depth frame: where two surfaces meet in a valley seen from the camera.

Objects that lie against each other at one depth (a pile) leave no depth jump between them;
what parts them in the image is the crease along which they touch, a line where the surface
folds away from the camera. :func:`concavity` measures the fold at every pixel:

- the frame is smoothed first, by a Gaussian of :data:`CREASE_SMOOTHING` pixels normalised over
  the mask (normalised convolution, so pixels outside the mask do not pull the depth to 0);
- for a pixel p and each of four image directions d (along rows, columns and both diagonals),
  the camera-frame points P(p − s·d), P(p), P(p + s·d) at a step of s = :data:`CREASE_STEP`
  pixels give the deviation of P(p) from the line of the outer two, its component along p's
  viewing ray, divided by half their distance. The three points of a plane are collinear
  whatever the perspective (they lie on the line where the plane meets the plane through the
  camera and the three pixels), so a plane measures 0; a convex edge (a box's rim) measures
  below 0 across it; a crease whose two sides turn by an angle φ measures about tan(φ/2)
  across it (times the cosine between the fold's bisector and the ray);
- a pixel's concavity is the largest over the directions whose three pixels are in the mask
  and on one surface (no depth jump between them, :data:`dsq.scene.segmentation.DEPTH_JUMP`
  per pixel of step).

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
#: the first frames of 20 packed and 20 pile scenes of the clear-table benchmark's seeds 7 and 8
#: (not the stage's seed): 0.2, 0.25, 0.3, 0.35, 0.4 parted 85, 85, 84, 83, 82 of the piles'
#: 94 objects (depth jumps alone: 52) into masks of IoU ≥ .5, with 131, 122, 114, 112, 109
#: masks in all; the packed scenes' 95 of 99 at every one (depth jumps alone: 98).
CREASE_CONCAVITY = 0.3
#: Standard deviation (pixels) of the Gaussian that smooths the depth first (docstring).
CREASE_SMOOTHING = 1.5
#: The four directions (du, dv) of the test: along rows, along columns and both diagonals.
_DIRECTIONS = ((1, 0), (0, 1), (1, 1), (1, -1))


def _smoothed(depth: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """``depth`` (H, W) smoothed by a Gaussian of ``sigma`` pixels normalised over ``mask``
    (H, W) bool; 0 outside the mask."""
    from scipy.ndimage import gaussian_filter

    if sigma <= 0.0:
        return np.where(mask, depth, 0.0)
    # Zeros beyond the image, as outside the mask: a reflected border would fold the surface.
    weight = gaussian_filter(mask.astype(np.float64), sigma, mode="constant")
    total = gaussian_filter(np.where(mask, depth, 0.0), sigma, mode="constant")
    return np.where(mask, total / np.maximum(weight, 1e-12), 0.0)


def concavity(depth: np.ndarray, mask: np.ndarray, intrinsics: Intrinsics, step: int = CREASE_STEP,
              smoothing: float = CREASE_SMOOTHING, jump: float | None = None) -> np.ndarray:
    """(H, W) float64 concavity of every pixel of ``mask`` (H, W) bool in ``depth`` (H, W) m
    seen with ``intrinsics`` (module docstring): > 0 in a valley, ≤ 0 where the surface is
    convex (< 0 where it is convex in every direction, a sphere), 0 on a plane and outside the
    mask or where no direction's three pixels lie on one surface. ``jump``:
    the largest depth step between neighbouring pixels of one surface, as a fraction of the
    depth (default :data:`dsq.scene.segmentation.DEPTH_JUMP`)."""
    if jump is None:
        from dsq.scene.segmentation import DEPTH_JUMP

        jump = DEPTH_JUMP
    mask = np.asarray(mask, dtype=bool)
    out = np.zeros(mask.shape, dtype=np.float64)
    if not mask.any():
        return out
    s = int(step)
    # Only the mask's bounding box, widened by the step and the smoothing's reach, is computed.
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    pad = s + int(np.ceil(4 * smoothing)) + 1
    y0, y1 = max(0, rows[0] - pad), min(mask.shape[0], rows[-1] + pad + 1)
    x0, x1 = max(0, cols[0] - pad), min(mask.shape[1], cols[-1] + pad + 1)
    m = mask[y0:y1, x0:x1]
    z = _smoothed(np.asarray(depth, dtype=np.float64)[y0:y1, x0:x1], m, smoothing)
    v, u = np.mgrid[y0:y1, x0:x1]
    points = np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=-1)
    rays = points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-12)
    h, w = m.shape
    best = np.full(m.shape, -np.inf)
    for du, dv in _DIRECTIONS:
        du, dv = du * s, dv * s
        # The centre pixels whose two neighbours p ± (du, dv) lie inside the crop.
        cy = slice(abs(dv), h - abs(dv))
        cx = slice(abs(du), w - abs(du))
        py, px = slice(abs(dv) + dv, h - abs(dv) + dv), slice(abs(du) + du, w - abs(du) + du)
        my, mx = slice(abs(dv) - dv, h - abs(dv) - dv), slice(abs(du) - du, w - abs(du) - du)
        centre, plus, minus = points[cy, cx], points[py, px], points[my, mx]
        zc = z[cy, cx]
        valid = m[cy, cx] & m[py, px] & m[my, mx]
        valid &= np.abs(z[py, px] - zc) < jump * s * zc
        valid &= np.abs(z[my, mx] - zc) < jump * s * zc
        chord = plus - minus
        half = 0.5 * np.linalg.norm(chord, axis=-1)
        along = chord / np.maximum(2.0 * half, 1e-12)[..., None]
        offset = centre - 0.5 * (plus + minus)
        # The deviation off the chord's line (P(p) of a plane lies on it, though not midway).
        offset -= np.sum(offset * along, axis=-1, keepdims=True) * along
        deviation = np.sum(offset * rays[cy, cx], axis=-1)
        measure = np.where(valid, deviation / np.maximum(half, 1e-12), -np.inf)
        np.maximum(best[cy, cx], measure, out=best[cy, cx])
    crop = np.where(np.isfinite(best), best, 0.0)
    out[y0:y1, x0:x1] = np.where(m, crop, 0.0)
    return out


def crease_pixels(depth: np.ndarray, mask: np.ndarray, intrinsics: Intrinsics,
                  threshold: float = CREASE_CONCAVITY) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` (H, W) whose :func:`concavity` in ``depth`` (H, W) m
    exceeds ``threshold``, widened by one pixel (4-neighbours) within the mask."""
    from scipy.ndimage import binary_dilation

    mask = np.asarray(mask, dtype=bool)
    crease = concavity(depth, mask, intrinsics) > threshold
    return binary_dilation(crease) & mask
