"""Point clouds from users' files: reading PLY, PCD, XYZ and NPY, removing outliers, and
rejecting bad input.

Every failure is a :class:`CloudError` (a :class:`~dsq.errors.DsqError`) whose message is one line that
names the file and the problem, so a command can print it and exit non-zero (DESIGN.md §6).
:func:`load_cloud` = :func:`read_cloud` → basic checks → optionally :func:`remove_outliers`
→ :func:`validate_cloud` (extent, points on a line); :func:`prepare_cloud` does the same on
points already read and also reports how many outliers it removed.

| extension | content read | library |
| --- | --- | --- |
| ``.ply`` | ``vertex`` x y z, ASCII or binary; a mesh PLY gives its vertices | numpy (:mod:`dsq.cloud.ply`); trimesh for other layouts |
| ``.pcd`` | x y z fields, ASCII, binary or binary_compressed | open3d |
| ``.xyz`` | whitespace-separated text, 3 or more columns, x y z first, ``#`` comments | numpy |
| ``.npy`` | (n, 3) or (n, >= 3) numeric array (x y z first), or fields x, y, z | numpy |
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsq.atomic import atomic_file
from dsq.cloud.ply import read_ply_vertices
from dsq.errors import DsqError
from dsq.input_limits import (
    MAX_CLOUD_BYTES,
    MAX_CLOUD_POINTS,
    InputSizeError,
    check_npy_size,
    check_ply_size,
    count_lines,
    ply_layout,
)

#: Supported file extensions (lower case), in the order error messages list them.
SUPPORTED_EXTENSIONS: tuple[str, ...] = (".ply", ".pcd", ".xyz", ".npy")


class CloudError(DsqError):
    """A point cloud that cannot be used; the message is one line naming file and problem."""


def _fail(source: str | Path | None, problem: str) -> CloudError:
    name = "point cloud" if source is None else str(source)
    return CloudError(f"{name}: {problem}".replace("\r", " ").replace("\n", " "))


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# --------------------------------------------------------------------------- readers


def _read_ply(path: Path) -> np.ndarray:
    layout = ply_layout(path)  # read once: the size checks and the reader work from it
    if layout is None:
        raise _fail(path, "not a PLY file (no 'ply' ... 'end_header' header)")
    declared = check_ply_size(path, "vertex", MAX_CLOUD_POINTS, "points", layout)
    if layout.format == "ascii" and count_lines(path, layout.header_bytes) < declared:
        raise _fail(path, f"truncated PLY (declares {declared:,} points, holds fewer lines)")
    try:
        vertices = read_ply_vertices(path, layout)
    except ValueError as exc:
        raise _fail(path, f"unreadable PLY ({_short(exc)})") from exc
    if vertices is not None:
        return vertices
    import trimesh  # only for layouts read_ply_vertices leaves to it: its import costs 0.4 s

    try:
        loaded = trimesh.load(str(path), file_type="ply", process=False)
    except Exception as exc:  # trimesh raises assorted types for malformed files
        raise _fail(path, f"unreadable PLY ({_short(exc)})") from exc
    vertices = getattr(loaded, "vertices", None)
    if vertices is None:  # a PLY without vertices loads as an empty Scene
        return np.zeros((0, 3))
    return np.asarray(vertices, dtype=np.float64).reshape(-1, 3)


def _pcd_header(path: Path) -> dict[str, list[str]]:
    """The PCD header as keyword → tokens, up to and including DATA; {} if not a PCD. The
    key ``_LENGTH`` holds the header's length in bytes."""
    header: dict[str, list[str]] = {}
    with open(path, "rb") as handle:
        for _ in range(64):
            raw = handle.readline(4096)
            if not raw:
                break
            line = raw.decode("ascii", errors="replace").strip()
            if not line or line.startswith("#"):
                continue
            key, *values = line.split()
            header[key.upper()] = values
            if key.upper() == "DATA":
                header["_LENGTH"] = [str(handle.tell())]
                break
    return header if "DATA" in header and "FIELDS" in header else {}


