"""Depth frames from users' files, in metres, and their checks.

| extension | content | unit (``scale`` default) | library |
| --- | --- | --- | --- |
| ``.png`` | one 16-bit channel | millimetres (0.001 m) | Pillow |
| ``.npy`` | an (H, W) numeric array | metres (1) | numpy |
| ``.npz`` | key ``depth``, or its single array | metres (1) | numpy |
| ``.pcd`` | an organised cloud (``HEIGHT`` > 1) in the camera's frame: depth = z | metres (1) | open3d |

A pixel whose depth is 0, negative, NaN or infinite has no return; :func:`read_depth` writes
0 there. Every failure is a :class:`FrameError`, one line naming the file. Sizes are checked
from the headers before any pixel is read (:data:`MAX_DEPTH_PIXELS`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import IO

import numpy as np

from dsq.errors import DsqError
from dsq.render.camera import Intrinsics

__all__ = [
    "DEPTH_SUFFIXES",
    "MAX_DEPTH_PIXELS",
    "MAX_PLAUSIBLE_DEPTH",
    "FrameError",
    "check_depth",
    "read_depth",
    "valid_pixels",
]

#: Supported depth-frame extensions (lower case), in the order messages list them.
DEPTH_SUFFIXES: tuple[str, ...] = (".png", ".npy", ".npz", ".pcd")
#: Pixels of the largest frame read: 4096 × 4096, above every depth camera's resolution
#: (Zivid 2: 1944 × 1200; Azure Kinect WFOV: 1024 × 1024).
MAX_DEPTH_PIXELS = 4096 * 4096
#: A frame whose median valid depth (m) is beyond this is in another unit: depth cameras
#: used for grasping see to 5–10 m at most.
MAX_PLAUSIBLE_DEPTH = 20.0
#: Metres per unit of each format when ``scale`` is not given.
DEFAULT_SCALE = {".png": 0.001, ".npy": 1.0, ".npz": 1.0, ".pcd": 1.0}


class FrameError(DsqError):
    """A depth frame that cannot be used; the message is one line naming the file."""


def _fail(source: str | Path | None, problem: str) -> FrameError:
    name = "depth frame" if source is None else str(source)
    return FrameError(f"{name}: {problem}".replace("\r", " ").replace("\n", " "))


def _short(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def _check_size(path: Path, shape: tuple[int, ...]) -> None:
    if int(np.prod(shape, dtype=np.int64)) > MAX_DEPTH_PIXELS:
        raise _fail(path, f"{' × '.join(map(str, shape))} pixels; frames of at most {MAX_DEPTH_PIXELS:,} "
                          "pixels are read")


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            _check_size(path, (image.height, image.width))
            if image.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise _fail(path, f"PNG mode {image.mode} is not a single 16-bit channel; a depth PNG holds "
                                  "one 16-bit channel (millimetres by default)")
            return np.asarray(image)
    except Image.DecompressionBombError:
        raise _fail(path, f"PNG is larger than {MAX_DEPTH_PIXELS:,} pixels") from None
    except UnidentifiedImageError:
        raise _fail(path, "unreadable PNG (not an image Pillow can open)") from None
    except (SyntaxError, ValueError, EOFError, OSError) as exc:  # Pillow's errors for corrupt or cut files
        raise _fail(path, f"unreadable PNG ({_short(exc)})") from None


def _npy_shape(handle: IO[bytes], path: Path) -> tuple[int, ...]:
    """The shape in the header of the .npy stream ``handle`` (left at the data)."""
    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _, _ = np.lib.format.read_array_header_1_0(handle)
        else:
            shape, _, _ = np.lib.format.read_array_header_2_0(handle)
    except ValueError as exc:
        raise _fail(path, f"unreadable NPY header ({_short(exc)})") from None
    return tuple(shape)


def _load_array(handle: IO[bytes], path: Path) -> np.ndarray:
    handle.seek(0)
    shape = _npy_shape(handle, path)
    if len(shape) != 2:
        raise _fail(path, f"array has shape {shape}; a depth frame is (height, width)")
    _check_size(path, shape)
    handle.seek(0)
    try:
        return np.lib.format.read_array(handle, allow_pickle=False)
    except ValueError as exc:
        what = "pickled Python objects, not numbers" if "allow_pickle" in str(exc) else _short(exc)
        raise _fail(path, f"unreadable array ({what})") from None


def _read_npy(path: Path) -> np.ndarray:
    with open(path, "rb") as handle:
        return _load_array(handle, path)


def _read_npz(path: Path) -> np.ndarray:
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise _fail(path, "unreadable NPZ (not a zip archive)") from None
    with archive:
        names = [n[:-4] for n in archive.namelist() if n.endswith(".npy")]
        if "depth" in names:
            key = "depth"
        elif len(names) == 1:
            key = names[0]
        else:
            raise _fail(path, f"NPZ holds {len(names)} arrays ({', '.join(names) or 'none'}) and none named "
                              "'depth'; name the depth array 'depth'")
        with archive.open(key + ".npy") as member:  # seekable, so the header is read first
            return _load_array(member, path)


def _pcd_size(path: Path) -> tuple[int, int]:
    """``(HEIGHT, WIDTH)`` of a PCD file's header."""
    values: dict[str, list[str]] = {}
    with open(path, "rb") as handle:
        for _ in range(64):
            line = handle.readline(4096).decode("ascii", errors="replace").strip()
            if line and not line.startswith("#"):
                key, *rest = line.split()
                values[key.upper()] = rest
                if key.upper() == "DATA":
                    break
    try:
        height, width = int(values["HEIGHT"][0]), int(values["WIDTH"][0])
    except (KeyError, IndexError, ValueError):
        raise _fail(path, "unreadable PCD (no WIDTH and HEIGHT in its header)") from None
    return height, width


