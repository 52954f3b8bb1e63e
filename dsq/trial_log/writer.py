"""The trial log writer: :class:`TrialLogger`, one MCAP file per trial, deterministic bytes."""

from __future__ import annotations

import base64
import contextlib
import json
from pathlib import Path
from types import TracebackType
from typing import Any, Sequence

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

import dsq
from dsq.atomic import atomic_file
from dsq.shape.primitive import DSQ
from dsq.trial_log.encode import (
    _DELETE_ALL,
    _GREEN,
    _IDENTITY_POSE,
    _INFO,
    _NO_LIFETIME,
    _PALETTE,
    _WARNING,
    _X_TO_Z,
    _array_of,
    _color,
    _encode,
    _finite,
    _fox_pose,
    _grasp,
    _jsonable,
    _matrix_json,
    _quaternion,
    _rigid,
    _stamp,
    _time_ns,
    package_versions,
)
from dsq.trial_log.schema import (
    ARM_JOINT_NAMES,
    FORMAT,
    MESH_RESOLUTION,
    OBJECT_FRAME,
    REQUIRED_METADATA,
    RESERVED_METADATA,
    TOPIC_SCHEMAS,
    WORLD_FRAME,
    TrialLogError,
)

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
