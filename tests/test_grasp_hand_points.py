"""The point test of the hand (dsq.grasp.hand_points): cells that hold their points, and an
answer equal to testing every point against every face plane, for any cell size."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.grasp.hand import certain_collisions, load_panda_hand
from dsq.grasp.hand_points import PointCells, hand_reach, points_in_hand
from dsq.seeding import rng_for


def _brute_force(hand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray, tolerance: float) -> np.ndarray:
    """Every point against every link's face planes, one pose at a time."""
    transforms = hand.link_transforms(poses, openings)
    hit = np.zeros(len(poses), dtype=bool)
    for link, mesh in enumerate(hand.links):
        normals = mesh.face_normals
        offsets = np.einsum("fi,fi->f", normals, mesh.triangles[:, 0]) - tolerance
        for g in range(len(poses)):
            local = (points - transforms[g, link, :3, 3]) @ transforms[g, link, :3, :3]
            hit[g] |= bool(np.all(local @ normals.T <= offsets, axis=1).any())
    return hit


def _random_poses(count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 4, 4) gripper poses near the origin, random orientations."""
    quaternions = rng.normal(size=(count, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    w, x, y, z = quaternions.T
    rotations = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = rng.uniform(-0.2, 0.2, (count, 3))
    return poses


def test_cells_hold_their_points() -> None:
    points = rng_for(0, "cells").uniform(-0.1, 0.1, (2000, 3))
    cells = PointCells.of(points, 0.02)
    assert len(cells) == len(points) and cells.counts.sum() == len(points)
    np.testing.assert_array_equal(np.sort(cells.points, axis=0), np.sort(points, axis=0))  # a permutation
    owner = np.repeat(np.arange(len(cells.centres)), cells.counts)
    assert np.all(cells.starts == np.concatenate([[0], np.cumsum(cells.counts)[:-1]]))
    assert np.all(np.linalg.norm(cells.points - cells.centres[owner], axis=1) <= cells.radii[owner])
    assert np.all(np.abs(cells.points - cells.centres[owner]) <= 0.01 + 1e-12)  # inside its 2 cm cube
    assert np.all(cells.radii <= 0.01 * np.sqrt(3) + 1e-6)
    assert len(PointCells.of(np.zeros((0, 3)))) == 0


@pytest.mark.parametrize("tolerance", [0.0, 0.002])
def test_equals_every_point_against_every_plane_for_any_cell_size(tolerance: float) -> None:
    hand = load_panda_hand()
    rng = rng_for(1, "hand-points", tolerance)
    poses = _random_poses(60, rng)
    openings = rng.uniform(0.0, hand.max_opening, 60)
    # a dense slab (many points per cell) and a sparse cloud, both around the hands
    points = np.concatenate([rng.uniform([-0.03, -0.03, -0.005], [0.03, 0.03, 0.005], (1500, 3)),
                             rng.uniform(-0.2, 0.2, (40, 3))])
    expected = _brute_force(hand, poses, openings, points, tolerance)
    assert 0.2 < expected.mean() < 0.8
    for cell in (0.002, 0.01, 0.05):
        np.testing.assert_array_equal(points_in_hand(hand, poses, openings, PointCells.of(points, cell), tolerance),
                                      expected)
    np.testing.assert_array_equal(points_in_hand(hand, poses, openings, points, tolerance), expected)


def test_a_point_just_inside_or_outside_a_face() -> None:
    """A point a micrometre inside a finger's face is a hit, a micrometre outside is not,
    even in a cell that is mostly inside or outside."""
    hand = load_panda_hand()
    poses, openings = np.eye(4)[None], np.array([0.05])
    transforms = hand.link_transforms(poses, openings)[0, 1]  # the left finger
    mesh = hand.links[1]
    face = int(np.argmax(mesh.area_faces))
    normal, centre = mesh.face_normals[face], mesh.triangles[face].mean(axis=0)
    for offset, inside in ((-1e-6, True), (1e-6, False)):
        local = centre + offset * normal
        world = transforms[:3, :3] @ local + transforms[:3, 3]
        assert points_in_hand(hand, poses, openings, world[None])[0] == inside
        assert points_in_hand(hand, poses, openings, PointCells.of(world[None], 0.05))[0] == inside


def test_contains_the_inscribed_boxes() -> None:
    hand = load_panda_hand()
    poses, openings = np.eye(4)[None], np.array([0.05])
    points = rng_for(0, "hand-points").uniform([-0.06, -0.12, -0.16], [0.06, 0.12, 0.03], (800, 3))
    inside = np.array([points_in_hand(hand, poses, openings, p[None])[0] for p in points])
    sure = np.array([certain_collisions(hand, poses, openings, p[None])[0] for p in points])
    assert sure.any() and np.all(inside[sure]) and inside.sum() > sure.sum()
    assert points_in_hand(hand, poses.repeat(2, 0), np.array([0.05, 0.05]), points).all()
    assert not points_in_hand(hand, poses, openings, np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])).any()
    assert not points_in_hand(hand, poses[:0], openings[:0], points).any()


def test_hand_reach_bounds_every_vertex() -> None:
    hand = load_panda_hand()
    reach = hand_reach(hand)
    for opening in (0.0, hand.max_opening):
        for vertices in hand.link_vertices(np.eye(4)[None], np.array([opening])):
            assert np.linalg.norm(vertices[0], axis=1).max() <= reach + 1e-12


def test_within_reach_keeps_the_points_the_hand_can_touch() -> None:
    from dsq.grasp.hand_points import within_reach

    hand = load_panda_hand()
    reach = hand_reach(hand)
    around = np.array([[0.0, 0.0, 0.0], [0.05, 0.05, 0.05]])
    points = np.array([[0.05 + reach - 1e-6, 0.0, 0.0], [0.05 + reach + 1e-6, 0.0, 0.0], [-reach, -reach, -reach]])
    np.testing.assert_array_equal(within_reach(points, around, hand), points[[0, 2]])
