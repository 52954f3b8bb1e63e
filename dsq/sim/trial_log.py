"""One MCAP file per simulated pick-and-place trial, and its reader (docs/trial_logs.md).

A trial (perceive → recognise → plan → move → grasp → lift → carry → release) is written by
:class:`TrialLogger` as JSON messages with JSON Schemas (message encoding ``json``, schema
encoding ``jsonschema``), so that Foxglove displays it directly:

===================  ========================  ==============================================
topic                schema                    content
===================  ========================  ==============================================
/cloud               foxglove.PointCloud       the observed cloud, world frame, float32 x/y/z
/scene/primitives    foxglove.SceneUpdate      one triangle-list entity per estimated DSQ
/scene/grasps        foxglove.SceneUpdate      candidate grasps (arrows), the chosen one
/tf                  foxglove.FrameTransforms  world → object over time
/log                 foxglove.Log              stage events (and the outcome)
/trial/metadata      dsq.TrialMetadata         seed, params, versions, object, method
/trial/primitives    dsq.Primitives            DESIGN.md §2 JSON list, world frame
/trial/grasps        dsq.Grasps                candidates {pose, width, score}, chosen
/trial/joint_states  dsq.JointState            7 arm joint positions (rad), finger width (m)
/trial/object_pose   dsq.ObjectPose            4×4 object pose in the world frame
/trial/events        dsq.TrialEvent            stage name and message
/trial/outcome       dsq.TrialOutcome          success, failure stage, plan time, durations
===================  ========================  ==============================================

Files are deterministic: the log time of a message is :data:`LOG_EPOCH_NS` plus the simulation
time ``t`` in nanoseconds, the writer adds no wall-clock time, chunks are zstd-compressed
(deterministic for a given zstandard build), so the same inputs give byte-identical files.

Two departures from a literal JSON Schema transcription, both because Foxglove's JSON-schema
parser rejects them: a value that may be null is *omitted* (it is declared with its non-null
type and left out of ``required``), and the 4×4 matrices (``pose``: ``[[4×4]]`` row-major, as in
DESIGN.md §2 and §6) are declared under ``patternProperties`` rather than ``properties``
(Foxglove does not support arrays of arrays; it ignores ``patternProperties``).
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import platform
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from types import TracebackType
from typing import Any, Sequence

import numpy as np
from mcap.reader import make_reader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from scipy.spatial.transform import Rotation

import dsq
from dsq.atomic import atomic_file
from dsq.errors import DsqError
from dsq.shape.primitive import DSQ

#: Identifies a dsq trial log; stored as ``format`` in ``/trial/metadata``.
FORMAT = "dsq.trial_log/1"

#: Log time (ns) of simulation time t = 0. Zero: the log time *is* the simulation time.
LOG_EPOCH_NS = 0

#: The trial's stages in order (the conventional ``stage`` names of events and failures).
STAGES: tuple[str, ...] = ("perceive", "recognise", "plan", "move", "grasp", "lift", "carry", "release")

#: The arm joints of ``/trial/joint_states`` (the same as ``dsq.sim.panda.ARM_JOINTS``; kept
#: here so that reading a log does not import MuJoCo).
ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))

#: Mesh resolution of the DSQ triangle lists on ``/scene/primitives``.
MESH_RESOLUTION = 12

#: Frames: the cloud, primitives and grasps are in ``world``; ``/tf`` moves ``object``.
WORLD_FRAME = "world"
OBJECT_FRAME = "object"

#: Metadata keys the caller must give, and those the logger fills in itself.
REQUIRED_METADATA: tuple[str, ...] = ("seed", "object", "class", "set", "method")
RESERVED_METADATA: tuple[str, ...] = ("format", "versions")

_VERSIONED_PACKAGES: tuple[str, ...] = ("numpy", "torch", "mujoco", "open3d", "mcap", "zstandard")


class TrialLogError(DsqError):
    """A trial log that cannot be written or read; the message is one line."""


# --------------------------------------------------------------------------------------------
# JSON Schemas: faithful subsets of the Foxglove schemas (the fields written here), plus the
# project's own. ``required`` lists the fields this logger always writes.

_NUMBER: dict[str, Any] = {"type": "number"}
_INTEGER: dict[str, Any] = {"type": "integer"}
_UINT: dict[str, Any] = {"type": "integer", "minimum": 0}
_STRING: dict[str, Any] = {"type": "string"}
_BOOLEAN: dict[str, Any] = {"type": "boolean"}
_MATRIX4: dict[str, Any] = {
    "type": "array",
    "minItems": 4,
    "maxItems": 4,
    "items": {"type": "array", "minItems": 4, "maxItems": 4, "items": _NUMBER},
}


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def _object(
    title: str | None = None,
    required: Sequence[str] | None = None,
    matrices: Sequence[str] = (),
    **properties: dict[str, Any],
) -> dict[str, Any]:
    """An object schema; ``required`` defaults to every property; ``matrices`` name 4×4 fields."""
    schema: dict[str, Any] = {"type": "object"}
    if title:
        schema["title"] = title
    schema["properties"] = properties
    if matrices:
        schema["patternProperties"] = {f"^{name}$": _MATRIX4 for name in matrices}
    schema["required"] = list(properties) + list(matrices) if required is None else list(required)
    return schema


def _enum(**values: int) -> dict[str, Any]:
    return {"oneOf": [{"title": name, "const": value} for name, value in values.items()]}


_NSEC: dict[str, Any] = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
_TIME = {**_object(sec=_UINT, nsec=_NSEC), "title": "time"}
_DURATION = {**_object(sec=_INTEGER, nsec=_NSEC), "title": "duration"}
_VECTOR3 = _object("foxglove.Vector3", x=_NUMBER, y=_NUMBER, z=_NUMBER)
_POINT3 = _object("foxglove.Point3", x=_NUMBER, y=_NUMBER, z=_NUMBER)
_QUATERNION = _object("foxglove.Quaternion", x=_NUMBER, y=_NUMBER, z=_NUMBER, w=_NUMBER)
_POSE = _object("foxglove.Pose", position=_VECTOR3, orientation=_QUATERNION)
_COLOR = _object("foxglove.Color", r=_NUMBER, g=_NUMBER, b=_NUMBER, a=_NUMBER)
_NUMERIC_TYPE = _enum(UNKNOWN=0, UINT8=1, INT8=2, UINT16=3, INT16=4, UINT32=5, INT32=6, FLOAT32=7, FLOAT64=8)

POINT_CLOUD_SCHEMA = _object(
    "foxglove.PointCloud",
    timestamp=_TIME,
    frame_id=_STRING,
    pose=_POSE,
    point_stride=_UINT,
    fields=_array(_object("foxglove.PackedElementField", name=_STRING, offset=_UINT, type=_NUMERIC_TYPE)),
    data={"type": "string", "contentEncoding": "base64"},
)

_ARROW = _object(
    "foxglove.ArrowPrimitive",
    pose=_POSE,
    shaft_length=_NUMBER,
    shaft_diameter=_NUMBER,
    head_length=_NUMBER,
    head_diameter=_NUMBER,
    color=_COLOR,
)
_CUBE = _object("foxglove.CubePrimitive", pose=_POSE, size=_VECTOR3, color=_COLOR)
_TRIANGLES = _object(
    "foxglove.TriangleListPrimitive", pose=_POSE, points=_array(_POINT3), color=_COLOR, indices=_array(_UINT)
)
_SCENE_ENTITY = _object(
    "foxglove.SceneEntity",
    required=("timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata"),
    timestamp=_TIME,
    frame_id=_STRING,
    id=_STRING,
    lifetime=_DURATION,
    frame_locked=_BOOLEAN,
    metadata=_array(_object("foxglove.KeyValuePair", key=_STRING, value=_STRING)),
    arrows=_array(_ARROW),
    cubes=_array(_CUBE),
    triangles=_array(_TRIANGLES),
)
SCENE_UPDATE_SCHEMA = _object(
    "foxglove.SceneUpdate",
    deletions=_array(
        _object("foxglove.SceneEntityDeletion", timestamp=_TIME, type=_enum(MATCHING_ID=0, ALL=1), id=_STRING)
    ),
    entities=_array(_SCENE_ENTITY),
)
FRAME_TRANSFORMS_SCHEMA = _object(
    "foxglove.FrameTransforms",
    transforms=_array(
        _object(
            "foxglove.FrameTransform",
            timestamp=_TIME,
            parent_frame_id=_STRING,
            child_frame_id=_STRING,
            translation=_VECTOR3,
            rotation=_QUATERNION,
        )
    ),
)
LOG_SCHEMA = _object(
    "foxglove.Log",
    timestamp=_TIME,
    level=_enum(UNKNOWN=0, DEBUG=1, INFO=2, WARNING=3, ERROR=4, FATAL=5),
    message=_STRING,
    name=_STRING,
    file=_STRING,
    line=_UINT,
)

_FREE_OBJECT: dict[str, Any] = {"type": "object", "properties": {}}
_GRASP = _object("dsq.Grasp", matrices=("pose",), width=_NUMBER, score=_NUMBER)
_DSQ_PARAMS = _object(
    "dsq.DSQParams", **{n: _NUMBER for n in ("a1", "a2", "a3", "e1", "e2", "k", "b", "alpha")}
)

METADATA_SCHEMA = _object(
    "dsq.TrialMetadata",
    required=("format", *REQUIRED_METADATA, "params", "versions"),
    format=_STRING,
    trial_id=_STRING,
    seed=_INTEGER,
    object=_STRING,
    **{"class": _STRING, "set": _STRING},
    method=_STRING,
    params=_FREE_OBJECT,
    start_time=_STRING,
    versions=_object(
        required=("python", "dsq"), **{n: _STRING for n in ("python", "dsq", *_VERSIONED_PACKAGES)}
    ),
)
PRIMITIVES_SCHEMA = _object(
    "dsq.Primitives",
    t=_NUMBER,
    frame_id=_STRING,
    primitives=_array(
        _object(
            "dsq.DSQ",
            required=("params", "pose", "label"),
            matrices=("pose",),
            params=_DSQ_PARAMS,
            label=_STRING,
            score=_NUMBER,
        )
    ),
)
GRASPS_SCHEMA = _object(
    "dsq.Grasps",
    required=("t", "frame_id", "candidates"),
    t=_NUMBER,
    frame_id=_STRING,
    candidates=_array(_GRASP),
    chosen=_GRASP,
)
JOINT_STATE_SCHEMA = _object(
    "dsq.JointState", t=_NUMBER, names=_array(_STRING), positions=_array(_NUMBER), width=_NUMBER
)
OBJECT_POSE_SCHEMA = _object("dsq.ObjectPose", matrices=("pose",), t=_NUMBER, frame_id=_STRING)
EVENT_SCHEMA = _object("dsq.TrialEvent", t=_NUMBER, stage=_STRING, message=_STRING)
OUTCOME_SCHEMA = _object(
    "dsq.TrialOutcome",
    required=("t", "success", "durations", "extra"),
    t=_NUMBER,
    success=_BOOLEAN,
    failure_stage=_STRING,
    plan_ms=_NUMBER,
    durations=_FREE_OBJECT,
    extra=_FREE_OBJECT,
)

#: topic → its JSON Schema (the schema's ``title`` is the MCAP schema name).
TOPIC_SCHEMAS: dict[str, dict[str, Any]] = {
    "/trial/metadata": METADATA_SCHEMA,
    "/cloud": POINT_CLOUD_SCHEMA,
    "/scene/primitives": SCENE_UPDATE_SCHEMA,
    "/scene/grasps": SCENE_UPDATE_SCHEMA,
    "/tf": FRAME_TRANSFORMS_SCHEMA,
    "/log": LOG_SCHEMA,
    "/trial/primitives": PRIMITIVES_SCHEMA,
    "/trial/grasps": GRASPS_SCHEMA,
    "/trial/joint_states": JOINT_STATE_SCHEMA,
    "/trial/object_pose": OBJECT_POSE_SCHEMA,
    "/trial/events": EVENT_SCHEMA,
    "/trial/outcome": OUTCOME_SCHEMA,
}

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


def _rigid(value: Any, what: str) -> np.ndarray:
    """A finite 4×4 rigid transform (proper rotation, last row 0 0 0 1)."""
    pose = _array_of(value, (4, 4), what)
    rot = pose[:3, :3]
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise TrialLogError(f"{what} must have last row [0, 0, 0, 1]")
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) or np.linalg.det(rot) <= 0:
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
    """Rotation matrix (3, 3) → Foxglove quaternion (x, y, z, w), w >= 0."""
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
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
    versions = {"python": platform.python_version(), "dsq": dsq.__version__}
    for name in _VERSIONED_PACKAGES:
        with contextlib.suppress(importlib_metadata.PackageNotFoundError):
            versions[name] = importlib_metadata.version(name)
    return versions


# --------------------------------------------------------------------------------------------
# Writer


class TrialLogger:
    """Writes one trial to an MCAP file; use as a context manager.

    ``metadata`` must give ``seed`` (int), ``object``, ``class``, ``set`` and ``method``
    (strings, as in ``reports/grasp/trials.parquet``); it may give ``trial_id``, ``params``
    (dict) and ``start_time`` (string; none is taken from the clock, which would make the file
    depend on when it was written) and any other JSON-serialisable keys. The logger adds
    ``format`` and ``versions``.

    The file is written to a temporary path beside ``path`` and renamed onto it when the
    ``with`` block ends normally; an exception inside the block leaves no file. Every method
    takes ``t``, the simulation time in seconds (finite, >= 0).
    """

    def __init__(self, path: str | Path, metadata: dict[str, Any]) -> None:
        self.path = Path(path)
        message = self._metadata_message(metadata)
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._segments: list[tuple[float, str]] = []  # (t, stage) where the stage changes
        self._has_outcome = False
        self._closed = False
        self._stack = contextlib.ExitStack()
        try:
            tmp = self._stack.enter_context(atomic_file(self.path))
            self._stream = self._stack.enter_context(open(tmp, "wb"))
            self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
            self._writer.start(library=f"dsq-{dsq.__version__} trial_log; {LIBRARY_IDENTIFIER}")
            self._write("/trial/metadata", 0.0, message)
        except BaseException as exc:
            self._closed = True
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise

    @staticmethod
    def _metadata_message(metadata: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(metadata, dict):
            raise TrialLogError("trial metadata must be a dict")
        missing = [k for k in REQUIRED_METADATA if k not in metadata]
        if missing:
            raise TrialLogError(f"trial metadata is missing {', '.join(missing)}")
        reserved = [k for k in RESERVED_METADATA if k in metadata]
        if reserved:
            raise TrialLogError(f"trial metadata key {reserved[0]!r} is filled in by the logger")
        seed = metadata["seed"]
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TrialLogError(f"trial metadata seed must be an integer, got {seed!r}")
        for key in ("object", "class", "set", "method", "trial_id", "start_time"):
            optional = key in ("trial_id", "start_time") and metadata.get(key) is None
            if key in metadata and not optional and not isinstance(metadata[key], str):
                raise TrialLogError(f"trial metadata {key} must be a string, got {metadata[key]!r}")
        params = metadata.get("params", {})
        if not isinstance(params, dict):
            raise TrialLogError("trial metadata params must be a dict")
        message: dict[str, Any] = {"format": FORMAT}
        if metadata.get("trial_id") is not None:
            message["trial_id"] = metadata["trial_id"]
        message.update({k: metadata[k] for k in REQUIRED_METADATA})
        message["seed"] = int(seed)
        message["params"] = params
        for key, value in metadata.items():
            if key not in message and value is not None:
                message[key] = value
        message["versions"] = package_versions()
        return _jsonable(message, "trial metadata")

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> "TrialLogger":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(exc_type, exc, tb)

    def close(self) -> None:
        """Finish the file and rename it onto ``path`` (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        except BaseException as exc:
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._stack.close()

    def abort(
        self,
        exc_type: type[BaseException] | None = None,
        exc: BaseException | None = None,
        tb: TracebackType | None = None,
    ) -> None:
        """Discard the file: the temporary file is removed and ``path`` is left untouched."""
        if self._closed:
            return
        self._closed = True
        if exc is None:
            exc_type, exc = TrialLogError, TrialLogError("trial log aborted")
        with contextlib.suppress(type(exc)):
            self._stack.__exit__(exc_type, exc, tb)

    # -- low level ---------------------------------------------------------------------------

    def _write(self, topic: str, t: float, message: dict[str, Any]) -> None:
        if self._closed:
            raise TrialLogError(f"trial log {self.path} is closed")
        ns = _time_ns(t)
        channel = self._channels.get(topic)
        if channel is None:
            schema = TOPIC_SCHEMAS[topic]
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=_encode(schema)
            )
            channel = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
            self._channels[topic] = channel
            self._sequence[channel] = 0
        self._writer.add_message(
            channel_id=channel,
            log_time=ns,
            publish_time=ns,
            data=_encode(message),
            sequence=self._sequence[channel],
        )
        self._sequence[channel] += 1

    def _scene(self, topic: str, ns: int, t: float, entities: list[dict[str, Any]]) -> None:
        deletion = {"timestamp": _stamp(ns), "type": _DELETE_ALL, "id": ""}
        self._write(topic, t, {"deletions": [deletion], "entities": entities})

    def _entity(self, ns: int, entity_id: str, metadata: dict[str, str], **primitives: Any) -> dict[str, Any]:
        return {
            "timestamp": _stamp(ns),
            "frame_id": WORLD_FRAME,
            "id": entity_id,
            "lifetime": _NO_LIFETIME,
            "frame_locked": False,
            "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
            **primitives,
        }

    def _log(self, t: float, level: int, name: str, text: str) -> None:
        stamp = _stamp(_time_ns(t))
        message = {"timestamp": stamp, "level": level, "message": text, "name": name, "file": "", "line": 0}
        self._write("/log", t, message)

    # -- public messages ---------------------------------------------------------------------

    def cloud(self, t: float, points: np.ndarray) -> None:
        """The observed cloud: ``points`` (n, 3) in the world frame (n may be 0), stored as
        float32."""
        if np.size(points) == 0:
            points = np.zeros((0, 3))
        pts = _array_of(points, (None, 3), "cloud points").astype("<f4")
        ns = _time_ns(t)
        self._write(
            "/cloud",
            t,
            {
                "timestamp": _stamp(ns),
                "frame_id": WORLD_FRAME,
                "pose": _IDENTITY_POSE,
                "point_stride": 12,
                "fields": [{"name": axis, "offset": 4 * i, "type": 7} for i, axis in enumerate("xyz")],
                "data": base64.b64encode(pts.tobytes()).decode("ascii"),
            },
        )

    def primitives(self, t: float, dsqs: Sequence[DSQ]) -> None:
        """The estimated shape: DSQs in the world frame (§2 JSON on ``/trial/primitives``, a
        triangle mesh per DSQ, resolution :data:`MESH_RESOLUTION`, on ``/scene/primitives``)."""
        from dsq.shape.surface import dsq_mesh  # trimesh: only when writing meshes

        items = []
        for i, d in enumerate(dsqs):
            if not isinstance(d, DSQ):
                raise TrialLogError(f"primitive {i} is a {type(d).__name__}, not a DSQ")
            _array_of(d.params, (8,), f"primitive {i} params")
            _array_of(d.pose, (4, 4), f"primitive {i} pose")
            items.append(_jsonable(d.to_json(), f"primitive {i}"))
        ns = _time_ns(t)
        entities = []
        for i, (d, item) in enumerate(zip(dsqs, items)):
            mesh = dsq_mesh(d, resolution=MESH_RESOLUTION)
            vertices = np.round(np.asarray(mesh.vertices, dtype=np.float64), 6).tolist()
            triangle = {
                "pose": _IDENTITY_POSE,
                "points": [{"x": x, "y": y, "z": z} for x, y, z in vertices],
                "color": _color(_PALETTE[i % len(_PALETTE)], 0.6),
                "indices": np.asarray(mesh.faces, dtype=np.int64).ravel().tolist(),
            }
            meta = {"label": d.label, "params": json.dumps(item["params"], separators=(",", ":"))}
            entities.append(self._entity(ns, f"dsq/{i}", meta, triangles=[triangle]))
        self._scene("/scene/primitives", ns, t, entities)
        self._write("/trial/primitives", t, {"t": float(t), "frame_id": WORLD_FRAME, "primitives": items})

    def grasps(self, t: float, candidates: Sequence[dict[str, Any]], chosen: dict[str, Any] | None) -> None:
        """Candidate grasps and the chosen one (None: none chosen), each a DESIGN.md §6 dict
        ``{"pose": [[4×4]] gripper frame in the world frame, "width": m, "score": float}``."""
        cands = [_grasp(g, f"grasp candidate {i}") for i, g in enumerate(candidates)]
        best = None if chosen is None else _grasp(chosen, "chosen grasp")
        ns = _time_ns(t)
        scores = np.array([g["score"] for g in cands])
        span = float(np.ptp(scores)) if scores.size else 0.0
        arrows = []
        for g, s in zip(cands, scores):
            level = 1.0 if span == 0.0 else float((s - scores.min()) / span)
            arrows.append(self._arrow(np.asarray(g["pose"]), (1.0, 0.85 * (1.0 - level), 0.1), 0.5, 0.002))
        entities = [self._entity(ns, "grasps/candidates", {"count": str(len(cands))}, arrows=arrows)]
        if best is not None:
            pose = np.asarray(best["pose"])
            cubes = []
            for side in (-1.0, 1.0):  # fingertip pads, ±width/2 along the closing axis y
                pad = pose.copy()
                pad[:3, 3] = pose[:3, 3] + side * (best["width"] / 2 + 0.004) * pose[:3, 1]
                size = {"x": 0.02, "y": 0.008, "z": 0.02}
                cubes.append({"pose": _fox_pose(pad), "size": size, "color": _color(_GREEN, 0.9)})
            meta = {"width": repr(best["width"]), "score": repr(best["score"])}
            entities.append(
                self._entity(
                    ns, "grasps/chosen", meta, arrows=[self._arrow(pose, _GREEN, 1.0, 0.004)], cubes=cubes
                )
            )
        self._scene("/scene/grasps", ns, t, entities)
        message: dict[str, Any] = {"t": float(t), "frame_id": WORLD_FRAME, "candidates": cands}
        if best is not None:
            message["chosen"] = best
        self._write("/trial/grasps", t, message)

    @staticmethod
    def _arrow(pose: np.ndarray, rgb: Sequence[float], alpha: float, diameter: float) -> dict[str, Any]:
        """An arrow 8 cm long ending at the gripper origin, pointing along the approach z."""
        length = 0.08
        tail = pose.copy()
        tail[:3, :3] = pose[:3, :3] @ _X_TO_Z
        tail[:3, 3] = pose[:3, 3] - length * pose[:3, 2]
        return {
            "pose": _fox_pose(tail),
            "shaft_length": 0.75 * length,
            "shaft_diameter": diameter,
            "head_length": 0.25 * length,
            "head_diameter": 2.5 * diameter,
            "color": _color(rgb, alpha),
        }

    def joint_state(self, t: float, q: np.ndarray, width: float) -> None:
        """Arm joint positions ``q`` (7,) in radians (:data:`ARM_JOINT_NAMES` order) and the
        finger width (m)."""
        q = _array_of(q, (7,), "joint positions q")
        message = {
            "t": float(t),
            "names": list(ARM_JOINT_NAMES),
            "positions": [float(v) for v in q],
            "width": _finite(width, "finger width"),
        }
        self._write("/trial/joint_states", t, message)

    def object_pose(self, t: float, pose: np.ndarray) -> None:
        """The object's pose (4, 4) in the world frame (``/trial/object_pose`` and ``/tf``)."""
        pose = _rigid(pose, "object pose")
        ns = _time_ns(t)
        transform = {
            "timestamp": _stamp(ns),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": OBJECT_FRAME,
            "translation": {"x": float(pose[0, 3]), "y": float(pose[1, 3]), "z": float(pose[2, 3])},
            "rotation": _quaternion(pose[:3, :3]),
        }
        self._write("/tf", t, {"transforms": [transform]})
        message = {"t": float(t), "frame_id": WORLD_FRAME, "pose": _matrix_json(pose)}
        self._write("/trial/object_pose", t, message)

    def event(self, t: float, stage: str, message: str) -> None:
        """A stage event (conventional stage names: :data:`STAGES`), also shown on ``/log``."""
        if not isinstance(stage, str) or not stage:
            raise TrialLogError(f"event stage must be a non-empty string, got {stage!r}")
        if not isinstance(message, str):
            raise TrialLogError(f"event message must be a string, got {type(message).__name__}")
        self._write("/trial/events", t, {"t": float(t), "stage": stage, "message": message})
        self._log(t, _INFO, stage, message)
        if not self._segments or self._segments[-1][1] != stage:
            self._segments.append((float(t), stage))

    def outcome(
        self,
        t: float,
        success: bool,
        failure_stage: str | None,
        plan_ms: float | None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        """The trial's result, once. ``failure_stage`` is None on success and names the stage
        that failed otherwise; ``plan_ms`` is the planning time (None if never planned);
        ``extra`` holds any other JSON-serialisable results. ``durations`` (stage → seconds of
        simulation time) are derived from the events: a stage runs from its first event to the
        next stage's first event, the last one up to ``t``."""
        if self._has_outcome:
            raise TrialLogError("the trial outcome was already logged")
        if not isinstance(success, (bool, np.bool_)):
            raise TrialLogError(f"outcome success must be a bool, got {success!r}")
        if success and failure_stage is not None:
            raise TrialLogError("a successful trial has no failure_stage")
        if not success and (not isinstance(failure_stage, str) or not failure_stage):
            raise TrialLogError("a failed trial must name its failure_stage")
        _time_ns(t)
        end = float(t)
        durations: dict[str, float] = {}
        for (start, stage), nxt in zip(self._segments, [*self._segments[1:], (end, "")]):
            durations[stage] = durations.get(stage, 0.0) + max(0.0, nxt[0] - start)
        message: dict[str, Any] = {"t": float(t), "success": bool(success)}
        if failure_stage is not None:
            message["failure_stage"] = failure_stage
        if plan_ms is not None:
            message["plan_ms"] = _finite(plan_ms, "plan_ms")
        message["durations"] = durations
        message["extra"] = _jsonable(extra or {}, "outcome extra")
        self._write("/trial/outcome", t, message)
        self._has_outcome = True
        text = "success" if success else f"failed at stage {failure_stage}"
        self._log(t, _INFO if success else _WARNING, "outcome", text)


# --------------------------------------------------------------------------------------------
# Reader


@dataclass(frozen=True)
class JointStates:
    """``times`` (k,) s, ``positions`` (k, 7) rad in ``names`` order, ``widths`` (k,) m."""

    times: np.ndarray
    positions: np.ndarray
    widths: np.ndarray
    names: tuple[str, ...] = ARM_JOINT_NAMES


@dataclass(frozen=True)
class ObjectPoses:
    """``times`` (k,) s and ``poses`` (k, 4, 4), object → world."""

    times: np.ndarray
    poses: np.ndarray


@dataclass
class TrialLog:
    """A trial log read back by :func:`read_trial_log`.

    ``metadata``: the ``/trial/metadata`` message; ``cloud``: the last observed cloud (n, 3)
    float32, world frame ((0, 3) if none); ``primitives``: the last estimate; ``grasps``:
    ``{"t", "candidates", "chosen"}`` from the last ``/trial/grasps`` (``chosen`` None when
    none was chosen; ``t`` None when no grasps were logged); ``events``: (t, stage, message) in
    file order; ``outcome``: the ``/trial/outcome`` message with ``failure_stage`` and
    ``plan_ms`` filled in as None where absent (None if no outcome was logged); ``topics``:
    topic → message count.
    """

    metadata: dict[str, Any]
    cloud: np.ndarray
    primitives: list[DSQ]
    grasps: dict[str, Any]
    joint_states: JointStates
    object_poses: ObjectPoses
    events: list[tuple[float, str, str]]
    outcome: dict[str, Any] | None
    topics: dict[str, int] = field(default_factory=dict)


def _one_line(text: str, limit: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def read_trial_log(path: str | Path) -> TrialLog:
    """Read a trial log written by :class:`TrialLogger`.

    Raises :class:`TrialLogError` (a :class:`~dsq.errors.DsqError`) with a one-line message when the file is
    missing, is not a readable MCAP file (truncated, corrupt: chunk CRCs are checked), or is
    not a dsq trial log.
    """
    path = Path(path)
    if not path.is_file():
        raise TrialLogError(f"trial log not found: {path}")
    try:
        return _read(path)
    except TrialLogError:
        raise
    except Exception as exc:  # mcap, zstd, struct, json and KeyError failures of a bad file
        detail = _one_line(exc) or "unexpected end of file"
        kind = type(exc).__name__
        raise TrialLogError(f"{path}: corrupt or unreadable trial log ({kind}: {detail})") from None


def _read(path: Path) -> TrialLog:
    counts: dict[str, int] = {}
    last: dict[str, dict[str, Any]] = {}
    joints: list[dict[str, Any]] = []
    poses: list[dict[str, Any]] = []
    events: list[tuple[float, str, str]] = []
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise TrialLogError(f"{path}: not a dsq trial log (MCAP file without a summary)")
        topics = {c.topic: c for c in summary.channels.values()}
        meta_channel = topics.get("/trial/metadata")
        if meta_channel is None or summary.schemas.get(meta_channel.schema_id) is None or (
            summary.schemas[meta_channel.schema_id].name != METADATA_SCHEMA["title"]
        ):
            raise TrialLogError(f"{path}: not a dsq trial log (no /trial/metadata channel)")
        for _schema, channel, record in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if not topic.startswith("/trial/") and topic != "/cloud":
                continue
            if channel.message_encoding != "json":
                raise TrialLogError(f"{path}: topic {topic} is not JSON-encoded")
            message = json.loads(record.data)
            if topic == "/trial/joint_states":
                joints.append(message)
            elif topic == "/trial/object_pose":
                poses.append(message)
            elif topic == "/trial/events":
                events.append((float(message["t"]), str(message["stage"]), str(message["message"])))
            else:
                last[topic] = message
    metadata = last.get("/trial/metadata")
    if metadata is None or not str(metadata.get("format", "")).startswith("dsq.trial_log/"):
        raise TrialLogError(f"{path}: not a dsq trial log (no trial metadata message)")
    if metadata["format"] != FORMAT:
        raise TrialLogError(
            f"{path}: unsupported trial log format {metadata['format']!r} (this reader: {FORMAT})"
        )

    cloud = np.zeros((0, 3), dtype=np.float32)
    if "/cloud" in last:
        msg = last["/cloud"]
        layout = [(f["name"], f["offset"], f["type"]) for f in msg["fields"]]
        if msg["point_stride"] != 12 or layout != [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]:
            raise TrialLogError(f"{path}: /cloud is not packed float32 x, y, z")
        cloud = np.frombuffer(base64.b64decode(msg["data"], validate=True), dtype="<f4").reshape(-1, 3).copy()

    primitives = [DSQ.from_json(p) for p in last.get("/trial/primitives", {}).get("primitives", [])]
    g = last.get("/trial/grasps")
    grasps = {
        "t": None if g is None else float(g["t"]),
        "candidates": [] if g is None else list(g["candidates"]),
        "chosen": None if g is None else g.get("chosen"),
    }
    joint_states = JointStates(
        times=np.array([m["t"] for m in joints], dtype=np.float64),
        positions=np.array([m["positions"] for m in joints], dtype=np.float64).reshape(len(joints), 7),
        widths=np.array([m["width"] for m in joints], dtype=np.float64),
    )
    object_poses = ObjectPoses(
        times=np.array([m["t"] for m in poses], dtype=np.float64),
        poses=np.array([m["pose"] for m in poses], dtype=np.float64).reshape(len(poses), 4, 4),
    )
    outcome = last.get("/trial/outcome")
    if outcome is not None:
        outcome = {**outcome}
        outcome.setdefault("failure_stage", None)
        outcome.setdefault("plan_ms", None)
    return TrialLog(
        metadata=metadata,
        cloud=cloud,
        primitives=primitives,
        grasps=grasps,
        joint_states=joint_states,
        object_poses=object_poses,
        events=events,
        outcome=outcome,
        topics=dict(sorted(counts.items())),
    )


__all__ = [
    "ARM_JOINT_NAMES",
    "FORMAT",
    "LOG_EPOCH_NS",
    "STAGES",
    "TOPIC_SCHEMAS",
    "JointStates",
    "ObjectPoses",
    "TrialLog",
    "TrialLogError",
    "TrialLogger",
    "package_versions",
    "read_trial_log",
]
