"""Reading a trial log back: :func:`read_trial_log` → :class:`TrialLog`."""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from dsq.shape.primitive import DSQ
from dsq.trial_log.schema import ARM_JOINT_NAMES, FORMAT, METADATA_SCHEMA, TrialLogError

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
    return TrialLog(metadata=metadata, cloud=cloud, primitives=primitives, grasps=grasps, joint_states=joint_states,
                    object_poses=object_poses, events=events, outcome=outcome, topics=dict(sorted(counts.items())))