def _pcd_declared(path: Path, header: dict[str, list[str]]) -> int:
    """The points a PCD header declares, checked against the limit and the file's size."""
    try:
        declared = int(header["POINTS"][0]) if "POINTS" in header else \
            int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
        sizes = [int(v) for v in header.get("SIZE", [])]
        counts = [int(v) for v in header.get("COUNT", ["1"] * len(sizes))]
    except (KeyError, IndexError, ValueError):
        raise _fail(path, "unreadable PCD (POINTS, WIDTH/HEIGHT, SIZE or COUNT malformed)") from None
    if declared < 0:
        raise _fail(path, f"unreadable PCD (declares {declared} points)")
    if declared > MAX_CLOUD_POINTS:
        raise _fail(path, f"declares {declared:,} points; at most {MAX_CLOUD_POINTS:,} are read "
                          "(downsample it first, e.g. with open3d's voxel_down_sample)")
    start, total = int(header["_LENGTH"][0]), path.stat().st_size
    point_bytes = sum(a * b for a, b in zip(sizes, counts))
    kind = header["DATA"][0].lower() if header["DATA"] else ""
    if kind == "ascii":
        held = count_lines(path, start)
        if held < declared and not (held == declared - 1 and total > start):  # no final newline
            raise _fail(path, f"truncated PCD (declares {declared:,} points, holds {held:,} lines)")
    elif kind == "binary" and total - start < declared * point_bytes:
        raise _fail(path, f"truncated PCD ({total - start:,} data bytes; {declared:,} points need "
                          f"{declared * point_bytes:,})")
    elif kind == "binary_compressed":
        with open(path, "rb") as handle:
            handle.seek(start)
            sizes_raw = handle.read(8)
        if len(sizes_raw) < 8:
            raise _fail(path, "truncated PCD (no compressed block)")
        packed, unpacked = (int(v) for v in np.frombuffer(sizes_raw, "<u4"))
        if unpacked != declared * point_bytes or packed > total - start - 8:
            raise _fail(path, f"truncated or corrupt PCD (compressed block of {packed:,} bytes for "
                              f"{unpacked:,}; {declared:,} points need {declared * point_bytes:,})")
    return declared


def pcd_viewpoint(path: str | Path) -> np.ndarray | None:
    """The sensor position (3,) of a PCD file's ``VIEWPOINT tx ty tz qw qx qy qz`` header line,
    or None when the file is not a PCD or has no such line; :class:`CloudError` if malformed."""
    path = Path(path)
    if path.suffix.lower() != ".pcd" or not path.is_file():
        return None
    values = _pcd_header(path).get("VIEWPOINT")
    if values is None:
        return None
    try:
        numbers = np.array([float(v) for v in values], dtype=np.float64)
    except ValueError:
        numbers = np.array([])
    if numbers.shape != (7,) or not np.all(np.isfinite(numbers)):
        raise _fail(path, f"malformed PCD VIEWPOINT {' '.join(values)!r}; expected tx ty tz qw qx qy qz")
    return numbers[:3]


def _read_pcd(path: Path) -> np.ndarray:
    header = _pcd_header(path)
    if not header:
        raise _fail(path, "unreadable PCD (no FIELDS/DATA header)")
    fields = [f.lower() for f in header["FIELDS"]]
    if not {"x", "y", "z"} <= set(fields):
        raise _fail(path, f"PCD has no x y z fields (fields: {' '.join(fields)})")
    declared = _pcd_declared(path, header)
    import open3d as o3d  # after the header's checks: a bad file is refused before open3d loads

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.io.read_point_cloud(
            str(path), format="pcd", remove_nan_points=False, remove_infinite_points=False
        )
    points = np.asarray(cloud.points, dtype=np.float64).reshape(-1, 3)
    if len(points) != declared:
        raise _fail(path, f"unreadable PCD (declares {declared:,} points, {len(points):,} read: truncated or corrupt)")
    return points


