"""A tabletop depth frame → its table plane and one pixel mask per object on it.

1. :func:`backproject`: every pixel with a return → a camera-frame point (OpenCV axes).
2. :func:`fit_table`: the largest plane (:func:`dsq.estimate.table.fit_plane`), by seeded RANSAC
   on a subsample, refined by Tukey-biweight least squares (which converges to the same plane
   whichever of the near-equal hypotheses won) and by a final least-squares fit to its
   inliers; its normal points towards the camera. It is the table
   only when it is wide (:data:`MIN_TABLE_SPAN`) and what stands off it stands on the camera's
   side (an object's face, the largest plane of a frame with no table, has the rest of its
   object behind it).
3. :func:`above_table`: the points higher than max(:data:`MIN_HEIGHT`, :data:`NOISE_SIGMAS`
   σ) with σ the table's own scatter about its plane.
4. :func:`depth_components`: connected components of those pixels on the image grid
   (4-neighbours whose depths differ by less than :data:`DEPTH_JUMP` of their depth, so an
   object in front of another is cut from it along the jump) — scipy's sparse
   ``connected_components`` over the pixel graph — with the concave creases
   (:func:`dsq.scene.creases.crease_pixels`) linking nothing, so that objects lying against
   each other at one depth are parted along the line where they touch. Each crease pixel then
   joins the component nearest to it over the graph, and a sliver of fewer than
   :data:`MIN_OBJECT_POINTS` pixels left between creases joins the neighbour it is most linked
   to. An object's own concave junctions are creases too: a mug's handle or a dumbbell's bar
   can come out as objects of their own (docs/scene.md, "Objects").
5. Components of at least :data:`MIN_OBJECT_POINTS` points and at most
   :data:`MAX_OBJECT_SIZE` across are the objects, largest first.

Every refusal (no return, no table, nothing on it) is a :class:`SceneError`, one line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsq.errors import DsqError
from dsq.estimate.table import TablePlane, fit_plane
from dsq.render.camera import Intrinsics
from dsq.scene.creases import CREASE_CONCAVITY, crease_pixels
from dsq.seeding import rng_for

__all__ = [
    "DEPTH_JUMP",
    "MAX_OBJECT_SIZE",
    "MIN_HEIGHT",
    "MIN_OBJECT_POINTS",
    "MIN_TABLE_SPAN",
    "NOISE_SIGMAS",
    "PLANE_THRESHOLD",
    "FrameSegmentation",
    "SceneError",
    "TableFit",
    "above_table",
    "backproject",
    "depth_components",
    "fit_table",
    "segment_depth",
]

#: RANSAC inlier distance (m): about 3σ of the depth noise at 0.7 m (1.4 mm) and 2σ at 1 m.
PLANE_THRESHOLD = 0.004
#: RANSAC hypotheses; with the table at a third of the points, 1000 three-point draws all
#: miss it with probability (1 − 1/27)^1000 ≈ 1e-16.
RANSAC_ITERATIONS = 1000
#: Points the RANSAC sees (every k-th point of the frame): its cost grows with them, the
#: refinement and the final fit use them all.
RANSAC_POINTS = 30_000
#: The table spans at least this much (m) in both directions of its plane (5th–95th
#: percentiles of its inliers): wider than a household object's face (a cereal box's front,
#: 19 × 27 cm, still fails the side test below), narrower than any table seen from grasping
#: distance (at 0.7 m a 65° field of view sees 0.9 m).
MIN_TABLE_SPAN = 0.2
#: Smallest height cut (m): a point is on an object above max(this, NOISE_SIGMAS · σ). The
#: depth noise at 0.7 m is 1.4 mm along the ray (docs/rendering.md); a table that looks
#: smoother than that (a camera's own filtering) still gets a cut of 3 of those σ.
MIN_HEIGHT = 0.004
#: With σ the table's noise, 4σ lets about 3e-5 of its points through: too few and too
#: scattered to form an object (:data:`MIN_OBJECT_POINTS`).
NOISE_SIGMAS = 4.0
#: Two neighbouring pixels belong to one surface when their depths differ by less than this
#: fraction of their depth: 2 % at 0.7 m is 14 mm, the step a surface 84° from facing the
#: camera makes between pixels of a 504 px focal length; a gap between two objects is larger.
DEPTH_JUMP = 0.02
#: Components with fewer points are noise or slivers (an object 2 cm across at 0.7 m covers
#: about 200 pixels of a 504 px focal length); the recogniser needs 50 at least.
MIN_OBJECT_POINTS = 100
#: A component more than this across (m, its bounding box's diagonal) is no graspable object
#: but a wall, a shelf or a person: it is left out with a note.
MAX_OBJECT_SIZE = 0.6


class SceneError(DsqError):
    """A frame in which no table or no object on it can be found; one line."""


def backproject(depth: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (n, 3) float64 of the pixels of ``depth`` (H, W) (metres) with a
    return (finite, > 0), row-major, and their pixels (n, 2) int64 (u, v)."""
    depth = np.asarray(depth, dtype=np.float64)
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0.0))
    z = depth[v, u]
    points = np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=1)
    return points, np.stack([u, v], axis=1).astype(np.int64)


