"""The thesis's reference figures (``references/thesis.yaml``), printed beside ours."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from dsq.errors import DsqError

#: Our method names → the file's keys, per table.
TABLE_KEYS = {"primitives": "table_4_1", "objects": "table_4_2"}


class ThesisFileError(DsqError):
    """A malformed reference file (one-line message)."""


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _grasp(robot: Any, path: Path) -> dict[str, Any] | None:
    """``table_4_3.real_robot``: totals, and per object the successes out of ``trials_per_object``."""
    if robot is None:
        return None
    where = f"{path}: 'table_4_3.real_robot'"
    if not isinstance(robot, dict) or not all(isinstance(robot.get(k), int) for k in ("successes", "trials")):
        raise ThesisFileError(f"{where} needs integer 'successes' and 'trials'")
    out: dict[str, Any] = {"successes": robot["successes"], "trials": robot["trials"]}
    per_object = robot.get("per_object")
    if per_object is not None:
        each = robot.get("trials_per_object")
        if not isinstance(per_object, dict) or not isinstance(each, int) or each <= 0:
            raise ThesisFileError(f"{where}: 'per_object' needs a mapping and a positive 'trials_per_object'")
        for name, value in per_object.items():
            if not isinstance(value, int) or not 0 <= value <= each:
                raise ThesisFileError(f"{where}.per_object.{name} = {value!r} is not a count in [0, {each}]")
        if sum(per_object.values()) != out["successes"] or each * len(per_object) != out["trials"]:
            raise ThesisFileError(f"{where}: the per-object counts do not add up to {out['successes']}/{out['trials']}")
        out["per_object"], out["trials_per_object"] = dict(per_object), each
    return out


def load_thesis(path: Path) -> dict[str, Any]:
    """The reference figures: ``{"primitives": {method: {class: IoU or None}}, "objects": …,
    "times": {table: {method: seconds}}, "grasp": {"successes", "trials", ["per_object",
    "trials_per_object"]} or None}``; IoUs are checked to lie in [0, 1], times to be positive,
    and the per-object grasp counts to add up to the totals."""
    if not Path(path).is_file():
        raise ThesisFileError(f"reference figures not found: {path}")
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except yaml.YAMLError as exc:
        raise ThesisFileError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    out: dict[str, Any] = {}
    for table, key in TABLE_KEYS.items():
        methods = data.get(key) or {}
        if not isinstance(methods, dict):
            raise ThesisFileError(f"{path}: '{key}' must map methods to per-class values")
        out[table] = {}
        for method, values in methods.items():
            if not isinstance(values, dict):
                raise ThesisFileError(f"{path}: '{key}.{method}' must map classes to IoU values")
            for cls, value in values.items():
                ok = value is None or (_number(value) and 0 <= value <= 1)
                if not ok:
                    raise ThesisFileError(f"{path}: '{key}.{method}.{cls}' = {value!r} is not an IoU in [0, 1] or null")
            out[table][method] = {c: (None if v is None else float(v)) for c, v in values.items()}
    out["times"] = {}
    for table, key in TABLE_KEYS.items():
        times = (data.get("times_s") or {}).get(key) or {}
        for method, value in times.items():
            if not (_number(value) and value > 0):
                raise ThesisFileError(f"{path}: 'times_s.{key}.{method}' = {value!r} is not a positive time in seconds")
        out["times"][table] = {m: float(v) for m, v in times.items()}
    out["grasp"] = _grasp((data.get("table_4_3") or {}).get("real_robot"), Path(path))
    return out


def thesis_mean(thesis: dict[str, Any], table: str, method: str) -> float | None:
    """The mean of a method's per-class values, or None unless every class is given."""
    values = list(thesis.get(table, {}).get(method, {}).values())
    if not values or any(v is None for v in values):
        return None
    return sum(values) / len(values)


def thesis_value(thesis: dict[str, Any], table: str, method: str, cls: str) -> float | None:
    """One reference IoU, or None when the file does not give it."""
    return thesis.get(table, {}).get(method, {}).get(cls)
