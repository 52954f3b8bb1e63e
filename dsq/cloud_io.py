"""Point clouds from users' files: reading PLY, PCD, XYZ and NPY, and rejecting bad input.

Every failure is a :class:`CloudError` (a ``ValueError``) whose message is one line that
names the file and the problem, so a command can print it and exit non-zero (DESIGN.md §6).

| extension | content read | library |
| --- | --- | --- |
| ``.ply`` | ``vertex`` x y z, ASCII or binary; a mesh PLY gives its vertices | trimesh |
| ``.pcd`` | x y z fields, ASCII, binary or binary_compressed | open3d |
| ``.xyz`` | whitespace-separated text, 3 or more columns, x y z first, ``#`` comments | numpy |
| ``.npy`` | (n, 3) or (n, >= 3) numeric array (x y z first), or fields x, y, z | numpy |
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from dsq.atomic import atomic_file

#: Supported file extensions (lower case), in the order error messages list them.
SUPPORTED_EXTENSIONS: tuple[str, ...] = (".ply", ".pcd", ".xyz", ".npy")


class CloudError(ValueError):
    """A point cloud that cannot be used; the message is one line naming file and problem."""


def _fail(source: str | Path | None, problem: str) -> CloudError:
    name = "point cloud" if source is None else str(source)
    return CloudError(f"{name}: {problem}".replace("\r", " ").replace("\n", " "))


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


# --------------------------------------------------------------------------- readers


def _read_ply(path: Path) -> np.ndarray:
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type="ply", process=False)
    except Exception as exc:  # trimesh raises assorted types for malformed files
        raise _fail(path, f"unreadable PLY ({_short(exc)})") from exc
    vertices = getattr(loaded, "vertices", None)
    if vertices is None:  # a PLY without vertices loads as an empty Scene
        return np.zeros((0, 3))
    return np.asarray(vertices, dtype=np.float64).reshape(-1, 3)


def _pcd_header(path: Path) -> dict[str, list[str]]:
    """The PCD header as keyword → tokens, up to and including DATA; {} if not a PCD."""
    header: dict[str, list[str]] = {}
    with open(path, "rb") as handle:
        for _ in range(64):
            raw = handle.readline()
            if not raw:
                break
            line = raw.decode("ascii", errors="replace").strip()
            if not line or line.startswith("#"):
                continue
            key, *values = line.split()
            header[key.upper()] = values
            if key.upper() == "DATA":
                break
    return header if "DATA" in header and "FIELDS" in header else {}


def _read_pcd(path: Path) -> np.ndarray:
    import open3d as o3d

    header = _pcd_header(path)
    if not header:
        raise _fail(path, "unreadable PCD (no FIELDS/DATA header)")
    fields = [f.lower() for f in header["FIELDS"]]
    if not {"x", "y", "z"} <= set(fields):
        raise _fail(path, f"PCD has no x y z fields (fields: {' '.join(fields)})")
    try:
        declared = int(header.get("POINTS", ["-1"])[0])
    except ValueError:
        declared = -1
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.io.read_point_cloud(
            str(path), format="pcd", remove_nan_points=False, remove_infinite_points=False
        )
    points = np.asarray(cloud.points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0 and declared != 0:
        raise _fail(path, "unreadable PCD (truncated or corrupt data)")
    return points


def _read_xyz(path: Path) -> np.ndarray:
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
    try:
        points = _READERS[suffix](path)
    except CloudError:
        raise
    except OSError as exc:
        raise _fail(path, f"cannot read ({_short(exc)})") from exc
    return np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- validation


def validate_cloud(
    points: np.ndarray,
    min_points: int = 50,
    max_extent: float = 5.0,
    source: str | Path | None = None,
) -> np.ndarray:
    """Check a cloud ``points`` (n, 3) for use as one object's scan, in metres.

    Rejects, with a :class:`CloudError` naming ``source``: a wrong shape, an empty cloud,
    NaN or infinite coordinates (with their count), fewer than ``min_points`` points, all
    points at one location, and an axis-aligned extent over ``max_extent`` m (millimetres
    taken for metres). Returns the points as (n, 3) float64.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise _fail(source, f"points have shape {points.shape}; expected (n, 3)")
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        raise _fail(source, "empty point cloud (0 points)")
    bad = int(np.count_nonzero(~np.all(np.isfinite(points), axis=1)))
    if bad:
        raise _fail(source, f"{bad} of {n} points have NaN or infinite coordinates")
    if n < min_points:
        raise _fail(source, f"only {n} points; at least {min_points} are needed")
    extent = float(np.ptp(points, axis=0).max())
    if extent == 0.0:
        raise _fail(source, f"all {n} points are at the same location")
    if extent > max_extent:
        raise _fail(
            source,
            f"cloud extent {extent:.4g} exceeds the {max_extent:g} m limit; looks like millimetres; convert to metres",
        )
    return np.ascontiguousarray(points)


def load_cloud(
    path: str | Path, min_points: int = 50, max_extent: float = 5.0
) -> np.ndarray:
    """:func:`read_cloud` then :func:`validate_cloud`: (n, 3) float64 metres, or CloudError."""
    return validate_cloud(read_cloud(path), min_points=min_points, max_extent=max_extent, source=path)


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
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(header.encode("ascii"))
            handle.write(body.tobytes())
