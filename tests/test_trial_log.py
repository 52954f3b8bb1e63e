"""Trial logs (dsq/sim/trial_log/): round trip, schemas, determinism, atomicity, bad files."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from dsq.shape.primitive import DSQ
from dsq.trial_log import (
    ARM_JOINT_NAMES,
    FORMAT,
    TOPIC_SCHEMAS,
    TrialLogError,
    TrialLogger,
    read_trial_log,
)

METADATA = {
    "trial_id": "t-0001",
    "seed": 7,
    "object": "mug_003",
    "class": "mug",
    "set": "test",
    "method": "sdsfn",
    "params": {"lift_height": 0.15, "views": [0, 3], "profile": "tiny"},
    "start_time": "2026-01-01T00:00:00Z",
}


def _pose(rng: np.random.Generator) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    pose[:3, 3] = rng.normal(scale=0.2, size=3)
    return pose


def _inputs() -> dict[str, Any]:
    rng = np.random.default_rng(0)
    dsqs = [
        DSQ.from_named(_pose(rng), "cylinder", a1=0.03, a2=0.03, a3=0.05, e1=0.1, e2=1.0),
        DSQ.from_named(_pose(rng), "truncated_torus", a1=0.01, a2=0.01, a3=0.04, e1=0.1, e2=1.0, b=20.0),
    ]
    dsqs[0].score = 0.0012
    candidates = [
        {"pose": _pose(rng).tolist(), "width": float(w), "score": float(s)}
        for w, s in zip(rng.uniform(0.01, 0.08, 5), rng.normal(size=5))
    ]
    times = np.arange(50) * 0.02
    return {
        "cloud": rng.normal(scale=0.05, size=(300, 3)),
        "dsqs": dsqs,
        "candidates": candidates,
        "chosen": candidates[2],
        "times": times,
        "q": rng.normal(size=(50, 7)),
        "widths": rng.uniform(0.0, 0.08, 50),
        "poses": np.stack([_pose(rng) for _ in times]),
        "events": [(0.0, "perceive", "cloud of 300 points"), (0.1, "recognise", "2 parts"),
                   (0.2, "plan", "5 candidates"), (0.3, "move", "pre-grasp"), (0.5, "grasp", "closed"),
                   (0.7, "lift", "lifted 0.15 m")],
    }


def _write(path: Path, inp: dict[str, Any]) -> None:
    with TrialLogger(path, METADATA) as log:
        log.cloud(0.0, inp["cloud"])
        log.primitives(0.1, inp["dsqs"])
        log.grasps(0.2, inp["candidates"], inp["chosen"])
        for t, q, w, pose in zip(inp["times"], inp["q"], inp["widths"], inp["poses"]):
            log.joint_state(t, q, w)
            log.object_pose(t, pose)
        for event in inp["events"]:
            log.event(*event)
        log.outcome(0.98, False, "lift", 12.5, {"lift_height": 0.03, "contacts": [True, False]})


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    inp = _inputs()
    path = tmp_path_factory.mktemp("trial") / "trial.mcap"
    _write(path, inp)
    return path, inp


def test_round_trip(written: tuple[Path, dict[str, Any]]) -> None:
    path, inp = written
    log = read_trial_log(path)

    assert log.metadata["format"] == FORMAT
    for key, value in METADATA.items():
        assert log.metadata[key] == value
    assert {"python", "dsq", "numpy"} <= set(log.metadata["versions"])

    assert log.cloud.dtype == np.float32
    np.testing.assert_array_equal(log.cloud, inp["cloud"].astype(np.float32))

    assert [d.to_json() for d in log.primitives] == [d.to_json() for d in inp["dsqs"]]
    assert log.primitives[0].score == 0.0012 and log.primitives[1].score is None

    assert log.grasps == {"t": 0.2, "candidates": inp["candidates"], "chosen": inp["chosen"]}

    js = log.joint_states
    assert js.names == ARM_JOINT_NAMES
    np.testing.assert_array_equal(js.times, inp["times"])
    np.testing.assert_array_equal(js.positions, inp["q"])
    np.testing.assert_array_equal(js.widths, inp["widths"])
    np.testing.assert_array_equal(log.object_poses.times, inp["times"])
    np.testing.assert_array_equal(log.object_poses.poses, inp["poses"])

    assert log.events == inp["events"]
    out = log.outcome
    assert out is not None
    assert (out["t"], out["success"], out["failure_stage"], out["plan_ms"]) == (0.98, False, "lift", 12.5)
    assert out["extra"] == {"lift_height": 0.03, "contacts": [True, False]}
    expected = {"perceive": 0.1, "recognise": 0.1, "plan": 0.1, "move": 0.2, "grasp": 0.2, "lift": 0.28}
    assert out["durations"] == pytest.approx(expected)

    assert log.topics == {
        "/cloud": 1, "/log": 7, "/scene/grasps": 1, "/scene/primitives": 1, "/tf": 50,
        "/trial/events": 6, "/trial/grasps": 1, "/trial/joint_states": 50, "/trial/metadata": 1,
        "/trial/object_pose": 50, "/trial/outcome": 1, "/trial/primitives": 1,
    }


def test_success_and_empty_fields_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "ok.mcap"
    with TrialLogger(path, {k: METADATA[k] for k in ("seed", "object", "class", "set", "method")}) as log:
        log.grasps(0.0, [], None)
        log.outcome(1.0, True, None, None)
    log = read_trial_log(path)
    assert log.cloud.shape == (0, 3) and log.primitives == []
    assert log.grasps == {"t": 0.0, "candidates": [], "chosen": None}
    assert log.joint_states.positions.shape == (0, 7) and log.object_poses.poses.shape == (0, 4, 4)
    assert log.outcome is not None
    out = log.outcome
    assert (out["success"], out["failure_stage"], out["plan_ms"]) == (True, None, None)
    assert log.metadata["params"] == {} and "start_time" not in log.metadata


# ---- schemas -------------------------------------------------------------------------------

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "boolean": lambda v: isinstance(v, bool),
}


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    """Minimal JSON Schema check: type, numeric enums, required keys, properties (and exact-name
    patternProperties), array items, base64 content."""
    if "oneOf" in schema:
        assert value in [alt["const"] for alt in schema["oneOf"]], where
        return
    assert _TYPES[schema["type"]](value), f"{where}: {type(value).__name__} is not {schema['type']}"
    if schema["type"] == "object":
        missing = [k for k in schema.get("required", []) if k not in value]
        assert not missing, f"{where}: missing {missing}"
        named = dict(schema.get("properties", {}))
        named.update({p.strip("^$"): s for p, s in schema.get("patternProperties", {}).items()})
        for key, sub in named.items():
            if key in value:
                _check(value[key], sub, f"{where}.{key}")
    elif schema["type"] == "array":
        for n in ("minItems", "maxItems"):
            if n in schema:
                assert (len(value) >= schema[n]) if n == "minItems" else (len(value) <= schema[n]), where
        for i, item in enumerate(value):
            _check(item, schema["items"], f"{where}[{i}]")
    elif schema.get("contentEncoding") == "base64":
        base64.b64decode(value, validate=True)


def _foxglove_parseable(schema: dict[str, Any], where: str) -> None:
    """The rules of Foxglove's JSON-schema parser (@foxglove/mcap-support parseJsonSchema):
    objects list ``properties``; every property has one supported type or numeric ``oneOf``;
    array items are scalars or objects (no arrays of arrays)."""
    assert schema["type"] == "object" and isinstance(schema["properties"], dict), where
    for name, sub in schema["properties"].items():
        if "oneOf" in sub:
            assert all(isinstance(alt["const"], int) for alt in sub["oneOf"]), f"{where}.{name}"
            continue
        assert sub["type"] in ("boolean", "string", "number", "integer", "object", "array"), f"{where}.{name}"
        if sub["type"] == "string":
            assert sub.get("contentEncoding") in (None, "base64"), f"{where}.{name}"
        if sub["type"] == "object":
            _foxglove_parseable(sub, f"{where}.{name}")
        if sub["type"] == "array":
            items = sub["items"]
            assert items["type"] in ("boolean", "string", "number", "integer", "object"), f"{where}.{name}"
            if items["type"] == "object":
                _foxglove_parseable(items, f"{where}.{name}[]")


def test_plain_mcap_reader_schemas_and_messages(written: tuple[Path, dict[str, Any]]) -> None:
    path, _ = written
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            parsed = json.loads(schema.data)
            assert parsed == TOPIC_SCHEMAS[channel.topic] and parsed["title"] == schema.name
            _foxglove_parseable(parsed, schema.name)
        seen = set()
        for schema, channel, message in reader.iter_messages():
            assert message.log_time == message.publish_time
            _check(json.loads(message.data), json.loads(schema.data), channel.topic)
            seen.add(channel.topic)
    assert seen == set(TOPIC_SCHEMAS)
    names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
    foxglove = {"foxglove.PointCloud", "foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.Log"}
    assert foxglove <= names


def test_messages_validate_with_a_full_json_schema_validator(written: tuple[Path, dict[str, Any]]) -> None:
    """When ``jsonschema`` happens to be installed (it is not a dependency), validate fully."""
    jsonschema = pytest.importorskip("jsonschema")
    path, _ = written
    validators: dict[str, Any] = {}
    with open(path, "rb") as stream:
        for schema, _, message in make_reader(stream).iter_messages():
            if schema.name not in validators:
                parsed = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(parsed)
                validators[schema.name] = jsonschema.Draft202012Validator(parsed)
            data = json.loads(message.data)
            for entity in data.get("entities", []):  # the mesh points all share one schema: 50 do
                for tri in entity.get("triangles", []):
                    tri["points"], tri["indices"] = tri["points"][:50], tri["indices"][:48]
            validators[schema.name].validate(data)
    with pytest.raises(jsonschema.ValidationError):
        validators["dsq.ObjectPose"].validate({"t": 0.0, "frame_id": "world", "pose": [[1.0]]})


def test_foxglove_messages_are_consistent(written: tuple[Path, dict[str, Any]]) -> None:
    """The scene and /tf say what the project topics say."""
    path, inp = written
    with open(path, "rb") as stream:
        messages = {}
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    t0, tf = messages["/tf"][3]
    transform = tf["transforms"][0]
    assert t0 == round(inp["times"][3] * 1e9) and transform["timestamp"]["nsec"] == t0
    q = transform["rotation"]
    rot = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    np.testing.assert_allclose(rot, inp["poses"][3][:3, :3], atol=1e-12)
    scene = messages["/scene/primitives"][0][1]
    assert [e["id"] for e in scene["entities"]] == ["dsq/0", "dsq/1"]
    tri = scene["entities"][0]["triangles"][0]
    assert len(tri["indices"]) % 3 == 0 and max(tri["indices"]) < len(tri["points"])
    grasps = messages["/scene/grasps"][0][1]["entities"]
    assert len(grasps[0]["arrows"]) == 5 and grasps[1]["id"] == "grasps/chosen"
    # The chosen arrow points along the gripper's approach axis z and ends at its origin.
    arrow = grasps[1]["arrows"][0]
    o = arrow["pose"]["orientation"]
    direction = Rotation.from_quat([o["x"], o["y"], o["z"], o["w"]]).apply([1.0, 0.0, 0.0])
    chosen = np.asarray(inp["chosen"]["pose"])
    np.testing.assert_allclose(direction, chosen[:3, 2], atol=1e-12)
    tail = np.array([arrow["pose"]["position"][k] for k in "xyz"])
    length = arrow["shaft_length"] + arrow["head_length"]
    np.testing.assert_allclose(tail + length * direction, chosen[:3, 3], atol=1e-12)


# ---- determinism, atomicity, errors ---------------------------------------------------------


def test_same_inputs_give_identical_bytes(tmp_path: Path, written: tuple[Path, dict[str, Any]]) -> None:
    path, inp = written
    again = tmp_path / "again.mcap"
    _write(again, inp)
    assert again.read_bytes() == path.read_bytes()


def test_exception_inside_context_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "trial.mcap"
    with pytest.raises(RuntimeError):
        with TrialLogger(path, METADATA) as log:
            log.joint_state(0.0, np.zeros(7), 0.04)
            raise RuntimeError("simulation crashed")
    assert list(tmp_path.iterdir()) == []


def test_bad_input_is_refused_without_leaving_a_file(tmp_path: Path) -> None:
    with pytest.raises(TrialLogError, match="missing method"):
        TrialLogger(tmp_path / "a.mcap", {k: v for k, v in METADATA.items() if k != "method"})
    with pytest.raises(TrialLogError, match="shape"):
        with TrialLogger(tmp_path / "b.mcap", METADATA) as log:
            log.joint_state(0.0, np.zeros(6), 0.04)
    with pytest.raises(TrialLogError, match="finite"):
        with TrialLogger(tmp_path / "c.mcap", METADATA) as log:
            log.cloud(-1.0, np.zeros((3, 3)))
    with pytest.raises(TrialLogError, match="failure_stage"):
        with TrialLogger(tmp_path / "d.mcap", METADATA) as log:
            log.outcome(1.0, False, None, 3.0)
    assert list(tmp_path.iterdir()) == []


def _one_line_error(path: Path) -> str:
    with pytest.raises(TrialLogError) as info:
        read_trial_log(path)
    text = str(info.value)
    assert "\n" not in text and str(path) in text
    return text


def test_bad_files_give_one_line_errors(tmp_path: Path, written: tuple[Path, dict[str, Any]]) -> None:
    path, _ = written
    data = path.read_bytes()
    assert "not found" in _one_line_error(tmp_path / "missing.mcap")
    (tmp_path / "garbage.mcap").write_bytes(b"this is not an mcap file at all" * 10)
    assert "corrupt" in _one_line_error(tmp_path / "garbage.mcap")
    (tmp_path / "truncated.mcap").write_bytes(data[: len(data) // 2])
    assert "corrupt" in _one_line_error(tmp_path / "truncated.mcap")
    flipped = bytearray(data)
    for i in range(200, 2000, 97):  # inside the first chunk's compressed data
        flipped[i] ^= 0xFF
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    assert "corrupt" in _one_line_error(tmp_path / "flipped.mcap")


def test_other_mcap_is_not_a_trial_log(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b'{"type":"object","properties":{}}')
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, 0, b"{}", 0)
        writer.finish()
    assert "not a dsq trial log" in _one_line_error(path)


def test_joint_names_match_the_robot() -> None:
    from dsq.sim.panda import ARM_JOINTS

    assert ARM_JOINT_NAMES == ARM_JOINTS
