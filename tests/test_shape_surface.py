"""Surface sampling density and the watertight mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh, latitudes, longitudes, sample_surface
from tests.conftest import EXACT_PRIMITIVES, GENERAL_SHAPES


@pytest.mark.parametrize("name", sorted(EXACT_PRIMITIVES))
def test_mesh_volume_matches_closed_form(name: str) -> None:
    named, volume = EXACT_PRIMITIVES[name]
    mesh = dsq_mesh(DSQ.from_named(**named))
    assert mesh.is_watertight and mesh.is_volume
    assert abs(mesh.volume / volume - 1) < 0.02


def test_mesh_of_general_shapes_is_watertight() -> None:
    for d in GENERAL_SHAPES:
        mesh = dsq_mesh(d, resolution=12)
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


def test_sphere_samples_are_area_uniform() -> None:
    """Archimedes: a sphere's zone between two heights has area ∝ its height, so the z
    coordinates of area-uniform samples are uniform — no clustering at the poles."""
    sphere = DSQ.from_named(a1=0.05, a2=0.05, a3=0.05, e1=1.0, e2=1.0)
    points, _ = sample_surface(sphere, 40000, np.random.default_rng(0))
    counts, _ = np.histogram(points[:, 2], bins=10, range=(-0.05, 0.05))
    assert np.abs(counts / counts.mean() - 1).max() < 0.06


def test_box_samples_split_by_face_area() -> None:
    box = DSQ.from_named(a1=0.02, a2=0.04, a3=0.08, e1=0.1, e2=0.1)
    points, normals = sample_surface(box, 40000, np.random.default_rng(1))
    axis = np.abs(normals).argmax(axis=1)
    fractions = np.bincount(axis, minlength=3) / len(points)
    areas = np.array([0.08 * 0.16, 0.04 * 0.16, 0.04 * 0.08])  # faces with normals x, y, z
    # e = 0.1 rounds the edges slightly, moving a little area between faces.
    assert np.abs(fractions - areas / areas.sum()).max() < 0.02


def test_cylinder_samples_split_between_side_and_caps() -> None:
    r, h = 0.03, 0.1
    cylinder = DSQ.from_named(a1=r, a2=r, a3=h / 2, e1=0.1, e2=1.0)
    points, normals = sample_surface(cylinder, 40000, np.random.default_rng(2))
    cap_fraction = (np.abs(normals[:, 2]) > 0.7).mean()
    expected = 2 * math.pi * r**2 / (2 * math.pi * r**2 + 2 * math.pi * r * h)
    assert abs(cap_fraction - expected) < 0.02


def test_parameter_grids_cover_the_range() -> None:
    for e in (0.1, 1.0, 1.9):
        eta, omega = latitudes(e, 16), longitudes(e, 16)
        assert eta[0] == pytest.approx(-math.pi / 2) and eta[-1] == pytest.approx(math.pi / 2)
        assert np.all(np.diff(eta) > 0) and np.all(np.diff(omega) > 0)
        assert omega[0] == 0.0 and omega[-1] < 2 * math.pi


def test_sampling_is_seeded() -> None:
    d = GENERAL_SHAPES[0]
    a, _ = sample_surface(d, 100, np.random.default_rng(3))
    b, _ = sample_surface(d, 100, np.random.default_rng(3))
    assert np.array_equal(a, b)
