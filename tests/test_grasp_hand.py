"""The Panda hand model and its collision tests: URDF geometry, finger placement, the table
half-space, the object (fcl), containment, and the sound pre-filter."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.grasp.hand import (
    ObjectCollider,
    certain_collisions,
    inscribed_box,
    load_panda_hand,
    table_collisions,
)
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface
from tests.conftest import SIDE, TOP_DOWN, box_on_table, rigid


def test_urdf_geometry() -> None:
    hand = load_panda_hand()
    assert hand.max_opening == pytest.approx(0.08)
    assert hand.left_origin[2, 3] == pytest.approx(0.0584)
    assert np.allclose(hand.left_axis, [0, 1, 0]) and np.allclose(hand.right_axis, [0, -1, 0])
    assert np.allclose(hand.right_collision[:3, :3], np.diag([-1, -1, 1]), atol=1e-9)
    # The links are convex: each hull keeps the original mesh's volume (checked in load).
    assert hand.palm.is_watertight and hand.finger.is_watertight
    # The inner pads (y ≈ 0 in the finger frame) centre on Franka's 0.1034 m TCP.
    v = hand.finger.vertices
    pad = v[np.abs(v[:, 1]) < 1e-3]
    centre = hand.left_origin[2, 3] + 0.5 * (pad[:, 2].min() + pad[:, 2].max())
    assert centre == pytest.approx(hand.tcp_offset, abs=1e-3)


def test_fingers_open_to_the_requested_width() -> None:
    hand = load_panda_hand()
    pose = rigid(TOP_DOWN, [0.1, 0.2, 0.3])
    for opening in (0.0, 0.03, 0.08):
        palm, left, right = hand.link_vertices(pose[None], [opening])
        local = [(v[0] - pose[:3, 3]) @ pose[:3, :3] for v in (palm, left, right)]
        # Inner pads face each other across the closing axis y at ±opening/2.
        assert local[1][:, 1].min() == pytest.approx(opening / 2, abs=2e-4)
        assert local[2][:, 1].max() == pytest.approx(-opening / 2, abs=2e-4)
        # Fingertips reach 8.8 mm past the gripper origin; the palm stays behind it.
        assert local[1][:, 2].max() == pytest.approx(0.1122 - 0.1034, abs=2e-4)
        assert local[0][:, 2].max() < -0.03
    # Openings beyond the stroke are clipped to it.
    _, left, _ = hand.link_vertices(pose[None], [0.2])
    assert ((left[0] - pose[:3, 3]) @ pose[:3, :3])[:, 1].min() == pytest.approx(0.04, abs=2e-4)


def test_table_rejects_the_hand_below_the_plane() -> None:
    hand = load_panda_hand()
    # Top-down at centre height h: the fingertips end 8.8 mm below h.
    heights = np.array([0.02, 0.0095, 0.008, 0.0])
    poses = np.stack([rigid(TOP_DOWN, [0, 0, h]) for h in heights])
    hit = table_collisions(hand, poses, np.full(4, 0.05), [0, 0, 0], [0, 0, 1], margin=0.0)
    assert list(hit) == [False, False, True, True]
    # Approaching from below the table (z up) puts the palm underground.
    up = np.column_stack([np.cross([1.0, 0, 0], [0, 0, 1.0]), [1.0, 0, 0], [0, 0, 1.0]])
    assert table_collisions(hand, rigid(up, [0, 0, 0.05])[None], [0.05], [0, 0, 0], [0, 0, 1])[0]
    # A tilted table: the same grasp, tipped over with its table, keeps its verdict.
    tilt = np.array([[1, 0, 0], [0, np.cos(0.7), -np.sin(0.7)], [0, np.sin(0.7), np.cos(0.7)]])
    tipped = np.stack([rigid(tilt @ TOP_DOWN, tilt @ [0, 0, h]) for h in heights])
    tipped_hit = table_collisions(hand, tipped, np.full(4, 0.05), [0, 0, 0], tilt @ [0, 0, 1], 0.0)
    assert list(tipped_hit) == list(hit)


def test_top_down_grasp_on_a_small_box_is_accepted() -> None:
    box = box_on_table(0.04, 0.05, 0.06)
    hand = load_panda_hand()
    collider = ObjectCollider([box], hand)
    pose = rigid(TOP_DOWN, [0, 0, 0.045])  # contacts on the ±x faces, 4.5 cm up
    opening = np.array([0.04 + 0.005])
    assert not collider.collisions(pose[None], opening)[0]
    assert not table_collisions(hand, pose[None], opening, [0, 0, 0], [0, 0, 1])[0]


def test_object_collisions_fingers_palm_and_containment() -> None:
    hand = load_panda_hand()
    box = box_on_table(0.04, 0.05, 0.06)
    collider = ObjectCollider([box], hand)
    poses = np.stack([
        rigid(TOP_DOWN, [0, 0, 0.045]),  # fingers closed below the width: inside the box
        rigid(TOP_DOWN, [0, 0, 0.015]),  # palm 3.7 cm above the origin: through the top
        rigid(TOP_DOWN, [0.0225 + 0.012, 0, 0.045]),  # one finger inside the box
        rigid(SIDE, [0, 0, 0.03]),  # side grasp: fingers clear, palm 12 mm off the −y face
    ])
    openings = np.array([0.03, 0.045, 0.045, 0.045])
    assert list(collider.collisions(poses, openings)) == [True, True, True, False]
    # The same side grasp pushed 2 cm deeper: the palm enters the −y face.
    side_deep = rigid(SIDE, [0, 0.02, 0.03])
    assert collider.collisions(side_deep[None], [0.045])[0]

    # A bead wholly inside the palm: no surface crosses, containment catches it.
    pose = rigid(TOP_DOWN, [0, 0, 0.3])
    palm_centre = pose[:3, :3] @ (0.5 * hand.palm_box.sum(axis=0) - [0, 0, hand.tcp_offset]) + pose[:3, 3]
    bead = DSQ.from_named(pose=rigid(np.eye(3), palm_centre), a1=0.005, a2=0.005, a3=0.005, e1=1.0, e2=1.0)
    assert ObjectCollider([bead], hand).collisions(pose[None], [0.05])[0]
    # A big block swallowing the palm whole: containment of the link in the part.
    block = DSQ.from_named(pose=rigid(np.eye(3), palm_centre), a1=0.2, a2=0.2, a3=0.2, e1=0.1, e2=0.1)
    assert ObjectCollider([block], hand).collisions(pose[None], [0.05])[0]


def test_prefilter_is_sound() -> None:
    """Whatever the inscribed boxes reject, the exact check rejects too."""
    rng = np.random.default_rng(0)
    hand = load_panda_hand()
    box = box_on_table(0.04, 0.05, 0.12)
    points, _ = sample_surface(box, 500, rng)
    origins = rng.uniform([-0.05, -0.05, 0.0], [0.05, 0.05, 0.2], (300, 3))
    poses = np.stack([rigid(TOP_DOWN, o) for o in origins])
    openings = rng.uniform(0.0, 0.08, 300)
    certain = certain_collisions(hand, poses, openings, points)
    exact = ObjectCollider([box], hand).collisions(poses, openings)
    assert certain.any() and not (certain & ~exact).any()
    # And the inscribed boxes are inside their hulls.
    for mesh in (hand.palm, hand.finger):
        lo, hi = inscribed_box(mesh)
        corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), -1).reshape(-1, 3)
        normals = mesh.face_normals
        offsets = np.einsum("fi,fi->f", normals, mesh.triangles[:, 0])
        assert (corners @ normals.T <= offsets + 1e-9).all()