def _read_xyz(path: Path) -> np.ndarray:
    lines = count_lines(path)
    if lines > MAX_CLOUD_POINTS:
        raise _fail(path, f"holds {lines:,} lines; at most {MAX_CLOUD_POINTS:,} points are read "
                          "(downsample it first, e.g. with open3d's voxel_down_sample)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data" for an empty file
            data = np.loadtxt(path, dtype=np.float64, comments="#", ndmin=2)
    except Exception as exc:
        raise _fail(path, f"unreadable XYZ text, expected whitespace-separated x y z columns ({_short(exc)})") from exc
    if data.size == 0:
        return np.zeros((0, 3))
    if data.shape[1] < 3:
        raise _fail(path, f"XYZ text has {data.shape[1]} columns; x y z needs at least 3")
    return data[:, :3]


def _read_npy(path: Path) -> np.ndarray:
    with open(path, "rb") as handle:
        if handle.read(6) != b"\x93NUMPY":
            raise _fail(path, "unreadable NPY (no NumPy file signature)")
    check_npy_size(path, MAX_CLOUD_POINTS)
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise _fail(path, "unreadable NPY (holds pickled Python objects, not numbers)") from exc
        raise _fail(path, f"unreadable NPY ({_short(exc)})") from exc
    except Exception as exc:
        raise _fail(path, f"unreadable NPY ({_short(exc)})") from exc
    if not isinstance(data, np.ndarray):
        raise _fail(path, "NPY file does not hold a single array")
    if data.dtype.names is not None:
        if not {"x", "y", "z"} <= set(data.dtype.names):
            raise _fail(path, f"NPY record array has no x y z fields (fields: {' '.join(data.dtype.names)})")
        data = np.stack([data["x"], data["y"], data["z"]], axis=-1).reshape(-1, 3)
    if data.ndim != 2 or data.shape[1] < 3:
        raise _fail(path, f"NPY array has shape {data.shape}; expected (n, 3) or (n, >= 3)")
    if not (np.issubdtype(data.dtype, np.floating) or np.issubdtype(data.dtype, np.integer)):
        raise _fail(path, f"NPY array has non-numeric dtype {data.dtype}")
    return np.asarray(data[:, :3], dtype=np.float64)


_READERS: dict[str, Callable[[Path], np.ndarray]] = {
    ".ply": _read_ply,
    ".pcd": _read_pcd,
    ".xyz": _read_xyz,
    ".npy": _read_npy,
}


def read_cloud(path: str | Path) -> np.ndarray:
    """Read the points of a PLY, PCD, XYZ or NPY file (by extension, any case).

    Returns ``points`` (n, 3) float64, unvalidated (n may be 0; values may be non-finite;
    see :func:`validate_cloud`). Raises :class:`CloudError` for a missing or unreadable file
    or an unsupported extension.
    """
    path = Path(path)
    if not path.exists():
        raise _fail(path, "no such file")
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        shown = f"'{path.suffix}'" if path.suffix else "none"
        raise _fail(
            path, f"unsupported point-cloud format (extension {shown}; supported: {', '.join(SUPPORTED_EXTENSIONS)})"
        )
    if path.is_dir():
        raise _fail(path, "is a directory, not a point-cloud file")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise _fail(path, f"cannot read ({_short(exc)})") from exc
    if size == 0:
        raise _fail(path, "file is empty (0 bytes)")
    if size > MAX_CLOUD_BYTES:
        raise _fail(path, f"{size >> 20} MiB; point-cloud files of at most {MAX_CLOUD_BYTES >> 20} MiB "
                          f"({MAX_CLOUD_POINTS:,} points) are read")
    try:
        points = _READERS[suffix](path)
    except CloudError:
        raise
    except InputSizeError as exc:
        raise CloudError(str(exc)) from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({_short(exc)})") from exc
    return np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- validation

#: A cloud whose points span less than this (metres) across their main direction is refused
#: as a line. Measured as the 5th–95th percentile range along the second principal axis: the
#: smallest objects dsq is built for are about 2 cm across (the narrowest view of any synth
#: object spans ≥ 2.2 cm there), while a line scanned with the camera's axial noise
#: (σ = 1.2 mm at 0.5 m, 1.5 mm at 0.8 m) spreads 3.3σ ≈ 4–5 mm in that range. 5 mm refuses such lines and
#: still takes a pen (a visible width of 8 mm spans 7 mm). The 5–95 range, not the full range,
#: so that a few stray points or Gaussian noise tails do not widen a line into a strip.
MIN_SPREAD: float = 0.005

#: The percentiles bounding the "bulk" of a cloud (per axis) in the extent and spread checks.
BULK_PERCENTILES: tuple[float, float] = (5.0, 95.0)

#: Defaults of :func:`remove_outliers` (see there for what each one does).
OUTLIER_NEIGHBOURS: int = 20
OUTLIER_STD_RATIO: float = 5.0
OUTLIER_FAR_FACTOR: float = 10.0
OUTLIER_GAP_FACTOR: float = 0.5
OUTLIER_MIN_CLUSTER: float = 0.005

# The smallest object size (metres) that a millimetre cloud's size / 1000 may give for the
# extent check to call it millimetres (the largest is the extent limit itself).
_MM_MIN_OBJECT = 0.01


def check_points(points: np.ndarray, min_points: int = 50, source: str | Path | None = None) -> np.ndarray:
    """The cheap checks of ``points`` (n, 3): shape, emptiness, finiteness and count (at least
    ``min_points``); returns them as (n, 3) float64 (contiguous), or :class:`CloudError`."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise _fail(source, f"points have shape {points.shape}; expected (n, 3)")
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        raise _fail(source, "empty point cloud (0 points)")
    bad = int(np.count_nonzero(~np.all(np.isfinite(points), axis=1)))
    if bad:
        raise _fail(source, f"{bad} of {n} points have NaN or infinite coordinates")
    if n < min_points:
        raise _fail(source, f"only {n} points; at least {min_points} are needed")
    return points


def _check_extent(points: np.ndarray, max_extent: float, source: str | Path | None) -> None:
    """Refuse an axis-aligned extent over ``max_extent``, saying whether far outliers or
    millimetres (or neither) explain it."""
    n = len(points)
    extent = float(np.ptp(points, axis=0).max())
    if extent == 0.0:
        raise _fail(source, f"all {n} points are at the same location")
    if extent < _MM_MIN_OBJECT / 2:
        raise _fail(source, f"cloud extent {extent:.3g} m: smaller than any object dsq is built for "
                            f"(1 cm or more); dsq reads metres: is the cloud in kilometres "
                            f"(in metres it would be {1000 * extent:.3g} m across)?")
    if extent <= max_extent:
        return
    lo, hi = np.percentile(points, BULK_PERCENTILES, axis=0)
    bulk = float((hi - lo).max())
    if bulk <= max_extent:
        # The bulk fits: a few far points make the extent. "Far" = more than one bulk extent
        # outside the bulk's box, so that the surface's own edge points are not counted.
        margin = max(bulk, 1e-9)
        outside = np.maximum(lo - margin - points, 0.0) + np.maximum(points - hi - margin, 0.0)
        far = np.any(outside > 0.0, axis=1)
        distance = float(np.linalg.norm(points - np.median(points, axis=0), axis=1)[far].max(initial=0.0))
        raise _fail(
            source,
            f"cloud extent {extent:.4g} m exceeds the {max_extent:g} m limit only because of {int(far.sum())} of {n} "
            f"far points (up to {distance:.3g} m from the centre; the 5th-95th percentiles span {bulk:.3g} m): "
            "they look like outliers; remove outliers or crop the scan to the object",
        )
    mm = _MM_MIN_OBJECT <= bulk / 1000.0 <= max_extent
    cm = _MM_MIN_OBJECT <= bulk / 100.0 <= 1.0
    if mm:
        other = f" or centimetres (then {bulk / 100.0:.3g} m)" if cm else ""
        raise _fail(
            source,
            f"cloud extent {extent:.4g} exceeds the {max_extent:g} m limit; dsq reads metres: looks like millimetres "
            f"(then {bulk / 1000.0:.3g} m across){other}; convert to metres",
        )
    hint = f"; or, if it is in centimetres (then {bulk / 100.0:.3g} m across), convert it to metres" if cm else ""
    raise _fail(
        source,
        f"cloud extent {extent:.4g} m exceeds the {max_extent:g} m limit (the 5th-95th percentiles span {bulk:.4g} m); "
        f"a single object's scan is needed: crop the scan to the object{hint}",
    )


def _check_spread(points: np.ndarray, source: str | Path | None) -> None:
    """Refuse a cloud whose points lie on a line (spread under :data:`MIN_SPREAD` across it).

    A flat patch (third direction ≈ 0) is a legitimate view of a box face and passes."""
    centre = np.median(points, axis=0)
    distance = np.linalg.norm(points - centre, axis=1)
    # Axes from the 90 % of points nearest the median point, so a few strays cannot tilt them.
    core = points[distance <= np.percentile(distance, 90.0)]
    centred = core - core.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)  # ascending eigenvalues
    lo, hi = np.percentile(centred @ vectors[:, 1], BULK_PERCENTILES)
    spread = float(hi - lo)
    if spread < MIN_SPREAD:
        raise _fail(
            source,
            f"points lie on a line (spread {1000.0 * spread:.2g} mm across it, {1000.0 * MIN_SPREAD:g} mm needed); "
            "a single object's surface is needed",
        )


def validate_cloud(
    points: np.ndarray,
    min_points: int = 50,
    max_extent: float = 5.0,
    source: str | Path | None = None,
) -> np.ndarray:
    """Check a cloud ``points`` (n, 3) for use as one object's scan, in metres.

    Rejects, with a one-line :class:`CloudError` naming ``source``: a wrong shape, an empty
    cloud, NaN or infinite coordinates (with their count), fewer than ``min_points`` points,
    all points at one location, an axis-aligned extent over ``max_extent`` m, and points on a
    line (the 5th–95th percentile range along the second principal axis under
    :data:`MIN_SPREAD`; planar clouds pass). An extent over the limit is explained as far
    outliers when the 5th–95th percentile box of the points fits the limit, as millimetres when
    that box's size / 1000 is a plausible object size (1 cm up to the limit), and otherwise as
    a scan of more than one object. Far outliers are better removed *before* this check
    (``load_cloud(..., remove_outliers=True)``, :func:`prepare_cloud`). Returns the points as
    (n, 3) float64.
    """
    points = check_points(points, min_points, source)
    _check_extent(points, max_extent, source)
    _check_spread(points, source)
    return points


# --------------------------------------------------------------------------- outliers


def _far_detached(
    points: np.ndarray, far_factor: float, gap_factor: float, min_cluster: float
) -> np.ndarray:
    """Mask (n,) of the points in clusters detached from the cloud's main cluster that either
    lie wholly beyond ``far_factor`` robust radii or hold under ``min_cluster`` of the points.

    Robust radius s = the median distance from the coordinate-wise median point (unaffected by
    up to half the points being outliers). Clusters: connected components of the occupied
    voxels of size v = ``gap_factor`` · s (26-neighbourhood): points closer than v are always
    joined, points over 2√3 v apart never directly. A self-occluded view of one object often
    comes in pieces (the two ends of a torus arc, a mug's handle); those pieces are near and
    large, and kept.
    A far part that is *attached* (a cone's tip, a hammer's handle: up to ~10 s in the
    synthetic objects' views) is kept too.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    centre = np.median(points, axis=0)
    radius = np.linalg.norm(points - centre, axis=1)
    scale = float(np.median(radius))
    if scale == 0.0:  # half the points or more coincide: no scale to judge by
        return np.zeros(n, dtype=bool)
    # Clipped before the integer cast: beyond ±1e15 voxels every point is far and alone anyway.
    scaled = np.clip((points - centre) / (gap_factor * scale), -1e15, 1e15)
    cells, inverse = np.unique(np.floor(scaled).astype(np.int64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    # 26-neighbour voxels have centres at most √3 cells apart.
    pairs = cKDTree(cells.astype(np.float64)).query_pairs(np.sqrt(3.0) + 1e-6, output_type="ndarray")
    m = len(cells)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, cell_label = connected_components(graph, directed=False)
    label = cell_label[inverse]
    sizes = np.bincount(label)
    main = int(np.argmax(sizes))
    nearest = np.full(len(sizes), np.inf)
    np.minimum.at(nearest, label, radius)
    drop = (nearest > far_factor * scale) | (sizes < min_cluster * n)
    drop[main] = False
    return drop[label]


def _statistical_keep(points: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """Mask (n,) of the points open3d's statistical filter keeps (mean distance to the
    ``neighbours`` nearest points within mean + ``std_ratio`` · std of all such distances).

    open3d's ``remove_statistical_outlier`` step by step, in its order of operations, on
    scipy's cKDTree (already loaded by the first step): importing open3d costs 0.5–0.9 s, with
    the web-visualiser packages it pulls in more, of the command's 2 s start-up budget. The
    ``neighbours`` nearest points count the point itself; a point's mean is the sum of its
    sorted distances from the nearest, over ``neighbours``; the cloud's mean sums the positive
    means in point order over all n, the std (n − 1) the squared deviations of the positive
    ones; kept: a positive mean under the threshold. The same floating-point operations in the
    same order keep the same points (``tests/test_cloud_outliers.py`` compares it with open3d).
    """
    from scipy.spatial import cKDTree

    n = len(points)
    distance, _ = cKDTree(points).query(points, k=neighbours)
    distance = np.asarray(distance, dtype=np.float64).reshape(n, neighbours)
    total = distance[:, 0].copy()
    for column in range(1, neighbours):  # left to right, as std::accumulate adds (not pairwise)
        total += distance[:, column]
    mean = total / neighbours
    positive = mean > 0.0
    if not positive.any():
        return positive
    cloud_mean = float(np.cumsum(mean[positive])[-1]) / n  # cumsum: one running sum, in order
    deviation = mean[positive] - cloud_mean
    std = float(np.sqrt(float(np.cumsum(deviation * deviation)[-1]) / (n - 1)))
    return positive & (mean < cloud_mean + std_ratio * std)


def outlier_mask(
    points: np.ndarray,
    *,
    neighbours: int = OUTLIER_NEIGHBOURS,
    std_ratio: float = OUTLIER_STD_RATIO,
    far_factor: float = OUTLIER_FAR_FACTOR,
    gap_factor: float = OUTLIER_GAP_FACTOR,
    min_cluster: float = OUTLIER_MIN_CLUSTER,
) -> np.ndarray:
    """Mask (n,) bool, True for the outliers of ``points`` (n, 3); see :func:`remove_outliers`."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points have shape {points.shape}; expected (n, 3)")
    if not np.isfinite(points).all():
        raise ValueError("points have NaN or infinite coordinates; validate the cloud first")
    n = len(points)
    outlier = np.zeros(n, dtype=bool)
    if n < 3:
        return outlier
    outlier = _far_detached(points, far_factor, gap_factor, min_cluster)
    rest = np.flatnonzero(~outlier)
    # After the far clusters are gone, so that they do not inflate the filter's std.
    k = min(neighbours, len(rest) - 1)
    if k >= 1 and np.ptp(points[rest], axis=0).max() > 0.0:
        outlier[rest[~_statistical_keep(points[rest], k, std_ratio)]] = True
    return outlier


def remove_outliers(
    points: np.ndarray,
    *,
    neighbours: int = OUTLIER_NEIGHBOURS,
    std_ratio: float = OUTLIER_STD_RATIO,
    far_factor: float = OUTLIER_FAR_FACTOR,
    gap_factor: float = OUTLIER_GAP_FACTOR,
    min_cluster: float = OUTLIER_MIN_CLUSTER,
) -> tuple[np.ndarray, int]:
    """Remove outliers from ``points`` (n, 3) (finite, metres); deterministic.

    Returns ``(kept, removed)``: the kept points (m, 3) float64 in their input order and the
    number removed, n − m. Two steps:

    1. *Far, detached clusters.* With s the median distance of the points from their
       coordinate-wise median (a robust radius: up to half the points may be outliers), the
       points are grouped into clusters (connected occupied voxels of size ``gap_factor`` · s,
       so gaps under that are always bridged). Every cluster but the largest is removed when its
       nearest point is more than ``far_factor`` · s from the median, or when it holds fewer
       than ``min_cluster`` · n points (isolated specks). Parts of the object that a
       self-occluded view shows detached (a mug's handle) are near and large, and kept; so is
       any far part attached to the object (a hammer's handle). This step is what catches many
       outliers (e.g. 20 % spread over metres around a 10 cm object), which inflate the
       statistics of step 2 until it keeps them.
    2. *Statistical.* open3d's ``remove_statistical_outlier(neighbours, std_ratio)`` on the
       rest (computed as open3d computes it, on scipy's cKDTree: :func:`_statistical_keep`): a
       point goes when its mean distance to its ``neighbours`` nearest points exceeds the mean
       of that distance over the cloud by ``std_ratio`` standard deviations. Over 192
       clean rendered views of the synthetic objects, 20 / 5.0 removes 0.4 % on average (at
       most 1.5 %: sparse grazing-angle and edge points); 20 / 2.0 would remove about 5 % and
       20 / 4.0 up to 3 %. Step 1 alone removes at most 0.4 % there (sparse grazing strips).

    Raises ``ValueError`` for a wrong shape or non-finite coordinates (:func:`validate_cloud`
    explains those to users; :func:`prepare_cloud` runs the checks in that order).
    """
    points = np.asarray(points, dtype=np.float64)
    outlier = outlier_mask(
        points, neighbours=neighbours, std_ratio=std_ratio, far_factor=far_factor,
        gap_factor=gap_factor, min_cluster=min_cluster,
    )
    return np.ascontiguousarray(points[~outlier]), int(outlier.sum())


@dataclass(frozen=True)
class PreparedCloud:
    """A validated cloud: ``points`` (m, 3) float64 metres, ``removed`` the number of outliers
    taken out of the ``read`` points that came in (0 when outliers were kept)."""

    points: np.ndarray
    removed: int
    read: int


def prepare_cloud(
    points: np.ndarray,
    *,
    source: str | Path | None = None,
    min_points: int = 50,
    max_extent: float = 5.0,
    remove_outliers: bool = False,
) -> PreparedCloud:
    """Check ``points`` (n, 3) and, if ``remove_outliers``, remove outliers before the
    geometric checks, so that a few far points do not get a usable scan refused.

    Order: shape / NaN / count checks (:class:`CloudError`), then :func:`remove_outliers`
    with its defaults, then :func:`validate_cloud` on what is left (an error then says how many
    points were removed).
    """
    checked = check_points(points, min_points, source)
    kept, removed = (_remove_outliers(checked) if remove_outliers else (checked, 0))
    try:
        valid = validate_cloud(kept, min_points=min_points, max_extent=max_extent, source=source)
    except CloudError as exc:
        if not removed:
            raise
        raise CloudError(f"{exc} (after removing {removed} of {len(checked)} points as outliers)") from exc
    return PreparedCloud(valid, removed, len(checked))


_remove_outliers = remove_outliers  # the name prepare_cloud's flag shadows


def load_cloud(
    path: str | Path, min_points: int = 50, max_extent: float = 5.0, remove_outliers: bool = False
) -> np.ndarray:
    """:func:`read_cloud` then :func:`prepare_cloud`: (n, 3) float64 metres, or CloudError.

    ``remove_outliers=False`` (the default, as before) validates the points as read; ``True``
    removes outliers (:func:`remove_outliers`) between the basic checks (shape, NaN, count) and
    the geometric ones (extent, line), so a scan with far outliers is cleaned rather than
    refused. Use :func:`prepare_cloud` on :func:`read_cloud`'s points to also learn how many
    points were removed.
    """
    return prepare_cloud(
        read_cloud(path), source=path, min_points=min_points, max_extent=max_extent,
        remove_outliers=remove_outliers,
    ).points


# --------------------------------------------------------------------------- writing


def write_cloud_ply(path: str | Path, points: np.ndarray) -> None:
    """Write ``points`` (n, 3) atomically as a binary little-endian PLY with float32
    ``vertex`` x y z (write-then-rename via :func:`dsq.atomic.atomic_file`)."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points have shape {points.shape}; expected (n, 3)")
    body = np.ascontiguousarray(points, dtype="<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(body)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with atomic_file(path) as tmp, open(tmp, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(body.tobytes())
