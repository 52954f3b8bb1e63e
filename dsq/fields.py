"""The parameter field, the parameter error and the dotted lookup: the floor under the params
schema (:mod:`dsq.params_schema`), the typed settings built from it and their validation
(:mod:`dsq.config`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dsq.errors import DsqError

__all__ = ["Field", "ParamError", "lookup"]


class ParamError(DsqError):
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


def lookup(params: Any, key: str) -> Any:
    """Value at a dotted ``key``; :class:`ParamError` when a component is missing."""
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ParamError(f"params: missing key '{key}'")
        node = node[part]
    return node
