"""Shared fixtures: a set of DSQs spanning the §2 ranges and the exact primitives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsq.shape.primitive import DSQ


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A random proper rigid transform (4, 4)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    pose = np.eye(4)
    pose[:3, :3] = q
    pose[:3, 3] = rng.uniform(-0.2, 0.2, size=3)
    return pose


#: The exact primitives of DESIGN.md §2 with their closed-form volumes (m³).
EXACT_PRIMITIVES: dict[str, tuple[dict[str, float], float]] = {
    "box": (dict(a1=0.03, a2=0.04, a3=0.05, e1=0.1, e2=0.1), 0.06 * 0.08 * 0.10),
    "ellipsoid": (dict(a1=0.03, a2=0.04, a3=0.05, e1=1.0, e2=1.0), 4 / 3 * math.pi * 0.03 * 0.04 * 0.05),
    "cylinder": (dict(a1=0.03, a2=0.03, a3=0.06, e1=0.1, e2=1.0), math.pi * 0.03**2 * 0.12),
    "truncated_cone": (
        dict(a1=0.03, a2=0.03, a3=0.05, e1=0.1, e2=1.0, k=(0.02 - 0.04) / 0.06),
        math.pi * 0.10 / 3 * (0.04**2 + 0.04 * 0.02 + 0.02**2),
    ),
    "cone": (dict(a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1.0, k=-1.0), math.pi * 0.04**2 * 0.10 / 3),
    "truncated_torus": (
        dict(a1=0.012, a2=0.012, a3=0.06 * 2.0 / 2, e1=0.1, e2=1.0, b=1 / 0.06),
        math.pi * 0.012**2 * 0.06 * 2.0,
    ),
}


def _general_shapes() -> list[DSQ]:
    rng = np.random.default_rng(7)
    shapes = []
    for _ in range(12):
        a = rng.uniform(0.01, 0.15, size=3)
        k = rng.uniform(-0.9, 0.9)
        # The whole tapered cross-section stays on the near side of the bending axis, and
        # bending angles stay within ±π (beyond, the shape overlaps itself: no unique inverse).
        b_max = min(0.9 / (max(a[0], a[1]) * (1 + abs(k))), 0.95 * math.pi / a[2])
        shapes.append(
            DSQ.from_named(
                pose=random_pose(rng),
                a1=a[0], a2=a[1], a3=a[2],
                e1=rng.uniform(0.1, 1.9), e2=rng.uniform(0.1, 1.9),
                k=k, b=rng.uniform(0.0, b_max), alpha=rng.uniform(-math.pi, math.pi),
            )
        )
    return shapes


GENERAL_SHAPES = _general_shapes()


@pytest.fixture(params=range(len(GENERAL_SHAPES)), ids=lambda i: f"shape{i}")
def general_dsq(request: pytest.FixtureRequest) -> DSQ:
    return GENERAL_SHAPES[request.param]