@dataclass(frozen=True)
class TableFit:
    """The table of a frame: ``plane`` (camera frame, normal towards the camera), ``inliers``
    (n,) bool over the frame's points, ``sigma`` (m) its points' scatter about it."""

    plane: TablePlane
    inliers: np.ndarray
    sigma: float


def _check_table(points: np.ndarray, inliers: np.ndarray, heights: np.ndarray) -> None:
    """:class:`SceneError` unless the plane's ``inliers`` (n,) span :data:`MIN_TABLE_SPAN` and
    the points off it (``heights`` (n,)) stand mostly on the camera's side."""
    if inliers.sum() < 3:
        raise SceneError("no table found: no plane holds three points")
    table = points[inliers]
    axes = np.linalg.svd(table - table.mean(axis=0), full_matrices=False)[2][:2]
    lo, hi = np.percentile(table @ axes.T, (5.0, 95.0), axis=0)
    span = float((hi - lo).min())
    if span < MIN_TABLE_SPAN:
        raise SceneError(f"no table found: the largest plane spans {100 * span:.0f} cm, a table at least "
                         f"{100 * MIN_TABLE_SPAN:.0f} cm (the frame must show the table around the objects)")
    above = int(np.count_nonzero(heights > 3.0 * PLANE_THRESHOLD))
    behind = int(np.count_nonzero(heights < -3.0 * PLANE_THRESHOLD))
    if behind > above:
        raise SceneError(f"no table found: {behind} points lie behind the largest plane and {above} in front of it "
                         "(objects stand on the camera's side of a table)")


def fit_table(points: np.ndarray, seed: int = 0) -> TableFit:
    """The table of a frame's camera-frame ``points`` (n, 3) (module docstring, step 2);
    ``seed`` seeds the RANSAC (``rng_for(seed, "table-ransac")``). :class:`SceneError` when the
    largest plane is no table."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3:
        raise SceneError(f"no table found: the frame has {len(points)} points with a depth")
    sample = points[:: max(1, -(-len(points) // RANSAC_POINTS))]
    try:
        normal, offset, inliers, _ = fit_plane(points, sample, PLANE_THRESHOLD, RANSAC_ITERATIONS,
                                               rng_for(seed, "table-ransac"))
    except ValueError:
        raise SceneError("no table found: no three points of the frame span a plane") from None
    if offset < 0.0:  # the camera (the origin) must be above: height of the origin = offset
        normal, offset = -normal, -offset
    heights = points @ normal + offset
    _check_table(points, inliers, heights)
    # Robust σ of the inliers' heights (MAD); they are cut at the threshold, about 3σ.
    sigma = float(1.4826 * np.median(np.abs(heights[inliers])))
    return TableFit(TablePlane(normal, offset), inliers, sigma)


def above_table(heights: np.ndarray, sigma: float) -> np.ndarray:
    """(n,) bool: ``heights`` (n,) (m above the table) over max(:data:`MIN_HEIGHT`,
    :data:`NOISE_SIGMAS` · ``sigma``)."""
    return np.asarray(heights) > max(MIN_HEIGHT, NOISE_SIGMAS * float(sigma))


def _pixel_graph(depth: np.ndarray, mask: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """The mask's pixel graph, its nodes the pixels of ``mask`` (H, W) in row-major order: the
    edges ``sources``, ``targets`` (e,) int64 between 4-neighbours of the mask whose depths
    differ by less than ``jump`` times the nearer one's."""
    index = np.full(mask.shape, -1, dtype=np.int64)
    index[mask] = np.arange(int(mask.sum()))
    sources, targets = [], []
    for a, b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),   # right neighbours
                 ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):  # neighbours below
        za, zb = depth[a], depth[b]
        linked = mask[a] & mask[b] & (np.abs(za - zb) < jump * np.minimum(za, zb))
        sources.append(index[a][linked])
        targets.append(index[b][linked])
    return np.concatenate(sources), np.concatenate(targets)


