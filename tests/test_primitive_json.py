"""The DSQ record: JSON round trip, validation and frame changes."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.shape.implicit import inside
from dsq.shape.primitive import DSQ, primitives_from_json, primitives_to_json
from tests.conftest import GENERAL_SHAPES, random_pose


def test_json_round_trip() -> None:
    shapes = [DSQ(d.params, d.pose, label=f"part{i}", score=0.1 * i) for i, d in enumerate(GENERAL_SHAPES)]
    back = primitives_from_json(primitives_to_json(shapes))
    for a, b in zip(shapes, back):
        assert np.array_equal(a.params, b.params) and np.array_equal(a.pose, b.pose)
        assert a.label == b.label and a.score == pytest.approx(b.score)


def test_validate_names_the_parameter() -> None:
    with pytest.raises(ValueError, match="e1"):
        DSQ.from_named(a1=0.05, a2=0.05, a3=0.05, e1=2.5, e2=1.0).validate()
    with pytest.raises(ValueError, match="b \\* a1"):
        DSQ.from_named(a1=0.1, a2=0.05, a3=0.05, e1=1.0, e2=1.0, b=9.6).validate()
    DSQ.from_named(a1=0.1, a2=0.05, a3=0.05, e1=1.0, e2=1.0, b=9.4).validate()


def test_transformed_keeps_occupancy() -> None:
    rng = np.random.default_rng(0)
    d = GENERAL_SHAPES[3]
    t = random_pose(rng)
    pts = rng.uniform(-0.3, 0.3, size=(5000, 3))
    moved = pts @ t[:3, :3].T + t[:3, 3]
    assert np.array_equal(inside(d, pts), inside(d.transformed(t), moved))
