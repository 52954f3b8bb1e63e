"""A depth camera's calibration from users' files: its intrinsics and its pose on the robot.

Intrinsics (JSON or YAML, one mapping), into :class:`dsq.render.camera.Intrinsics`:

| layout | fields |
| --- | --- |
| ROS ``sensor_msgs/CameraInfo`` | ``K`` (or ROS 2's ``k``): 9 numbers, row-major; ``width``, ``height`` |
| ROS ``camera_calibration`` YAML | ``camera_matrix: {data: [9 numbers, row-major]}``; ``image_width``, ``image_height`` |
| open3d ``PinholeCameraIntrinsic`` JSON | ``intrinsic_matrix``: 9 numbers, column-major; ``width``, ``height`` |

Camera pose: a 4 × 4 camera-to-robot transform (OpenCV camera axes: z forward, x right,
y down) as a nested list in JSON or YAML, or an ``.npy`` array. Every failure is a
:class:`CalibrationError`, one line naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from dsq.errors import DsqError
from dsq.render.camera import Intrinsics

__all__ = [
    "CALIBRATION_SUFFIXES",
    "CalibrationError",
    "intrinsics_from_mapping",
    "pose_from_array",
    "read_camera_pose",
    "read_intrinsics",
]

#: Extensions of calibration files (lower case); poses may also be ``.npy``.
CALIBRATION_SUFFIXES: tuple[str, ...] = (".json", ".yaml", ".yml")
#: Calibration files are a few hundred bytes; anything over this is not one.
MAX_CALIBRATION_BYTES = 1 << 20
#: How far (absolute) a pose's rotation may be from orthonormal: calibration files carry
#: 6 or more decimals; the rotation is then replaced by the nearest proper one.
ROTATION_TOLERANCE = 1e-3


class CalibrationError(DsqError):
    """Intrinsics or a camera pose that cannot be used; one line naming the file."""


def _fail(source: str | Path | None, problem: str) -> CalibrationError:
    name = "calibration" if source is None else str(source)
    return CalibrationError(f"{name}: {problem}".replace("\r", " ").replace("\n", " "))


def _read_mapping(path: Path, what: str) -> Any:
    """The JSON or YAML document of ``path``."""
    suffix = path.suffix.lower()
    if suffix not in CALIBRATION_SUFFIXES:
        raise _fail(path, f"unsupported {what} file type '{path.suffix}' (use one of {', '.join(CALIBRATION_SUFFIXES)})")
    if not path.is_file():
        raise _fail(path, "is a folder, not a file" if path.is_dir() else "no such file")
    if path.stat().st_size > MAX_CALIBRATION_BYTES:
        raise _fail(path, f"larger than {MAX_CALIBRATION_BYTES >> 20} MiB: not a {what} file")
    text = path.read_text(encoding="utf-8", errors="replace")
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise _fail(path, f"unreadable JSON (line {exc.lineno}: {exc.msg})") from None
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()
        raise _fail(path, f"unreadable YAML ({first[0] if first else type(exc).__name__})") from None


def _numbers(value: Any, count: int, name: str, source: str | Path | None) -> np.ndarray:
    """``value`` as (count,) finite float64 (nested lists are flattened)."""
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise _fail(source, f"{name} must be {count} numbers, got {value!r:.80}") from None
    if array.shape != (count,) or not np.all(np.isfinite(array)):
        raise _fail(source, f"{name} must be {count} finite numbers, got {array.size}")
    return array


def _size(data: dict, names: tuple[str, str], source: str | Path | None) -> tuple[int, int]:
    out = []
    for name in names:
        value = data.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or value < 1:
            raise _fail(source, f"{name} must be a positive whole number of pixels, got {value!r}")
        out.append(int(value))
    return out[0], out[1]


def intrinsics_from_mapping(data: Any, source: str | Path | None = None) -> Intrinsics:
    """The :class:`Intrinsics` of a CameraInfo, camera_calibration or open3d mapping (module
    docstring); :class:`CalibrationError` for anything else, a skewed or non-pinhole matrix, or
    non-positive focal lengths."""
    if not isinstance(data, dict):
        raise _fail(source, f"expected a mapping of camera intrinsics, got {type(data).__name__}")
    if "intrinsic_matrix" in data:
        k = _numbers(data["intrinsic_matrix"], 9, "intrinsic_matrix", source).reshape(3, 3).T  # column-major
        width, height = _size(data, ("width", "height"), source)
    elif "camera_matrix" in data:
        matrix = data["camera_matrix"]
        values = matrix.get("data") if isinstance(matrix, dict) else matrix
        k = _numbers(values, 9, "camera_matrix.data", source).reshape(3, 3)
        width, height = _size(data, ("image_width", "image_height"), source)
    elif "K" in data or "k" in data:
        name = "K" if "K" in data else "k"
        k = _numbers(data[name], 9, name, source).reshape(3, 3)
        width, height = _size(data, ("width", "height"), source)
    else:
        raise _fail(source, "no camera matrix: expected K with width and height (ROS CameraInfo), camera_matrix "
                            "with image_width and image_height (ROS camera_calibration), or intrinsic_matrix "
                            "with width and height (open3d)")
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if not (fx > 0 and fy > 0):
        raise _fail(source, f"focal lengths must be positive, got fx = {fx:g}, fy = {fy:g}")
    if abs(k[0, 1]) > 1e-6 * fx or abs(k[1, 0]) > 1e-6 * fy or not np.allclose(k[2], [0.0, 0.0, 1.0]):
        raise _fail(source, f"not a pinhole camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: got "
                            f"{np.round(k, 6).tolist()} (skew is not supported; is it column-major?)")
    return Intrinsics(width, height, float(fx), float(fy), float(cx), float(cy))


def read_intrinsics(path: str | Path) -> Intrinsics:
    """The :class:`Intrinsics` of a JSON or YAML file in one of the layouts of the module
    docstring; :class:`CalibrationError` otherwise."""
    path = Path(path)
    return intrinsics_from_mapping(_read_mapping(path, "intrinsics"), path)


def pose_from_array(value: Any, source: str | Path | None = None) -> np.ndarray:
    """(4, 4) float64 rigid transform of ``value`` (16 numbers, row-major), its rotation made
    exactly orthonormal; :class:`CalibrationError` when it is not a proper rigid transform
    within :data:`ROTATION_TOLERANCE`."""
    pose = _numbers(value, 16, "camera pose", source).reshape(4, 4)
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise _fail(source, f"camera pose's last row must be 0 0 0 1, got {pose[3].tolist()}")
    rotation = pose[:3, :3]
    error = float(np.abs(rotation @ rotation.T - np.eye(3)).max())
    if error > ROTATION_TOLERANCE or np.linalg.det(rotation) <= 0:
        raise _fail(source, f"camera pose's rotation is not a proper rotation (R Rᵀ off the identity by {error:.2g}, "
                            f"det {np.linalg.det(rotation):.3g})")
    u, _, vt = np.linalg.svd(rotation)
    pose[:3, :3] = u @ vt
    return pose


def read_camera_pose(path: str | Path) -> np.ndarray:
    """(4, 4) float64 camera-to-robot transform of a JSON / YAML nested list or an ``.npy``
    array (a mapping with a single entry holding it is accepted too); :class:`CalibrationError`
    otherwise."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise _fail(path, "no such file")
        if path.stat().st_size > MAX_CALIBRATION_BYTES:
            raise _fail(path, f"larger than {MAX_CALIBRATION_BYTES >> 20} MiB: not a camera pose")
        try:
            value = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise _fail(path, f"unreadable NPY ({type(exc).__name__})") from None
    else:
        value = _read_mapping(path, "camera pose")
        if isinstance(value, dict) and len(value) == 1:
            value = next(iter(value.values()))
    return pose_from_array(value, path)