def _components(n: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(n,) int64 connected component of each of ``n`` nodes over the edges ``rows``, ``cols``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _nearest_labels(n: int, rows: np.ndarray, cols: np.ndarray, labelled: np.ndarray,
                    labels: np.ndarray) -> np.ndarray:
    """(n,) int64: ``labels`` (n,) with every node outside ``labelled`` (n,) bool given the
    label of the nearest labelled node in edges over the graph ``rows``, ``cols``; a node that
    reaches none keeps its own label."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    seeds = np.flatnonzero(labelled)
    if len(seeds) == 0 or labelled.all():
        return labels
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    _, _, sources = dijkstra(graph, directed=False, indices=seeds, min_only=True, return_predecessors=True)
    out = labels.copy()
    reached = ~labelled & (sources >= 0)
    out[reached] = labels[sources[reached]]
    return out


def _absorb_small(labels: np.ndarray, rows: np.ndarray, cols: np.ndarray, min_points: int) -> np.ndarray:
    """(n,) int64: ``labels`` (n,) with every component of fewer than ``min_points`` nodes that
    has edges (``rows``, ``cols``) into other components merged into the one it shares the
    most edges with (ties: the lowest label), repeated until none is left to merge."""
    labels = labels.copy()
    for _ in range(8):  # a sliver between slivers takes a pass per neighbour
        la, lb = labels[rows], labels[cols]
        cross = la != lb
        if not cross.any():
            break
        sizes = np.bincount(labels, minlength=int(labels.max()) + 1)
        pairs = np.concatenate([np.stack([la[cross], lb[cross]], 1), np.stack([lb[cross], la[cross]], 1)])
        pairs = pairs[sizes[pairs[:, 0]] < min_points]
        if len(pairs) == 0:
            break
        keys, counts = np.unique(pairs, axis=0, return_counts=True)
        # Per small component the neighbour with the most edges, the lowest label on ties.
        order = np.lexsort((keys[:, 1], -counts, keys[:, 0]))
        keys = keys[order]
        first = np.r_[True, keys[1:, 0] != keys[:-1, 0]]
        target = np.arange(len(sizes))
        target[keys[first, 0]] = keys[first, 1]
        # Two small components pointing at each other: the lower label keeps its own.
        own = np.arange(len(sizes))
        keep = (target[target] == own) & (target > own)
        target[keep] = own[keep]
        labels = target[labels]
    return labels


def depth_components(depth: np.ndarray, mask: np.ndarray, jump: float = DEPTH_JUMP,
                     barrier: np.ndarray | None = None, min_points: int = 0) -> np.ndarray:
    """(H, W) int64 component of every pixel of ``mask`` (H, W) bool, −1 outside it: pixels
    are linked to their 4-neighbours in the mask whose depth (``depth`` (H, W), m) differs by
    less than ``jump`` times the nearer one's. ``barrier`` (H, W) bool (creases,
    :func:`dsq.scene.creases.crease_pixels`): pixels that link no components; each joins
    the component of the nearest pixel off the barrier (in linked steps). With ``min_points``,
    a component of fewer pixels that is linked to others (a sliver left between creases) joins
    the one it has the most links with. Components are numbered in row-major order of their
    first pixel."""
    mask = np.asarray(mask, dtype=bool)
    depth = np.asarray(depth, dtype=np.float64)
    rows, cols = _pixel_graph(depth, mask, jump)
    n = int(mask.sum())
    if barrier is None:
        component = _components(n, rows, cols)
    else:
        free = ~np.asarray(barrier, dtype=bool)[mask]
        inner = free[rows] & free[cols]
        component = _components(n, rows[inner], cols[inner])
        component = _nearest_labels(n, rows, cols, free, component)
    if min_points > 0:
        component = _absorb_small(component, rows, cols, min_points)
    # Number the components in row-major order of their first pixel (the nodes are row-major).
    _, first, component = np.unique(component, return_index=True, return_inverse=True)
    component = np.argsort(np.argsort(first))[component]
    labels = np.full(mask.shape, -1, dtype=np.int64)
    labels[mask] = component
    return labels


@dataclass(frozen=True)
class FrameSegmentation:
    """A segmented frame in the camera's frame: ``points`` (n, 3) and ``pixels`` (n, 2) (u, v)
    of every return; ``table``; ``components`` (n,) int64 the depth component of each point
    above the table (−1: not above); ``objects`` the components taken as objects, largest
    first; ``notes`` what was left out and why; ``shape`` (H, W)."""

    points: np.ndarray
    pixels: np.ndarray
    table: TableFit
    components: np.ndarray
    objects: tuple[int, ...]
    notes: tuple[str, ...]
    shape: tuple[int, int]

    def object_points(self, k: int) -> np.ndarray:
        """(m,) int64 indices into :attr:`points` of object ``k`` (0-based, largest first)."""
        return np.flatnonzero(self.components == self.objects[k])

    def mask(self, k: int) -> np.ndarray:
        """(H, W) bool: the pixels of object ``k``."""
        out = np.zeros(self.shape, dtype=bool)
        u, v = self.pixels[self.object_points(k)].T
        out[v, u] = True
        return out


def segment_depth(depth: np.ndarray, intrinsics: Intrinsics, seed: int = 0, creases: bool = True,
                  crease_threshold: float = CREASE_CONCAVITY) -> FrameSegmentation:
    """Table and objects of ``depth`` (H, W) metres (0: no return) seen with ``intrinsics``
    (module docstring); ``creases`` False: cut at depth jumps only (step 4), else also at the
    pixels whose concavity exceeds ``crease_threshold``. :class:`SceneError` when there is no
    table or nothing on it."""
    depth = np.asarray(depth, dtype=np.float64)
    points, pixels = backproject(depth, intrinsics)
    table = fit_table(points, seed)
    above = above_table(table.plane.height(points), table.sigma)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[pixels[above, 1], pixels[above, 0]] = True
    labels = depth_components(depth, mask)
    if creases:
        barrier = crease_pixels(depth, labels, intrinsics, crease_threshold)
        labels = depth_components(depth, mask, barrier=barrier, min_points=MIN_OBJECT_POINTS)
    components = np.where(above, labels[pixels[:, 1], pixels[:, 0]], -1)
    counts = np.bincount(components[above], minlength=int(labels.max(initial=-1)) + 1)
    order = np.argsort(-counts, kind="stable")
    order = order[counts[order] >= MIN_OBJECT_POINTS]
    # Bounding-box diagonals of the candidate components, all at once.
    keyed = components[above]
    lo = np.full((len(counts), 3), np.inf)
    hi = np.full((len(counts), 3), -np.inf)
    np.minimum.at(lo, keyed, points[above])
    np.maximum.at(hi, keyed, points[above])
    size = np.linalg.norm(hi - lo, axis=1)
    notes = [f"left out a {100 * size[c]:.0f} cm surface above the table ({counts[c]} points): larger than "
             f"{100 * MAX_OBJECT_SIZE:.0f} cm, no graspable object" for c in order if size[c] > MAX_OBJECT_SIZE]
    objects = tuple(int(c) for c in order if size[c] <= MAX_OBJECT_SIZE)
    if not objects:
        raise SceneError(f"no object on the table: {int(above.sum())} points stand above it, in no group of "
                         f"{MIN_OBJECT_POINTS} connected points up to {100 * MAX_OBJECT_SIZE:.0f} cm across")
    return FrameSegmentation(points, pixels, table, components, objects, tuple(notes), depth.shape)
