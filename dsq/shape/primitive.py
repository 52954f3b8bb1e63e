"""A posed deformable superquadric and its JSON form (DESIGN.md §2).

Parameter vector order, everywhere in the project: ``a1, a2, a3, e1, e2, k, b, alpha``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

PARAM_NAMES: tuple[str, ...] = ("a1", "a2", "a3", "e1", "e2", "k", "b", "alpha")

#: Allowed ranges (inclusive); ``b`` is further limited to ``b * a1 < 0.95``.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "a1": (0.005, 0.3),
    "a2": (0.005, 0.3),
    "a3": (0.005, 0.3),
    "e1": (0.1, 1.9),
    "e2": (0.1, 1.9),
    "k": (-1.0, 1.0),
    "b": (0.0, 190.0),
    "alpha": (-np.pi, np.pi),
}


@dataclass
class DSQ:
    """One deformable superquadric: ``params`` (8,) in :data:`PARAM_NAMES` order and ``pose``
    (4, 4), the map from canonical coordinates into the reporting frame."""

    params: np.ndarray
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    label: str = ""
    score: float | None = None

    def __post_init__(self) -> None:
        self.params = np.asarray(self.params, dtype=np.float64).reshape(8)
        self.pose = np.asarray(self.pose, dtype=np.float64).reshape(4, 4)

    @classmethod
    def from_named(cls, pose: np.ndarray | None = None, label: str = "", **named: float) -> "DSQ":
        """Build from keyword parameters; ``k``, ``b`` and ``alpha`` default to 0."""
        values = {"k": 0.0, "b": 0.0, "alpha": 0.0, **named}
        missing = [n for n in PARAM_NAMES if n not in values]
        if missing:
            raise ValueError(f"DSQ is missing parameters {missing}")
        params = np.array([values[n] for n in PARAM_NAMES], dtype=np.float64)
        return cls(params, np.eye(4) if pose is None else pose, label)

    def named(self) -> dict[str, float]:
        """Parameters as a name → value mapping."""
        return {n: float(v) for n, v in zip(PARAM_NAMES, self.params)}

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first parameter outside the §2 ranges."""
        for name, value in self.named().items():
            lo, hi = PARAM_RANGES[name]
            if not (lo - 1e-6 <= value <= hi + 1e-6):  # float32 network outputs round
                raise ValueError(f"DSQ parameter {name} = {value:g} is outside [{lo:g}, {hi:g}]")
        if self.params[6] * self.params[0] >= 0.95:
            raise ValueError("DSQ bending b must satisfy b * a1 < 0.95")
        rot = self.pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise ValueError("DSQ pose rotation is not a proper rotation matrix")

    def transformed(self, transform: np.ndarray) -> "DSQ":
        """The same shape expressed in another frame: ``pose ← transform @ pose``."""
        return DSQ(self.params.copy(), np.asarray(transform) @ self.pose, self.label, self.score)

    def to_json(self) -> dict[str, Any]:
        """The DESIGN.md §2 JSON dictionary."""
        out: dict[str, Any] = {
            "params": self.named(),
            "pose": [[float(v) for v in row] for row in self.pose],
            "label": self.label,
        }
        if self.score is not None:
            out["score"] = float(self.score)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "DSQ":
        """Parse the §2 JSON dictionary (``alpha`` may be omitted)."""
        named = dict(data["params"])
        named.setdefault("alpha", 0.0)
        dsq = cls.from_named(np.asarray(data.get("pose", np.eye(4)), float), data.get("label", ""), **named)
        if data.get("score") is not None:
            dsq.score = float(data["score"])
        return dsq


def primitives_to_json(dsqs: Sequence[DSQ]) -> str:
    """Serialise a list of DSQs as ``{"primitives": [...]}``."""
    return json.dumps({"primitives": [d.to_json() for d in dsqs]})


def primitives_from_json(text: str) -> list[DSQ]:
    """Inverse of :func:`primitives_to_json`; also accepts a bare list."""
    data = json.loads(text)
    items = data["primitives"] if isinstance(data, dict) else data
    return [DSQ.from_json(item) for item in items]
