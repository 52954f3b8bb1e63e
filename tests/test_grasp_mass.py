"""The estimated solids of the planners (dsq/grasp/mass.py): closed forms of boxes, disjoint
and overlapping unions and cylinders, and each planner geometry's ``mass_properties``."""

from __future__ import annotations

import math

import manifold3d as mf
import numpy as np
import pytest
import trimesh
from scipy.special import beta

from dsq.grasp.hull import HullGeometry
from dsq.grasp.mass import (
    MassProperties,
    box_properties,
    convex_properties,
    mesh_properties,
    union_properties,
)
from dsq.grasp.obb import BoxGeometry
from dsq.grasp.raw import RawGeometry
from dsq.grasp.selection import UnionGeometry
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh
from tests.conftest import rigid
from tests.test_grasp_planner import box_cloud

UP = np.array([0.0, 0.0, 1.0])


def superquadric_volume(dsq: DSQ) -> float:
    """The undeformed superquadric's volume, 2 a1 a2 a3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2)
    (Jaklič, Leonardis & Solina, *Segmentation and recovery of superquadrics*, 2000, eq. 2.60)."""
    a1, a2, a3, e1, e2 = dsq.params[:5]
    return float(2.0 * a1 * a2 * a3 * e1 * e2 * beta(0.5 * e1 + 1.0, e1) * beta(0.5 * e2, 0.5 * e2))


def part(centre: list[float], a: tuple[float, float, float], e1: float = 0.1, e2: float = 0.1) -> DSQ:
    return DSQ.from_named(pose=rigid(np.eye(3), centre), a1=a[0], a2=a[1], a3=a[2], e1=e1, e2=e2)


def test_the_closed_form_volume_is_right_for_an_ellipsoid() -> None:
    assert superquadric_volume(part([0, 0, 0], (0.01, 0.02, 0.03), 1.0, 1.0)) == pytest.approx(
        4.0 / 3.0 * math.pi * 0.01 * 0.02 * 0.03)


def test_a_box_mesh_is_exact_in_either_winding() -> None:
    box = trimesh.creation.box((0.04, 0.05, 0.06), transform=rigid(np.eye(3), [0.1, -0.2, 0.03]))
    solid = mesh_properties(box.vertices, box.faces)
    assert solid.volume == pytest.approx(0.04 * 0.05 * 0.06, rel=1e-12)
    np.testing.assert_allclose(solid.centre, [0.1, -0.2, 0.03], atol=1e-12)
    assert solid.radius == pytest.approx(0.5 * math.sqrt(0.04**2 + 0.05**2 + 0.06**2))
    assert solid.mass(1000.0) == pytest.approx(0.12)
    flipped = box.faces.copy()
    flipped[::2] = flipped[::2, ::-1]  # winding arbitrary: the convex form does not care
    convex = convex_properties(box.vertices, flipped)
    assert convex.volume == pytest.approx(solid.volume, rel=1e-12)
    np.testing.assert_allclose(convex.centre, solid.centre, atol=1e-12)
    corners = box_properties(np.array([0.1, -0.2, 0.03]), np.array([0.04, 0.05, 0.06]), box.vertices)
    assert corners.volume == pytest.approx(solid.volume) and corners.radius == pytest.approx(solid.radius)


def test_a_box_dsq_is_its_closed_form_within_the_meshes_chords() -> None:
    box = part([0.0, 0.0, 0.03], (0.02, 0.025, 0.03))
    solid = union_properties([box], [dsq_mesh(box, 4)])
    assert solid.volume == pytest.approx(superquadric_volume(box), rel=0.02)
    assert solid.volume < superquadric_volume(box)  # the chords cut corners
    np.testing.assert_allclose(solid.centre, [0.0, 0.0, 0.03], atol=1e-9)


def test_two_disjoint_boxes_weigh_their_centres_by_volume() -> None:
    small = part([0.1, 0.0, 0.01], (0.01, 0.01, 0.01))
    large = part([0.0, 0.0, 0.02], (0.02, 0.03, 0.02))
    meshes = [dsq_mesh(small, 4), dsq_mesh(large, 4)]
    solid = union_properties([small, large], meshes)
    v_small, v_large = superquadric_volume(small), superquadric_volume(large)
    assert solid.volume == pytest.approx(v_small + v_large, rel=0.02)
    expected = (v_small * np.array([0.1, 0.0, 0.01]) + v_large * np.array([0.0, 0.0, 0.02])) / (v_small + v_large)
    np.testing.assert_allclose(solid.centre, expected, atol=2e-4)
    # disjoint parts: exactly the parts' meshes, nothing subtracted
    each = [mesh_properties(m.vertices, m.faces) for m in meshes]
    assert solid.volume == pytest.approx(each[0].volume + each[1].volume, rel=1e-12)
    assert solid.radius == pytest.approx(max(np.linalg.norm(m.vertices - solid.centre, axis=1).max() for m in meshes))


