"""Loading and validating ``params.yaml``.

Every stage declares the keys it reads as a list of :class:`Field` and calls :func:`validate`
before doing any work, so a bad profile stops the stage at start with one line that names the
key and the allowed range.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import yaml


class ParamError(ValueError):
    """A malformed or out-of-range parameter; its message is one line naming the key."""


@dataclass(frozen=True)
class Field:
    """One parameter: dotted key, kind, and allowed range or choices.

    ``kind`` is one of ``int``, ``float``, ``bool``, ``str``, ``list``, ``ints``; for
    ``list`` the elements are checked against ``choices`` when given; ``ints`` is a non-empty
    list of integers each within ``lo``/``hi``. ``lo``/``hi`` are inclusive bounds.
    """

    key: str
    kind: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[Any, ...] | None = None


def load_params(path: str | Path = "params.yaml") -> dict[str, Any]:
    """Read a params file; raise :class:`ParamError` when it is missing or not a mapping."""
    path = Path(path)
    if not path.is_file():
        raise ParamError(f"{path}: params file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "invalid YAML"
        raise ParamError(f"{path}: not valid YAML ({first})") from None
    if not isinstance(data, dict):
        raise ParamError(f"{path}: top level must be a mapping of stage sections")
    return data


def lookup(params: dict[str, Any], key: str) -> Any:
    """Value at a dotted ``key``; :class:`ParamError` when a component is missing."""
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ParamError(f"params: missing key '{key}'")
        node = node[part]
    return node


def _range_text(field: Field) -> str:
    lo = "-inf" if field.lo is None else f"{field.lo:g}"
    hi = "inf" if field.hi is None else f"{field.hi:g}"
    return f"[{lo}, {hi}]"


def _check(field: Field, value: Any) -> None:
    key = field.key
    if field.kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"params: '{key}' must be true or false, got {value!r}")
        return
    if field.kind == "str":
        if not isinstance(value, str):
            raise ParamError(f"params: '{key}' must be a string, got {value!r}")
        if field.choices is not None and value not in field.choices:
            raise ParamError(f"params: '{key}' = {value!r} is not one of {list(field.choices)}")
        return
    if field.kind == "ints":
        ok = isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        if not ok or any((field.lo is not None and v < field.lo) or (field.hi is not None and v > field.hi) for v in value):
            raise ParamError(f"params: '{key}' must be a non-empty list of integers in {_range_text(field)}, got {value!r}")
        return
    if field.kind == "list":
        if not isinstance(value, list) or not value:
            raise ParamError(f"params: '{key}' must be a non-empty list, got {value!r}")
        if field.choices is not None:
            bad = [v for v in value if v not in field.choices]
            if bad:
                raise ParamError(
                    f"params: '{key}' has {bad!r}, allowed values are {list(field.choices)}"
                )
        if len(set(map(repr, value))) != len(value):
            raise ParamError(f"params: '{key}' lists a value twice: {value!r}")
        return
    if field.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"params: '{key}' must be an integer in {_range_text(field)}, got {value!r}")
    elif field.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"params: '{key}' must be a number in {_range_text(field)}, got {value!r}")
        if value != value:  # NaN
            raise ParamError(f"params: '{key}' must be a number in {_range_text(field)}, got nan")
    else:  # pragma: no cover - programming error in a schema
        raise ValueError(f"unknown field kind {field.kind!r} for {key}")
    if (field.lo is not None and value < field.lo) or (field.hi is not None and value > field.hi):
        raise ParamError(f"params: '{key}' = {value!r} is out of range {_range_text(field)}")


def validate(params: dict[str, Any], fields: Sequence[Field]) -> None:
    """Check every field; raise :class:`ParamError` on the first problem."""
    for field in fields:
        _check(field, lookup(params, field.key))
