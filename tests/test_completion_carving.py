"""The view's free space from points and viewpoint alone, in closed form on a wall."""

from __future__ import annotations

import numpy as np

from dsq.completion.carving import FreeSpace
from dsq.completion.frame import view_frame
from dsq.estimate.visibility import FREE_MARGIN


def test_a_wall_seen_head_on() -> None:
    # a 10 x 10 cm wall at z = 0.5, seen from the origin along +z
    u, v = np.meshgrid(np.linspace(-0.05, 0.05, 41), np.linspace(-0.05, 0.05, 41))
    wall = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 0.5)])
    viewpoint = np.zeros(3)
    free = FreeSpace(wall, viewpoint, view_frame(wall, viewpoint).rotation)
    queries = np.array([
        [0.0, 0.0, 0.4],                       # in front of the wall: seen empty
        [0.0, 0.0, 0.5 - 2 * FREE_MARGIN],     # just in front, beyond the margin: empty
        [0.0, 0.0, 0.5 - 0.5 * FREE_MARGIN],   # within the margin: not
        [0.0, 0.0, 0.6],                       # behind the wall: unseen
        [0.2, 0.0, 0.6],                       # beside the silhouette: the ray passed: empty
        [0.0, 0.0, -0.1],                      # behind the camera: not
    ])
    np.testing.assert_array_equal(free.seen_empty(queries), [True, True, False, False, True, False])
