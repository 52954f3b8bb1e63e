"""The multi-start ICP baseline: its library, starts and fit."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.estimate.icp import LIBRARY_GRID, icp_fit, library, orientations, place_starts, template_surface
from dsq.metrics.iou import iou_dsqs
from dsq.objects.primitives import FAMILIES
from dsq.shape.deformation import undeform
from dsq.shape.implicit import radial_distance, to_canonical
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface


def test_library_has_values_to_the_power_of_parameters() -> None:
    templates = library(5)
    counts = {f: sum(t.family == f for t in templates) for f in FAMILIES}
    assert counts == {f: 5 ** len(LIBRARY_GRID[f]) for f in FAMILIES}
    assert len(library(3)) == sum(3 ** len(LIBRARY_GRID[f]) for f in FAMILIES)
    for t in templates:
        DSQ(t.scaled(0.1)).validate()
    exponents = {f: {(t.params[3], t.params[4]) for t in templates if t.family == f} for f in FAMILIES}
    assert exponents["box"] == {(0.1, 0.1)} and exponents["ellipsoid"] == {(1.0, 1.0)}
    assert {t.params[5] for t in templates if t.family == "cone"} == {-1.0}


@pytest.mark.parametrize("family, count", [("box", 1), ("ellipsoid", 1), ("cylinder", 3), ("cone", 6),
                                           ("truncated_cone", 6), ("truncated_torus", 12)])
def test_orientations_are_distinct_proper_rotations(family: str, count: int) -> None:
    rotations = orientations(family)
    assert rotations.shape == (count, 3, 3)
    for r in rotations:
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
    assert len({tuple(np.round(r.ravel(), 6)) for r in rotations}) == count


def test_scaled_template_surface_lies_on_the_scaled_template() -> None:
    templates = library(5)
    for index in (0, 200, 300, 549):
        size = 0.13
        points, normals = template_surface(templates, index, size, 400)
        params = templates[index].scaled(size)
        u, _ = undeform(to_canonical(points, np.eye(4)), params)
        assert np.abs(radial_distance(u, params)).max() < 1e-6
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)


def test_starts_sit_behind_the_points_along_the_view() -> None:
    templates = library(3)
    view = np.array([0.0, 1.0, 0.0])
    starts = place_starts(templates, 0.1, view)
    assert len(starts.template) == sum(len(orientations(t.family)) for t in templates)
    assert np.all(starts.pose[:, :3, 3] @ view > 0) and np.allclose(starts.pose[:, :3, 3] @ [1.0, 0.0, 1.0], 0.0)
    # The shift is the half-depth along the view: a sphere template of semi-axis a moves by a.
    sphere = [i for i, t in enumerate(templates) if t.family == "ellipsoid" and len(set(t.params[:3])) == 1]
    for i in sphere:
        c = int(np.flatnonzero(starts.template == i)[0])
        assert np.isclose(starts.pose[c, 1, 3], starts.params[c, 0])


def test_icp_recovers_a_library_shape() -> None:
    # A full view of a sphere of radius r has size s = 2r, and the ellipsoid library holds
    # semi-axes of 0.5 s: the exact shape is in the library.
    rng = np.random.default_rng(0)
    truth = DSQ.from_named(pose=np.diag([1.0, 1.0, 1.0, 1.0]), a1=0.03, a2=0.03, a3=0.03, e1=1.0, e2=1.0,
                           k=0.0, b=0.0, alpha=0.0)
    truth.pose[:3, 3] = [0.1, -0.2, 0.05]
    points, _ = sample_surface(truth, 400, rng)
    result = icp_fit(points, None, refine_top=8)
    assert result.family == "ellipsoid"
    assert np.allclose(result.dsq.params[:3], 0.03, atol=1e-3)
    # Fitness counts points within 0.03 s = 1.8 mm of the nearest of 2000 template points
    # (about 2.4 mm apart on this sphere), so it is high but not 1.
    assert result.fitness > 0.75
    assert iou_dsqs([result.dsq], [truth]) > 0.9


def test_icp_is_deterministic_and_finds_a_half_seen_cylinder() -> None:
    rng = np.random.default_rng(1)
    truth = DSQ.from_named(a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1.0, k=0.0, b=0.0, alpha=0.0)
    points, normals = sample_surface(truth, 4000, rng)
    view = np.array([1.0, 0.2, -0.3]) / np.linalg.norm([1.0, 0.2, -0.3])
    seen = points[normals @ view < 0][:300]
    first = icp_fit(seen, view, refine_top=8)
    second = icp_fit(seen, view, refine_top=8)
    assert np.array_equal(first.dsq.params, second.dsq.params) and np.array_equal(first.dsq.pose, second.dsq.pose)
    assert iou_dsqs([first.dsq], [truth]) > 0.6
