"""Voxel IoU: closed forms, self-consistency, symmetry, and the batched torch path."""

from __future__ import annotations

from typing import Iterator

import numpy as np
import pytest
import torch
import trimesh

from dsq.metrics.iou import (
    conservative_bounds,
    dsq_bounds,
    dsq_occupancy,
    iou_dsq_pairs_torch,
    iou_dsqs,
    iou_dsqs_mesh,
    mesh_occupancy,
    voxel_grid,
    voxel_iou,
)
from dsq.objects.mesh_io import LabelledMesh
from dsq.shape.implicit import inside_union
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh, sample_surface
from tests.conftest import EXACT_PRIMITIVES, GENERAL_SHAPES, random_pose


def _sphere(radius: float, centre: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> DSQ:
    pose = np.eye(4)
    pose[:3, 3] = centre
    return DSQ.from_named(pose=pose, a1=radius, a2=radius, a3=radius, e1=1.0, e2=1.0)


def _posed_exact(rng: np.random.Generator) -> list[DSQ]:
    out = []
    for named, _ in EXACT_PRIMITIVES.values():
        out.append(DSQ.from_named(**named))
        out.append(DSQ.from_named(pose=random_pose(rng), **named))
    return out


# --------------------------------------------------------------------------- grid


def test_voxel_grid_layout() -> None:
    lo, hi = np.array([-0.1, 0.0, 0.2]), np.array([0.1, 0.05, 0.23])
    centres, shape, size = voxel_grid(lo, hi, 40)
    assert size == pytest.approx(0.2 / 40)
    assert shape.tolist() == [42, 12, 8]  # ceil(extent / h) + 2 pad layers
    assert centres.shape == (int(np.prod(shape)), 3)
    # Centred on the box, one voxel of padding beyond it on the longest side.
    assert np.allclose(0.5 * (centres.min(0) + centres.max(0)), 0.5 * (lo + hi))
    assert centres[:, 0].min() == pytest.approx(lo[0] - 0.5 * size)
    # Regular: C-ordered steps of exactly one voxel.
    grid = centres.reshape(*shape, 3)
    assert np.allclose(np.diff(grid[:, 0, 0, 0]), size)
    assert np.allclose(np.diff(grid[0, 0, :, 2]), size)
    with pytest.raises(ValueError):
        voxel_grid(lo, lo, 8)


def test_voxel_iou_counts() -> None:
    a = np.array([1, 1, 0, 0], bool)
    b = np.array([0, 1, 1, 0], bool)
    assert voxel_iou(a, b) == pytest.approx(1 / 3)
    assert voxel_iou(np.zeros(4, bool), np.zeros(4, bool)) == 0.0


# --------------------------------------------------------------------------- occupancy and bounds


def test_mesh_occupancy_matches_box_and_accepts_forms() -> None:
    half = np.array([0.03, 0.04, 0.05])
    box = trimesh.creation.box(extents=2 * half)
    # A grid whose rows line up with the box's edges and diagonals: rays must not miscount.
    g = (np.arange(-40, 41) + 0.5) * (0.1 / 64)
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    expected = np.all(np.abs(points) <= half, axis=1)
    assert np.array_equal(mesh_occupancy(box, points), expected)
    assert np.array_equal(mesh_occupancy((box.vertices, box.faces), points), expected)
    labelled = LabelledMesh(np.asarray(box.vertices), np.asarray(box.faces), np.zeros(len(box.faces), np.int64))
    assert np.array_equal(mesh_occupancy(labelled, points), expected)


def test_dsq_occupancy_equals_inside_union() -> None:
    rng = np.random.default_rng(3)
    dsqs = GENERAL_SHAPES[:4]
    points = rng.uniform(-0.35, 0.35, size=(20000, 3))
    assert np.array_equal(dsq_occupancy(dsqs, points), inside_union(dsqs, points))


def test_bounds_contain_the_surface() -> None:
    rng = np.random.default_rng(4)
    for dsq in list(GENERAL_SHAPES) + _posed_exact(rng):
        points, _ = sample_surface(dsq, 5000, rng, resolution=32)
        lo, hi = dsq_bounds([dsq])
        assert np.all(points >= lo) and np.all(points <= hi)
        clo, chi = conservative_bounds(dsq.params, dsq.pose)
        assert np.all(points >= clo - 1e-12) and np.all(points <= chi + 1e-12)
        tlo, thi = conservative_bounds(torch.tensor(dsq.params[None]), torch.tensor(dsq.pose[None]))
        assert np.allclose(tlo.numpy()[0], clo) and np.allclose(thi.numpy()[0], chi)
    # Unbent: the analytic box is exact.
    box = DSQ.from_named(a1=0.03, a2=0.04, a3=0.05, e1=0.1, e2=0.1, k=0.5)
    lo, hi = conservative_bounds(box.params, box.pose)
    assert np.allclose(hi, [0.045, 0.06, 0.05]) and np.allclose(lo, -hi)


# --------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("r1, r2", [(0.03, 0.05), (0.02, 0.06)])
def test_concentric_spheres(r1: float, r2: float) -> None:
    expected = (r1 / r2) ** 3
    assert iou_dsqs([_sphere(r1)], [_sphere(r2)]) == pytest.approx(expected, abs=0.01)
    big_mesh = trimesh.creation.icosphere(subdivisions=4, radius=r2)
    small_mesh = trimesh.creation.icosphere(subdivisions=4, radius=r1)
    assert iou_dsqs_mesh([_sphere(r1)], big_mesh) == pytest.approx(expected, abs=0.01)
    assert iou_dsqs_mesh([_sphere(r2)], small_mesh) == pytest.approx(expected, abs=0.01)


def test_dsq_against_its_own_mesh() -> None:
    rng = np.random.default_rng(5)
    for dsq in _posed_exact(rng):
        assert iou_dsqs_mesh([dsq], dsq_mesh(dsq)) >= 0.97


def test_box_mesh_against_box_dsq() -> None:
    rng = np.random.default_rng(6)
    extents = np.array([0.06, 0.08, 0.1])
    for pose in (np.eye(4), random_pose(rng)):
        mesh = trimesh.creation.box(extents=extents, transform=pose)
        dsq = DSQ.from_named(pose=pose, a1=0.03, a2=0.04, a3=0.05, e1=0.1, e2=0.1)
        assert iou_dsqs_mesh([dsq], mesh) >= 0.95
    # A union of two halves against the whole box.
    halves = []
    for side in (-1, 1):
        pose = np.eye(4)
        pose[2, 3] = side * 0.025
        halves.append(DSQ.from_named(pose=pose, a1=0.03, a2=0.04, a3=0.025, e1=0.1, e2=0.1))
    assert iou_dsqs_mesh(halves, trimesh.creation.box(extents=extents)) >= 0.95


def test_disjoint_identical_symmetric_empty() -> None:
    a, far = _sphere(0.03), _sphere(0.03, (0.2, 0.0, 0.0))
    assert iou_dsqs([a], [far]) == 0.0
    assert iou_dsqs_mesh([far], trimesh.creation.icosphere(radius=0.03)) == 0.0
    for dsq in GENERAL_SHAPES[:3]:
        assert iou_dsqs([dsq], [dsq], resolution=32) == 1.0
    x, y = GENERAL_SHAPES[0], GENERAL_SHAPES[1]
    shift = np.eye(4)
    shift[:3, 3] = [0.02, 0.0, 0.01]
    moved = x.transformed(shift)
    assert iou_dsqs([x, y], [moved], resolution=32) == iou_dsqs([moved], [x, y], resolution=32)
    assert 0.0 < iou_dsqs([x], [moved], resolution=32) < 1.0
    assert iou_dsqs_mesh([], trimesh.creation.icosphere(radius=0.03)) == 0.0
    assert iou_dsqs([], [a]) == 0.0
    with pytest.raises(ValueError):
        iou_dsqs([], [])


# --------------------------------------------------------------------------- torch fast path


def _perturbed_pairs(rng: np.random.Generator) -> tuple[list[DSQ], list[DSQ]]:
    firsts = list(GENERAL_SHAPES) + [DSQ.from_named(pose=random_pose(rng), **n) for n, _ in EXACT_PRIMITIVES.values()]
    seconds = []
    for d in firsts:
        params = d.params.copy()
        params[:3] *= rng.uniform(0.8, 1.2, 3)
        params[3:5] = np.clip(params[3:5] + rng.normal(0.0, 0.2, 2), 0.1, 1.9)
        pose = d.pose.copy()
        pose[:3, 3] += rng.normal(0.0, 0.01, 3)
        seconds.append(DSQ(params, pose))
    return firsts, seconds


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """torch's OpenMP pool slows down by ~40x when another process holds a core of a
    2-core machine; one thread keeps this correctness test fast under load."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def test_torch_pairs_agree_with_exact_path(one_torch_thread: None) -> None:
    rng = np.random.default_rng(8)
    firsts, seconds = _perturbed_pairs(rng)
    exact = np.array([iou_dsqs([a], [b]) for a, b in zip(firsts, seconds)])
    assert exact.min() > 0.1 and exact.max() < 0.95  # a spread of overlaps, not trivial cases

    def stack(items: list[DSQ], dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        return (
            torch.tensor(np.stack([d.params for d in items]), dtype=dtype),
            torch.tensor(np.stack([d.pose for d in items]), dtype=dtype),
        )

    for dtype in (torch.float32, torch.float64):
        pa, qa = stack(firsts, dtype)
        pb, qb = stack(seconds, dtype)
        fast = iou_dsq_pairs_torch(pa, qa, pb, qb, resolution=32, chunk=5)
        assert fast.shape == (len(firsts),) and fast.dtype == dtype
        assert np.abs(fast.numpy() - exact).max() < 0.03
    same = iou_dsq_pairs_torch(pa, qa, pa, qa, resolution=16)
    assert torch.all(same == 1.0)
    far = qa.clone()
    far[:, 0, 3] += 1.0
    assert torch.all(iou_dsq_pairs_torch(pa, qa, pa, far, resolution=16) == 0.0)
