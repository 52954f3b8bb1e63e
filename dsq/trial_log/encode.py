"""Value checks and conversions for the trial log: times, arrays, poses, colours, grasps, JSON."""

from __future__ import annotations

import json
import math
from typing import Any, Sequence

import numpy as np

from dsq import environment
from dsq.trial_log.schema import _VERSIONED_PACKAGES, LOG_EPOCH_NS, TrialLogError

# --------------------------------------------------------------------------------------------
# Value checks and conversions


def _time_ns(t: float) -> int:
    """Simulation time ``t`` (s, finite, >= 0) → log time (ns)."""
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)):
        raise TrialLogError(f"time t must be a number of seconds, got {type(t).__name__}")
    t = float(t)
    if not math.isfinite(t) or t < 0.0:
        raise TrialLogError(f"time t must be finite and >= 0, got {t!r}")
    return LOG_EPOCH_NS + int(round(t * 1e9))


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _finite(value: Any, what: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise TrialLogError(f"{what} must be a number, got {type(value).__name__}") from None
    if isinstance(value, bool) or not math.isfinite(number):
        raise TrialLogError(f"{what} must be a finite number, got {value!r}")
    return number


def _array_of(value: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (None: any length)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrialLogError(f"{what} must be a numeric array") from None
    if array.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, array.shape)):
        want = "×".join("n" if s is None else str(s) for s in shape)
        raise TrialLogError(f"{what} must have shape ({want}), got {array.shape}")
    if not np.isfinite(array).all():
        raise TrialLogError(f"{what} has non-finite values")
    return array


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def _close(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """``np.allclose(a, b, atol=atol)`` for finite arrays (|a − b| <= atol + 1e-5 · |b|),
    written out: np.allclose costs about 40 µs a call, and every logged pose is checked."""
    return bool((np.abs(a - b) <= atol + 1e-5 * np.abs(b)).all())


def _rigid(value: Any, what: str) -> np.ndarray:
    """A finite 4×4 rigid transform (proper rotation, last row 0 0 0 1)."""
    pose = _array_of(value, (4, 4), what)
    rot = pose[:3, :3]
    if not _close(pose[3], _LAST_ROW, 1e-9):
        raise TrialLogError(f"{what} must have last row [0, 0, 0, 1]")
    if not _close(rot @ rot.T, _EYE3, 1e-5) or np.linalg.det(rot) <= 0:
        raise TrialLogError(f"{what} rotation is not a proper rotation matrix")
    return pose


def _matrix_json(pose: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in pose]


def _jsonable(value: Any, what: str) -> Any:
    """Plain JSON value: numpy scalars and arrays become Python numbers and lists; NaN, inf and
    unknown types are refused."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return _finite(value, what)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), what)
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise TrialLogError(f"{what} has a non-string key {key!r}")
            out[key] = _jsonable(item, f"{what}.{key}")
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(item, f"{what}[{i}]") for i, item in enumerate(value)]
    raise TrialLogError(f"{what} of type {type(value).__name__} is not JSON-serialisable")


def _encode(message: dict[str, Any]) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _quaternion(rot: np.ndarray) -> dict[str, float]:
    """Rotation matrix (3, 3) → Foxglove quaternion (x, y, z, w), w >= 0.

    MuJoCo's ``mju_mat2Quat`` (about 1 µs; scipy's ``Rotation.from_matrix`` takes 60 µs, and
    the trials log a pose 25 times a simulated second). Imported here: the log's readers need
    no simulator."""
    import mujoco

    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    w, x, y, z = wxyz
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _fox_pose(pose: np.ndarray) -> dict[str, Any]:
    """4×4 transform → ``foxglove.Pose``."""
    position = {"x": float(pose[0, 3]), "y": float(pose[1, 3]), "z": float(pose[2, 3])}
    return {"position": position, "orientation": _quaternion(pose[:3, :3])}


_IDENTITY_POSE = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}
_NO_LIFETIME = {"sec": 0, "nsec": 0}
_DELETE_ALL = 1
_INFO, _WARNING = 2, 3
#: arrow (local +x) → gripper approach (+z): rotation about y by −90°.
_X_TO_Z = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
_PALETTE = (
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
)
_GREEN = (0.1, 0.8, 0.2)


def _color(rgb: Sequence[float], a: float = 1.0) -> dict[str, float]:
    return {"r": float(rgb[0]), "g": float(rgb[1]), "b": float(rgb[2]), "a": float(a)}


def _grasp(value: Any, what: str) -> dict[str, Any]:
    """Validate a §6 grasp dict and return its JSON form (extra keys are kept)."""
    if not isinstance(value, dict):
        raise TrialLogError(f"{what} must be a dict with pose, width and score")
    missing = [k for k in ("pose", "width", "score") if k not in value]
    if missing:
        raise TrialLogError(f"{what} is missing {', '.join(missing)}")
    width = _finite(value["width"], f"{what}.width")
    if width < 0:
        raise TrialLogError(f"{what}.width must be >= 0, got {width:g}")
    out: dict[str, Any] = {
        "pose": _matrix_json(_rigid(value["pose"], f"{what}.pose")),
        "width": width,
        "score": _finite(value["score"], f"{what}.score"),
    }
    for key, item in value.items():
        if key not in out:
            out[key] = _jsonable(item, f"{what}.{key}")
    return out


def package_versions() -> dict[str, str]:
    """Versions of Python, dsq and the libraries a trial depends on (installed ones only),
    read from package metadata without importing them."""
    return environment.package_versions(_VERSIONED_PACKAGES)
