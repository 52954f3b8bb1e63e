"""Scoring an occupancy field (the completion network's output) against a mesh by voxel IoU."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from dsq.eval.evaluation import iou_completion_mesh


class _Ball:
    """An occupancy field with the completion's interface: a ball, or its upper half."""

    def __init__(self, centre: np.ndarray, radius: float, half: bool = False) -> None:
        self.centre, self.radius, self.half = centre, radius, half

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.centre - self.radius, self.centre + self.radius

    def occupancy(self, points: np.ndarray) -> np.ndarray:
        inside = np.linalg.norm(points - self.centre, axis=1) <= self.radius
        return inside & (points[:, 2] >= self.centre[2]) if self.half else inside


def test_a_field_scores_like_the_shape_it_describes() -> None:
    centre = np.array([0.1, -0.2, 0.3])
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.05).apply_translation(centre)
    assert iou_completion_mesh(_Ball(centre, 0.05), mesh, 64) > 0.97
    assert iou_completion_mesh(_Ball(centre, 0.05, half=True), mesh, 64) == pytest.approx(0.5, abs=0.03)
    # concentric: IoU (r1 / r2)³, and the grid spans both bounds
    assert iou_completion_mesh(_Ball(centre, 0.04), mesh, 64) == pytest.approx(0.8**3, abs=0.02)
    assert iou_completion_mesh(_Ball(centre, 0.0625), mesh, 64) == pytest.approx(0.8**3, abs=0.02)
