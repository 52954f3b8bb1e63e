"""Concave creases (dsq.scene.creases) and the pixel graph they cut (depth_components): closed
forms of the fold measure on planes, valleys, ridges and a sphere, the barrier's labels, the
merging of slivers, and a pile that only the creases part."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from dsq.render.camera import Intrinsics
from dsq.scene.creases import CREASE_STEP, concavity, crease_pixels
from dsq.scene.segmentation import depth_components, segment_depth
from dsq.scene.synthetic import KINECT_NFOV, mask_ious, orbit_pose, render_tabletop
from dsq.seeding import rng_for

K = Intrinsics(64, 48, 500.0, 500.0, 31.0, 23.0)


def _rays() -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of K the ray's direction (x/z, y/z), each (H, W)."""
    v, u = np.mgrid[0:K.height, 0:K.width]
    return (u - K.cx) / K.fx, (v - K.cy) / K.fy


def _plane_depth(normal: np.ndarray, offset: float) -> np.ndarray:
    """(H, W) depth of the plane n·p = offset seen through every pixel of K."""
    a, b = _rays()
    return offset / (normal[0] * a + normal[1] * b + normal[2])


def _fold(theta: float, sign: float) -> np.ndarray:
    """(H, W) depth of two half-planes through the point (0, 0, 0.8) m meeting along the line
    x = 0 (the column through cx), each tilted by ``theta`` from facing the camera: a valley
    (``sign`` −1, the fold farthest) or a ridge (+1)."""
    a, _ = _rays()
    # z = z0 + sign·tan(theta)·|x| with x = a·z  →  z = z0 / (1 − sign·tan(theta)·|a|)
    return 0.8 / (1.0 - sign * math.tan(theta) * np.abs(a))


def test_a_plane_measures_zero_whatever_the_perspective() -> None:
    normal = np.array([0.3, -0.4, 1.0])
    normal /= np.linalg.norm(normal)
    depth = _plane_depth(normal, 0.7)
    mask = np.ones(depth.shape, dtype=bool)
    exact = concavity(depth, mask, K, smoothing=0.0)
    assert np.max(np.abs(exact)) < 1e-9
    # Smoothing a plane's depth (not affine in the pixels) leaves a trace far below a crease,
    # the most where the smoothing's window is cut by the edge of the mask.
    smoothed = concavity(depth, mask, K)
    assert np.max(np.abs(smoothed[8:-8, 8:-8])) < 1e-3
    assert np.max(np.abs(smoothed)) < 0.1


@pytest.mark.parametrize("theta", [math.radians(15.0), math.radians(30.0), math.radians(45.0)])
def test_a_valley_measures_the_tangent_of_its_half_fold_and_a_ridge_no_valley(theta: float) -> None:
    mask = np.ones((K.height, K.width), dtype=bool)
    crease_column = int(K.cx)
    valley = concavity(_fold(theta, -1.0), mask, K, smoothing=0.0)
    # At the fold, the test along the row sees both sides at one depth: deviation a·tan(theta)
    # over the half chord a (module docstring).
    _, b = _rays()
    # ... times the length of the ray (x/z, y/z, 1): the fold's bisector is the optical axis.
    expected = math.tan(theta) * np.hypot(1.0, b[:, crease_column])
    np.testing.assert_allclose(valley[5:-5, crease_column], expected[5:-5], rtol=1e-9)
    # More than a step off the fold, all three points lie on one plane.
    off = np.abs(np.arange(K.width) - crease_column) > CREASE_STEP
    assert np.max(np.abs(valley[:, off])) < 1e-9
    ridge = concavity(_fold(theta, 1.0), mask, K, smoothing=0.0)
    # A ridge folds towards the camera: no direction measures a valley (along the ridge, 0).
    assert np.max(ridge) < 1e-9 and not crease_pixels(_fold(theta, 1.0), mask, K).any()


def test_a_sphere_is_convex_everywhere() -> None:
    a, b = _rays()
    centre, radius = np.array([0.0, 0.0, 0.6]), 0.05
    # Nearest intersection of the ray t·(a, b, 1) with the sphere.
    d = np.stack([a, b, np.ones_like(a)], axis=-1)
    dd, dc = np.sum(d * d, axis=-1), d @ centre
    disc = dc**2 - dd * (centre @ centre - radius**2)
    mask = disc > 0.0
    depth = np.where(mask, (dc - np.sqrt(np.maximum(disc, 0.0))) / dd, 0.0)
    measure = concavity(depth, mask, K, smoothing=0.0)
    assert mask.sum() > 1000 and np.all(measure[mask] <= 1e-9)
    assert not crease_pixels(depth, mask, K).any()


