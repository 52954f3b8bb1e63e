"""The household trial set: manifest, repair of pybullet_data meshes, sizes, masses, pieces."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh

from dsq.eval.external import EXTERNAL_MESHES, external_mesh
from dsq.trials.household import (
    HOUSEHOLD_MESHES,
    HouseholdMesh,
    _data_path,
    household_mesh,
    household_set,
    repair_mesh,
)
from dsq.trials.trial_objects import TrialObjectError

#: dsq.trials.trial.GRASPABLE_WIDTH: the widest part a resting pose may offer the hand from above.
GRASPABLE_WIDTH = 0.07
#: CoACD runs on two meshes only (seconds each): a solid brick (5 pieces) and a ring (9 pieces).
PIECES_ON = ("duplo_brick", "doughnut")


def _union_volume(meshes: list[trimesh.Trimesh]) -> float:
    import manifold3d

    solids = [manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.asarray(m.vertices, np.float64),
                                                    tri_verts=np.asarray(m.faces, np.uint64)))
              for m in meshes]
    return float(manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).volume())


def _one_line_naming(exc: pytest.ExceptionInfo, name: str) -> None:
    message = str(exc.value)
    assert name in message and "\n" not in message


def test_manifest_has_enough_distinct_shipped_meshes() -> None:
    assert len(HOUSEHOLD_MESHES) >= 8
    count = len(HOUSEHOLD_MESHES)
    assert len({e.name for e in HOUSEHOLD_MESHES}) == len({e.file for e in HOUSEHOLD_MESHES}) == count
    for entry in HOUSEHOLD_MESHES:
        assert _data_path(entry.file).is_file(), entry.file
        assert "random_urdfs" not in entry.file
        assert entry.mass > 0 and entry.identity and entry.size_source and entry.mass_source


def _target_extents(entry: HouseholdMesh, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(measured, wanted) extents the manifest fixes: all three, or the one along ``along``."""
    if isinstance(entry.size, tuple):
        return extents, np.asarray(entry.size)
    axis = int(np.argmax(extents)) if entry.along == "max" else "xyz".index(entry.along)
    return extents[axis : axis + 1], np.array([entry.size])


@pytest.mark.parametrize("entry", HOUSEHOLD_MESHES, ids=lambda e: e.name)
def test_every_manifest_mesh_repairs_to_a_solid_of_its_size(entry: HouseholdMesh) -> None:
    mesh = household_mesh(entry)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.volume > 0 and mesh.body_count == 1
    extents = np.ptp(mesh.vertices, axis=0)
    measured, wanted = _target_extents(entry, extents)
    np.testing.assert_allclose(measured, wanted, rtol=0.01)
    # Bounding-box centre at the origin; graspable by the Panda hand in some resting pose.
    np.testing.assert_allclose(mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0), 0.0, atol=1e-9)
    assert extents.min() <= GRASPABLE_WIDTH + 1e-9 and extents.max() <= 0.30


def test_shipped_files_are_only_read() -> None:
    entry = next(e for e in HOUSEHOLD_MESHES if e.name == "mug")  # the one whose handle gets filled
    before = hashlib.sha256(_data_path(entry.file).read_bytes()).hexdigest()
    household_mesh(entry)
    assert hashlib.sha256(_data_path(entry.file).read_bytes()).hexdigest() == before


@pytest.mark.parametrize("entry", [e for e in HOUSEHOLD_MESHES if e.file in EXTERNAL_MESHES and not e.solid],
                         ids=lambda e: e.name)
def test_repair_keeps_the_volume_of_meshes_already_watertight(entry: HouseholdMesh) -> None:
    # external_mesh only merges seams (the teddy's hulls overlap a little: the union is smaller).
    shipped = trimesh.load(str(_data_path(entry.file)), force="mesh", process=False)
    expected = external_mesh(entry.file).volume
    assert repair_mesh(shipped, entry.file).volume == pytest.approx(expected, rel=0.01)


