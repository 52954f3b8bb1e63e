"""Canonical PCA frame and fixed-size resampling."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.cloud.frames import apply_transform, canonical_frame, invert_transform
from dsq.data.resample import resample, voxel_downsample
from dsq.data.samples import canonicalise
from tests.conftest import random_pose


def _cloud(rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    """A skewed, anisotropic cloud: distinct variances and non-zero third moments."""
    return np.stack([rng.gamma(2.0, 0.01, n), rng.normal(0, 0.004, n) ** 2 * 50, rng.gamma(3.0, 0.03, n)], -1)


def test_axes_ordered_by_variance_and_right_handed() -> None:
    pts = _cloud(np.random.default_rng(0))
    t = canonical_frame(pts)
    rot = t[:3, :3]
    assert np.allclose(rot @ rot.T, np.eye(3)) and np.linalg.det(rot) == pytest.approx(1.0)
    c = apply_transform(t, pts)
    var = c.var(axis=0)
    assert var[2] >= var[0] >= var[1]
    assert np.allclose(c.mean(axis=0), 0, atol=1e-12)
    # the sign rule: third moments along z and y are non-negative
    assert (c[:, 2] ** 3).mean() > 0 and (c[:, 1] ** 3).mean() > 0


def test_frame_is_invariant_to_rigid_motion() -> None:
    rng = np.random.default_rng(1)
    pts = _cloud(rng)
    reference = apply_transform(canonical_frame(pts), pts)
    for _ in range(5):
        pose = random_pose(rng)
        moved = apply_transform(pose, pts)
        assert np.abs(apply_transform(canonical_frame(moved), moved) - reference).max() < 1e-9


def test_inverse_round_trip() -> None:
    rng = np.random.default_rng(2)
    pts = _cloud(rng)
    t = canonical_frame(pts)
    assert np.allclose(apply_transform(invert_transform(t), apply_transform(t, pts)), pts)


def test_canonical_frame_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="n >= 3"):
        canonical_frame(np.zeros((2, 3)))


def test_downsample_is_exact_count_and_even() -> None:
    """Voxel down-sampling of a cloud with one very dense patch keeps the sparse region better
    than a uniform random subset does."""
    rng = np.random.default_rng(3)
    sparse = rng.uniform(0, 0.1, size=(2000, 3)) * [1, 1, 0]
    dense = rng.uniform(0, 0.01, size=(20000, 3)) * [1, 1, 0]
    pts = np.concatenate([sparse, dense])
    idx = voxel_downsample(pts, 1000, rng)
    assert len(idx) == 1000 and len(np.unique(idx)) == 1000
    kept_sparse = (idx < 2000).mean()
    assert kept_sparse > 0.6  # a random subset would keep ≈ 2000/22000 ≈ 0.09


def test_upsample_keeps_every_point() -> None:
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(300, 3))
    out, source = resample(pts, 1000, rng, noise=0.001)
    assert out.shape == (1000, 3) and out.dtype == np.float64
    assert np.array_equal(source[:300], np.arange(300))
    assert np.allclose(out[:300], pts, atol=1e-6)
    jitter = out[300:] - pts[source[300:]]
    assert 0.0005 < jitter.std() < 0.002


def test_resample_labels_follow_sources() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(5000, 3))
    out, source = resample(pts, 512, rng, noise=0.0)
    assert np.allclose(out, pts[source], atol=1e-6)


def test_resample_rejects_empty() -> None:
    with pytest.raises(ValueError, match="empty"):
        resample(np.zeros((0, 3)), 10, np.random.default_rng(0), 0.0)


@pytest.mark.parametrize("n, count", [(5000, 512), (300, 1000)], ids=["down", "up"])
def test_resample_far_from_origin(n: int, count: int) -> None:
    """A cloud 3 km from the origin resamples to the same points, relative to it, as the same
    cloud at the origin (a float32 cast would round them to 0.24 mm there)."""
    pts = _cloud(np.random.default_rng(6), n)
    offset = np.array([3000.0, -2000.0, 1500.0])
    near, near_source = resample(pts, count, np.random.default_rng(7), noise=0.001)
    far, far_source = resample(pts + offset, count, np.random.default_rng(7), noise=0.001)
    assert np.array_equal(near_source, far_source)
    assert np.abs((far - offset) - near).max() < 1e-6 and far.dtype == np.float64


def test_canonicalise_far_from_origin() -> None:
    """The canonical points of a cloud do not depend on how far from the origin it was."""
    pts = _cloud(np.random.default_rng(8), 3000)
    offset = np.array([3000.0, -2000.0, 1500.0])
    near, near_source, near_t = canonicalise(pts, 512, np.random.default_rng(9), 0.0005)
    far, far_source, far_t = canonicalise(pts + offset, 512, np.random.default_rng(9), 0.0005)
    assert near.dtype == far.dtype == np.float32
    assert np.array_equal(near_source, far_source)
    assert np.abs(far.astype(np.float64) - near).max() < 1e-6
    assert np.allclose(far_t[:3, :3], near_t[:3, :3], atol=1e-9)