def test_a_cylinder_is_its_closed_form() -> None:
    """e1 → 0, e2 = 1: a round cylinder of radius a and height 2 a3 (the superquadric closed
    form at e1 = 0.1, and a cylinder's π a² h within the rounding of its rims)."""
    cylinder = DSQ.from_named(pose=rigid(np.eye(3), [0.0, 0.0, 0.05]), a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1.0)
    solid = union_properties([cylinder], [dsq_mesh(cylinder, 4)])
    assert solid.volume == pytest.approx(superquadric_volume(cylinder), rel=0.02)
    assert solid.volume == pytest.approx(math.pi * 0.02**2 * 0.1, rel=0.05)
    np.testing.assert_allclose(solid.centre, [0.0, 0.0, 0.05], atol=1e-9)
    prism = trimesh.creation.cylinder(radius=0.02, height=0.1, sections=256)
    assert convex_properties(prism.vertices, prism.faces).volume == pytest.approx(math.pi * 0.02**2 * 0.1, rel=1e-3)


def test_overlaps_are_counted_once_against_a_boolean_union() -> None:
    """A bottle's body and shoulder and a mug's handle overlap by a fifth of the union: against
    manifold3d's union of the same meshes (0.5 % of the volume, 0.5 mm of centre), and a part
    repeated three times is the part (2 %)."""
    body = part([0, 0, 0.05], (0.035, 0.035, 0.05), 0.1, 1.0)
    shoulder = DSQ.from_named(pose=rigid(np.eye(3), [0, 0, 0.095]), a1=0.03, a2=0.03, a3=0.02, e1=0.1, e2=1.0,
                              k=-0.55)
    handle = DSQ.from_named(pose=rigid(np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]), [0.06, 0, 0.05]),
                            a1=0.008, a2=0.008, a3=0.04, e1=0.5, e2=1.0)
    parts = [body, shoulder, handle]
    meshes = [dsq_mesh(d, 4) for d in parts]
    manifolds = [mf.Manifold(mf.Mesh(vert_properties=np.asarray(m.vertices, np.float32),
                                     tri_verts=np.asarray(m.faces, np.uint32))) for m in meshes]
    union = mf.Manifold.batch_boolean(manifolds, mf.OpType.Add).to_mesh()
    exact = trimesh.Trimesh(np.asarray(union.vert_properties)[:, :3], np.asarray(union.tri_verts).reshape(-1, 3),
                            process=False)
    solid = union_properties(parts, meshes)
    assert sum(m.volume for m in meshes) > 1.02 * exact.volume  # the overlaps matter
    assert solid.volume == pytest.approx(exact.volume, rel=0.005)
    np.testing.assert_allclose(solid.centre, exact.center_mass, atol=5e-4)
    again = union_properties(parts, meshes)  # deterministic
    assert again.volume == solid.volume and again.centre.tobytes() == solid.centre.tobytes()
    one = union_properties([body], [meshes[0]])
    thrice = union_properties([body] * 3, [meshes[0]] * 3)
    assert thrice.volume == pytest.approx(one.volume, rel=0.02)
    np.testing.assert_allclose(thrice.centre, one.centre, atol=1e-4)


def test_mass_properties_refuse_nonsense() -> None:
    with pytest.raises(ValueError, match="MassProperties"):
        MassProperties(-1.0, np.zeros(3), 0.1)
    with pytest.raises(ValueError, match="MassProperties"):
        MassProperties(1.0, np.array([np.nan, 0.0, 0.0]), 0.1)
    with pytest.raises(ValueError, match="one mesh per DSQ"):
        union_properties([], [])


# --- every planner geometry ------------------------------------------------------------------


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    """(2000, 3) points on all faces of a 5 × 6 × 8 cm box standing on z = 0 at (0.5, 0)."""
    return box_cloud(2000, 0)


def test_every_geometry_estimates_the_box(cloud: np.ndarray) -> None:
    volume, centre = 0.05 * 0.06 * 0.08, np.array([0.5, 0.0, 0.04])
    geometries = {
        "union": UnionGeometry([DSQ.from_named(pose=rigid(np.eye(3), centre), a1=0.025, a2=0.03, a3=0.04,
                                               e1=0.1, e2=0.1)]),
        "hull": HullGeometry(cloud, np.zeros(3), UP),
        "box": BoxGeometry(cloud, np.zeros(3), UP),
        "raw": RawGeometry(cloud),
    }
    for name, geometry in geometries.items():
        solid = geometry.mass_properties(np.zeros(3), UP)
        assert solid.volume == pytest.approx(volume, rel=0.05), name
        np.testing.assert_allclose(solid.centre, centre, atol=2e-3, err_msg=name)
        assert solid.radius == pytest.approx(0.5 * math.sqrt(0.05**2 + 0.06**2 + 0.08**2), rel=0.05), name


def test_a_view_that_hides_the_bottom_is_closed_to_the_table(cloud: np.ndarray) -> None:
    """Only the top half of the box seen: the hull and raw planners extrude it to the table."""
    top = cloud[cloud[:, 2] > 0.04]
    for geometry in (HullGeometry(top, np.zeros(3), UP), RawGeometry(top)):
        solid = geometry.mass_properties(np.zeros(3), UP)
        assert solid.volume == pytest.approx(0.05 * 0.06 * 0.08, rel=0.05)
        assert solid.centre[2] == pytest.approx(0.04, abs=2e-3)


def test_raw_points_without_a_hull_weigh_nothing_at_their_centroid() -> None:
    line = np.column_stack([np.linspace(0.0, 0.1, 20), np.zeros(20), np.full(20, 0.02)])
    solid = RawGeometry(line).mass_properties(np.zeros(3), UP)
    assert solid.volume == 0.0 and solid.mass(630.0) == 0.0
    np.testing.assert_allclose(solid.centre, line.mean(axis=0))