def test_household_set_pieces_masses_and_determinism() -> None:
    objects = household_set("kitchen", names=PIECES_ON)
    assert [o.name for o in objects] == list(PIECES_ON)
    entries = {e.name: e for e in HOUSEHOLD_MESHES}
    for obj in objects:
        entry = entries[obj.name]
        assert (obj.cls, obj.set, obj.parts) == ("household", "kitchen", [])
        assert obj.source == f"pybullet_data/{entry.file}"
        assert obj.mass == entry.mass
        np.testing.assert_allclose(obj.extents, np.sort(np.ptp(obj.mesh.vertices, axis=0)))
        assert obj.pieces and all(p.is_volume for p in obj.pieces)
        # CoACD's pieces are convex hulls of a decomposition: each overfills its part's
        # concavity (up to the threshold, 5-10 % of the size) and a decimated input loses a
        # little; measured 0.96-1.15 of the volume over the set. 25 % still catches pieces
        # that fill a cavity (16 pieces of the hollow brick held 2.5 times its volume).
        assert _union_volume(obj.pieces) == pytest.approx(obj.mesh.volume, rel=0.25)
    again = household_set("kitchen", names=PIECES_ON[:1])[0]
    assert len(again.pieces) == len(objects[0].pieces)
    for a, b in zip(again.pieces, objects[0].pieces):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(again.mesh.vertices, objects[0].mesh.vertices)


def test_household_set_refuses_an_unknown_name() -> None:
    with pytest.raises(TrialObjectError) as exc:
        household_set(names=("mug", "spoon"))
    _one_line_naming(exc, "spoon")


def test_every_manifest_mass_is_the_trial_mass() -> None:
    # household_set copies entry.mass; checked here without CoACD on the slow meshes.
    fast = ("jenga_block", "oval_block")
    objects = household_set(names=fast)
    assert [o.mass for o in objects] == [e.mass for e in HOUSEHOLD_MESHES if e.name in fast]


# --- repair_mesh on made-up meshes -------------------------------------------------------------


def test_a_punched_hole_is_filled_to_the_original_volume() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    holed = sphere.copy()
    holed.update_faces(~np.any(holed.faces == 0, axis=1))  # the 5 faces about one vertex
    assert not holed.is_watertight
    repaired = repair_mesh(holed, "holed_sphere")
    assert repaired.is_volume
    assert repaired.volume == pytest.approx(sphere.volume, rel=0.01)
    assert len(holed.faces) == len(sphere.faces) - 5  # the input is left as it was

    box = trimesh.creation.box(extents=(0.04, 0.06, 0.08)).subdivide().subdivide()
    box.update_faces(np.arange(len(box.faces)) != 7)  # one small triangle of a flat side
    assert box.volume == pytest.approx(0.04 * 0.06 * 0.08, rel=0.05) and not box.is_watertight
    assert repair_mesh(box, "holed_box").volume == pytest.approx(0.04 * 0.06 * 0.08, rel=1e-9)


def test_seams_and_inverted_winding_are_repaired() -> None:
    box = trimesh.creation.box(extents=(0.02, 0.03, 0.05))
    # Every triangle its own vertices, as at texture seams.
    corners = box.vertices[box.faces].reshape(-1, 3)
    soup = trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3), process=False)
    soup.invert()
    assert not soup.is_watertight
    repaired = repair_mesh(soup, "soup")
    assert repaired.is_volume and repaired.volume == pytest.approx(0.02 * 0.03 * 0.05, rel=1e-9)


def test_a_mesh_that_cannot_be_closed_raises_one_line_naming_it() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    half = sphere.copy()
    half.update_faces(sphere.triangles_center[:, 2] > 0)  # an open bowl: its rim is the whole width
    with pytest.raises(TrialObjectError) as exc:
        repair_mesh(half, "open_bowl.obj")
    _one_line_naming(exc, "open_bowl.obj")

    triangle = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(TrialObjectError) as exc:
        repair_mesh(triangle, "triangle.stl")
    _one_line_naming(exc, "triangle.stl")


def test_overlapping_shells_are_unioned_into_one_solid() -> None:
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b.apply_translation([0.02, 0.01, 0.0])
    pair = trimesh.util.concatenate([a, b])  # VHACD-style: two closed shells, one file
    assert pair.body_count == 2
    union = repair_mesh(pair, "two_cubes")
    assert union.is_volume and union.body_count == 1
    # 2 a³ less the overlap (a - dx)(a - dy) a.
    assert union.volume == pytest.approx(2 * 0.04**3 - 0.02 * 0.03 * 0.04, rel=1e-9)


def test_touching_convex_shells_are_welded() -> None:
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = a.copy().apply_translation([0.04 + 1e-7, 0.0, 0.0])  # face to face, a hair apart (as VHACD's)
    union = repair_mesh(trimesh.util.concatenate([a, b]), "touching_cubes")
    assert union.is_volume and union.body_count == 1
    # Grown by 1e-4 of the diagonal (10 µm here) where they weld.
    assert union.volume == pytest.approx(2 * 0.04**3, rel=0.005)