def _read_pcd(path: Path) -> np.ndarray:
    from dsq.cloud.io import read_cloud

    height, width = _pcd_size(path)
    if height <= 1:
        raise _fail(path, f"an unorganised PCD (WIDTH {width}, HEIGHT {height}); a depth frame needs an organised "
                          "cloud, HEIGHT rows of WIDTH points")
    _check_size(path, (height, width))
    points = read_cloud(path)  # the header's checks, then open3d, NaN points kept in place
    if len(points) != height * width:
        raise _fail(path, f"holds {len(points):,} points, not WIDTH × HEIGHT = {width * height:,}")
    return points[:, 2].reshape(height, width)


_READERS = {".png": _read_png, ".npy": _read_npy, ".npz": _read_npz, ".pcd": _read_pcd}


def read_depth(path: str | Path, scale: float | None = None) -> np.ndarray:
    """The depth frame (H, W) float64 in metres of a PNG, NPY, NPZ or PCD file (by extension).

    ``scale``: metres per stored unit (None: 0.001 for PNG, 1 otherwise). Pixels with no
    return (0, negative, NaN, infinite) are 0. :class:`FrameError` for a missing, unreadable,
    oversized or non-numeric file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise _fail(path, f"unsupported depth-frame format '{path.suffix}' (use one of {', '.join(DEPTH_SUFFIXES)})")
    if not path.is_file():
        raise _fail(path, "is a folder, not a depth frame" if path.is_dir() else "no such file")
    if scale is None:
        scale = DEFAULT_SCALE[suffix]
    if not (np.isfinite(scale) and scale > 0):
        raise _fail(path, f"--depth-scale must be a positive number of metres per unit, got {scale!r}")
    raw = _READERS[suffix](path)
    if not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
        raise _fail(path, f"depth values have non-numeric type {raw.dtype}")
    depth = raw.astype(np.float64) * float(scale)
    depth[~(np.isfinite(depth) & (depth > 0.0))] = 0.0
    return depth


def valid_pixels(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels of ``depth`` (H, W) with a return (finite and positive)."""
    depth = np.asarray(depth, dtype=np.float64)
    return np.isfinite(depth) & (depth > 0.0)


def check_depth(depth: np.ndarray, intrinsics: Intrinsics, source: str | Path | None = None) -> np.ndarray:
    """``depth`` (H, W) as float64 metres with 0 where there is no return, checked against
    ``intrinsics``; :class:`FrameError` for another shape than (height, width) of the
    intrinsics, a frame without a single return, or a median depth over
    :data:`MAX_PLAUSIBLE_DEPTH` (another unit)."""
    depth = np.asarray(depth)
    expected = (intrinsics.height, intrinsics.width)
    if depth.shape != expected:
        shown = " × ".join(map(str, depth.shape[::-1])) if depth.ndim == 2 else f"shape {depth.shape}"
        raise _fail(source, f"frame is {shown} pixels (width × height), the intrinsics say "
                            f"{intrinsics.width} × {intrinsics.height}")
    if not (np.issubdtype(depth.dtype, np.floating) or np.issubdtype(depth.dtype, np.integer)):
        raise _fail(source, f"depth values have non-numeric type {depth.dtype}")
    valid = valid_pixels(depth)
    if not valid.any():
        raise _fail(source, "no pixel has a depth (every value is 0, NaN or infinite)")
    depth = np.where(valid, depth.astype(np.float64), 0.0)
    median = float(np.median(depth[valid]))
    if median > MAX_PLAUSIBLE_DEPTH:
        raise _fail(source, f"median depth {median:.4g} m is beyond any depth camera's range: is the frame in "
                            f"millimetres? (give --depth-scale 0.001)")
    return depth