def test_a_crease_splits_the_graph_and_every_barrier_pixel_joins_its_side() -> None:
    depth = _fold(math.radians(35.0), -1.0)
    mask = np.ones(depth.shape, dtype=bool)
    barrier = crease_pixels(depth, mask, K)
    assert barrier[:, int(K.cx)].all() and barrier.sum() < 8 * K.height
    assert len(np.unique(depth_components(depth, mask))) == 1  # no depth jump anywhere
    labels = depth_components(depth, mask, barrier=barrier)
    assert set(np.unique(labels)) == {0, 1}
    left, right = np.arange(K.width) < K.cx, np.arange(K.width) > K.cx
    assert np.all(labels[:, left] == 0) and np.all(labels[:, right] == 1)


def test_a_sliver_joins_the_component_it_shares_most_links_with() -> None:
    depth = np.full((6, 12), 0.7)
    mask = np.ones(depth.shape, dtype=bool)
    barrier = np.zeros(depth.shape, dtype=bool)
    barrier[:, 4] = True                 # a crease column ...
    barrier[1:, 7] = True                # ... and another, open at the top to the right block
    labels = depth_components(depth, mask, barrier=barrier)
    assert len(np.unique(labels)) == 2   # the sliver (columns 5-6) leaks into the right block
    barrier[0, 7] = True
    labels = depth_components(depth, mask, barrier=barrier)
    assert len(np.unique(labels)) == 3
    sliver = labels[2, 5]
    merged = depth_components(depth, mask, barrier=barrier, min_points=30)
    assert len(np.unique(merged)) == 2
    assert merged[0, 0] != merged[0, 11]
    # All of the sliver went to one side, and the blocks kept theirs.
    assert len(np.unique(merged[labels == sliver])) == 1
    assert np.all(merged[:, :4] == merged[0, 0]) and np.all(merged[:, 8:] == merged[0, 11])
    # Numbered in row-major order of first pixels.
    assert merged[0, 0] == 0 and merged[0, 11] == 1


def test_a_component_without_links_to_others_is_never_merged() -> None:
    depth = np.full((4, 8), 0.7)
    depth[:, 6:] = 0.8  # across a depth jump: no links
    mask = np.ones(depth.shape, dtype=bool)
    labels = depth_components(depth, mask, min_points=100)
    assert len(np.unique(labels)) == 2


@pytest.fixture(scope="module")
def pile():
    """A 3 cm-radius can lying across a low box, seen from 0.7 m at 45°: they touch along a
    line, the can's side folding into the box's top with no depth jump on the camera's side."""
    box = trimesh.creation.box(extents=(0.16, 0.12, 0.05))
    box.apply_translation((0.0, 0.0, 0.025))
    can = trimesh.creation.cylinder(0.03, 0.12, sections=64)
    can.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (1, 0, 0)))
    can.apply_translation((0.0, 0.0, 0.05 + 0.03))
    return render_tabletop([box, can], orbit_pose(0.7, math.radians(45.0), target=(0.0, 0.0, 0.05)), KINECT_NFOV,
                           rng_for(0, "test-pile"))


def test_the_creases_part_objects_that_touch_and_depth_jumps_alone_do_not(pile) -> None:
    jumps_only = segment_depth(pile.depth, pile.intrinsics, creases=False)
    assert len(jumps_only.objects) == 1
    both = segment_depth(pile.depth, pile.intrinsics)
    masks = np.stack([both.mask(k) for k in range(len(both.objects))])
    assert len(masks) == 2
    assert np.all(mask_ious(masks, pile.labels, 2) >= 0.8), mask_ious(masks, pile.labels, 2)


def test_the_api_and_the_command_line_can_part_at_depth_jumps_only(pile, tmp_path, capsys) -> None:
    import json

    from dsq import cli
    from dsq.api import load
    from tests.conftest import ROOT
    from tests.test_scene import _write_inputs

    weights = ROOT / "dsq" / "weights"
    model = load(weights, device="cpu")
    assert len(model.scene(pile.depth, pile.intrinsics, max_grasps=2).objects) == 2
    assert len(model.scene(pile.depth, pile.intrinsics, max_grasps=2, creases=False).objects) == 1
    out = tmp_path / "scene.json"
    args = [*_write_inputs(tmp_path, pile.depth, pile.intrinsics), "--out", str(out), "--models", str(weights),
            "--device", "cpu", "--max-grasps", "2"]
    assert cli.main(["scene", *args, "--no-creases"]) == 0
    assert len(json.loads(out.read_text())["objects"]) == 1
    capsys.readouterr()
