"""The trial log's format: its constants, error class and the JSON Schema of every topic
(faithful subsets of the Foxglove schemas, plus the project's own)."""

from __future__ import annotations

from typing import Any, Sequence

from dsq.errors import DsqError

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
