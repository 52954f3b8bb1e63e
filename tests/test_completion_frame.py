"""The completion network's view frame: round trips, the viewing axis, the table's code."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.completion.frame import view_frame
from dsq.estimate.table import TablePlane


def _cloud(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(scale=0.03, size=(400, 3)) + np.array([0.5, 0.1, 0.05])


def test_round_trip_and_axes() -> None:
    rng = np.random.default_rng(0)
    points = _cloud(rng)
    viewpoint = np.array([1.2, 0.0, 0.6])
    frame = view_frame(points, viewpoint)
    np.testing.assert_allclose(frame.from_frame(frame.to_frame(points)), points, atol=1e-12)
    np.testing.assert_allclose(frame.rotation @ frame.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame.rotation) == pytest.approx(1.0)
    # the centroid is the origin, the viewpoint lies on the frame's -z axis
    np.testing.assert_allclose(frame.to_frame(points).mean(axis=0), 0.0, atol=1e-12)
    eye = frame.to_frame(viewpoint[None])[0]
    np.testing.assert_allclose(eye[:2], 0.0, atol=1e-12)
    assert eye[2] < 0
    # unit length: the 95th percentile of the distances to the centroid
    assert np.percentile(np.linalg.norm(frame.to_frame(points), axis=1), 95) == pytest.approx(1.0)
    np.testing.assert_array_equal(frame.table_code, 0.0)


def test_table_code_describes_the_plane_in_the_frame() -> None:
    rng = np.random.default_rng(1)
    points = _cloud(rng)
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.02)  # z = -0.02
    frame = view_frame(points, np.array([1.2, 0.0, 0.6]), table)
    on_plane = np.column_stack([rng.uniform(0, 1, 50), rng.uniform(-1, 1, 50), np.full(50, -0.02)])
    normal, offset, flag = frame.table_code[:3], frame.table_code[3], frame.table_code[4]
    np.testing.assert_allclose(frame.to_frame(on_plane) @ normal + offset, 0.0, atol=1e-5)
    assert flag == 1.0
    # with a table the frame's y points down the normal (the image's down)
    assert normal[1] < -0.5
    above = frame.to_frame(np.array([[0.5, 0.0, 0.3]]))[0]
    assert above @ normal + offset > 0


def test_viewpoint_at_the_centroid_is_refused() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="viewpoint"):
        view_frame(points, points.mean(axis=0))
