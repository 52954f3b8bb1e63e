"""The support plane (dsq/estimate/table.py): its maths, the checks against the cloud and the
viewpoint, and the command line's ``--table``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dsq.estimate.table import TablePlane, TablePlaneError, check_table, parse_table
from tests.conftest import ROOT, run_in


def _sphere_points(count: int = 2000, radius: float = 0.03) -> np.ndarray:
    """``count`` points (count, 3) on a sphere of ``radius`` resting on z = 0."""
    direction = np.random.default_rng(0).normal(size=(count, 3))
    return radius * direction / np.linalg.norm(direction, axis=1, keepdims=True) + [0.0, 0.0, radius]


def test_from_array_normalises_and_round_trips() -> None:
    plane = TablePlane.from_array(np.array([0.0, 0.0, 2.0, -0.4]))
    assert np.allclose(plane.normal, [0, 0, 1]) and plane.offset == pytest.approx(-0.2)
    values = np.array([0.3, -1.2, 2.5, 0.7])
    unit = TablePlane.from_array(values)
    assert np.linalg.norm(unit.normal) == pytest.approx(1.0)
    assert np.allclose(unit.as_array(), values / np.linalg.norm(values[:3]))
    assert np.allclose(TablePlane.from_array(unit.as_array()).as_array(), unit.as_array(), atol=1e-15)
    assert np.allclose(TablePlane.from_array(5.0 * values).as_array(), unit.as_array())  # the same plane
    assert np.allclose(TablePlane(values[:3], values[3]).as_array(), unit.as_array())  # normalised on construction


@pytest.mark.parametrize("values,message", [
    ([0.0, 0.0, 0.0, 1.0], "must not be zero"),
    ([0.0, 0.0, np.nan, 1.0], "finite"),
    ([0.0, 0.0, 1.0, np.inf], "finite"),
    ([0.0, 1.0, 1.0], "four"),
])
def test_from_array_refuses_bad_planes_in_one_line(values: list[float], message: str) -> None:
    with pytest.raises(TablePlaneError, match=message) as info:
        TablePlane.from_array(np.array(values))
    assert "\n" not in str(info.value)


def test_heights_are_the_signed_distances() -> None:
    values = np.array([1.0, 2.0, -2.0, 0.6])
    plane = TablePlane.from_array(values)
    points = np.random.default_rng(1).normal(size=(50, 3))
    assert np.allclose(plane.height(points), (points @ values[:3] + values[3]) / 3.0)
    # A point t along the normal from the plane's point is at height t.
    assert np.allclose(plane.height(plane.point + np.array([[0.0], [0.25], [-0.1]]) * plane.normal), [0.0, 0.25, -0.1])


def test_from_normal_passes_through_the_lowest_point() -> None:
    points = np.random.default_rng(2).normal(size=(300, 3))
    normal = np.array([0.0, 1.0, 1.0])
    plane = TablePlane.from_normal(normal, points)
    lowest = points[np.argmin(points @ normal)]  # the command line's table point before --table
    assert plane.height(lowest[None])[0] == pytest.approx(0.0, abs=1e-12)
    assert plane.height(points).min() == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(plane.normal, normal / np.sqrt(2.0))


def test_check_table_accepts_the_true_table_under_a_resting_box(resting_box) -> None:
    points, camera = resting_box
    plane = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)
    assert check_table(plane, points, camera) is plane
    assert check_table(plane, points) is plane


def test_check_table_tolerates_noise_and_a_few_stray_points() -> None:
    points = _sphere_points()
    points[:20, 2] = -0.01  # 1 %: outliers 1 cm under the table
    assert check_table(TablePlane(np.array([0.0, 0.0, 1.0]), 0.0), points, np.array([0.0, 0.0, 0.6]))
    # A fitted plane 4 mm too high: within the noise tolerance.
    assert check_table(TablePlane(np.array([0.0, 0.0, 1.0]), -0.004), _sphere_points())


def test_check_table_refuses_a_plane_through_the_points() -> None:
    with pytest.raises(TablePlaneError, match="cuts through the cloud") as info:
        check_table(TablePlane(np.array([0.0, 0.0, 1.0]), -0.03), _sphere_points(), np.array([0.0, 0.0, 0.6]))
    assert "\n" not in str(info.value) and "% of its points" in str(info.value)


@pytest.mark.parametrize("normal,offset,camera", [
    ([0.0, 0.0, 1.0], 0.0, [0.0, 0.1, -0.5]),  # the camera under the table
    ([0.0, 0.0, -1.0], 0.07, [0.0, 0.0, 0.6]),  # the normal pointing down, away from the camera
    ([0.0, 0.0, -1.0], 0.0, [0.0, 0.0, 0.6]),  # the table's sign flipped: the points are under it too
])
def test_check_table_refuses_a_plane_facing_away_from_the_viewpoint(normal, offset, camera) -> None:
    points = _sphere_points()
    with pytest.raises(TablePlaneError, match="faces away from the viewpoint") as info:
        check_table(TablePlane(np.array(normal), offset), points, np.array(camera))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text,message", [
    ("1,2,3", "four"), ("a,b,c,d", "four numbers"), ("0,0,inf,0", "finite"), ("0,0,0,1", "must not be zero"),
])
def test_parse_table_names_the_option(text: str, message: str) -> None:
    with pytest.raises(TablePlaneError, match=message) as info:
        parse_table(text)
    assert str(info.value).startswith("--table") and "\n" not in str(info.value)
    assert np.allclose(parse_table(" 0, 0, 2, -0.2").as_array(), [0, 0, 1, -0.1])


def test_the_table_module_imports_no_torch() -> None:
    run = run_in([sys.executable, "-c", "import sys, dsq.estimate.table; assert 'torch' not in sys.modules"], ROOT)
    assert run.returncode == 0, run.stderr


# --------------------------------------------------------------------------- the command line


def _cli(command: str, args: list[str], timeout: float = 300) -> "subprocess.CompletedProcess":  # noqa: F821
    return run_in([sys.executable, "-m", "dsq", command, *args], ROOT, timeout=timeout)


@pytest.fixture()
def box_file(resting_box, tmp_path: Path) -> tuple[Path, str]:
    """The resting box's cloud as a PLY file, and its ``--viewpoint=`` argument."""
    from dsq.cloud.io import write_cloud_ply

    points, camera = resting_box
    write_cloud_ply(tmp_path / "box.ply", points)
    return tmp_path / "box.ply", "--viewpoint=" + ",".join(f"{v:.6f}" for v in camera)


@pytest.mark.parametrize("command", ["recognise", "grasp"])
@pytest.mark.parametrize("table,message", [
    ("--table=0,0,1,-0.045", "cuts through the cloud"),  # through the box's middle
    ("--table=0,0,-1,0", "faces away from the viewpoint"),
    ("--table=0,0,1", "--table must be four"),
])
def test_a_bad_table_gets_one_line_and_writes_nothing(box_file, tmp_path: Path, command: str, table: str,
                                                      message: str) -> None:
    cloud, viewpoint = box_file
    out = tmp_path / "out.json"
    run = _cli(command, [str(cloud), table, viewpoint, "--out", str(out), "--models", str(ROOT / "dsq" / "weights")])
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and message in run.stderr, run.stderr
    assert run.stderr.startswith("error: ") and not out.exists() and run.stdout == ""


def test_table_and_table_normal_together_are_refused(box_file, tmp_path: Path) -> None:
    cloud, viewpoint = box_file
    run = _cli("grasp", [str(cloud), "--table=0,0,1,0", "--table-normal", "0,0,1", viewpoint,
                         "--out", str(tmp_path / "g.json")])
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "not both" in run.stderr, run.stderr
    assert not (tmp_path / "g.json").exists()


def test_a_table_normal_facing_away_from_the_viewpoint_only_bounds_the_grasps(box_file, tmp_path: Path) -> None:
    """The shorthand plans as it always has; a plane the camera is under is kept out of the
    refinement, and a note says so."""
    cloud, viewpoint = box_file
    out = tmp_path / "g.json"
    run = _cli("grasp", [str(cloud), "--table-normal=0,0,-1", viewpoint, "--out", str(out),
                         "--models", str(ROOT / "dsq" / "weights"), "--device", "cpu"])
    assert run.returncode == 0, run.stderr[-2000:]
    assert "--table-normal: the refinement does not use the table" in run.stderr and "faces away" in run.stderr
    assert out.exists()


def test_recognise_rests_the_estimate_on_the_table(box_file, tmp_path: Path) -> None:
    """With the shipped weights: ``--table`` runs and its estimate sits on the plane at least as
    well as the one without it."""
    import torch

    from dsq.estimate.visibility import surface_grid
    from dsq.shape.primitive import primitives_from_json

    cloud, viewpoint = box_file
    lowest = {}
    for name, extra in (("table", ["--table=0,0,1,0"]), ("none", [])):
        out = tmp_path / f"{name}.json"
        run = _cli("recognise", [str(cloud), *extra, viewpoint, "--out", str(out),
                                 "--models", str(ROOT / "dsq" / "weights"), "--device", "cpu"])
        assert run.returncode == 0, run.stderr[-2000:]
        dsqs = primitives_from_json(out.read_text())
        grid = surface_grid(torch.from_numpy(np.stack([d.params for d in dsqs])),
                            torch.from_numpy(np.stack([d.pose for d in dsqs])))
        lowest[name] = float(grid[..., 2].min())
    assert abs(lowest["table"]) <= abs(lowest["none"]) + 1e-4, lowest


def _tilted_frame() -> tuple[np.ndarray, np.ndarray, float]:
    """A table (8,000 points with 1 mm noise) on the plane n·x + d = 0, a smaller plane (a box's
    face, 2,000 points) at an angle to it, and 1,000 uniform outliers; returns the points, n, d."""
    rng = np.random.default_rng(3)
    normal = np.array([0.1, -0.3, 0.95])
    normal /= np.linalg.norm(normal)
    offset = -0.8
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    st = rng.uniform(-0.4, 0.4, size=(8000, 2))
    table = -offset * normal + st[:, :1] * u + st[:, 1:] * v + rng.normal(0.0, 0.001, (8000, 1)) * normal
    face = 0.1 * normal + rng.uniform(-0.05, 0.05, size=(2000, 1)) * u + rng.uniform(0.0, 0.1, size=(2000, 1)) * normal
    face = face - offset * normal
    outliers = rng.uniform(-0.5, 0.5, size=(1000, 3)) + [0.0, 0.0, 0.8]
    return np.concatenate([table, face, outliers]), normal, offset


def test_ransac_finds_the_largest_plane_and_its_inliers() -> None:
    from dsq.estimate.table import ransac_plane

    points, normal, offset = _tilted_frame()
    found, d, inliers = ransac_plane(points, 0.004, 500, np.random.default_rng(0))
    sign = 1.0 if found @ normal > 0 else -1.0
    assert np.degrees(np.arccos(min(1.0, sign * found @ normal))) < 1.0
    assert abs(sign * d - offset) < 0.003
    assert inliers.dtype == bool and inliers.shape == (len(points),)
    assert np.array_equal(inliers, np.abs(points @ found + d) < 0.004)
    assert inliers[:8000].mean() > 0.9 and inliers[8000:10000].mean() < 0.1  # the table, not the face
    again = ransac_plane(points, 0.004, 500, np.random.default_rng(0))
    assert np.array_equal(again[0], found) and again[1] == d and np.array_equal(again[2], inliers)


def test_ransac_skips_degenerate_triples_and_refuses_collinear_points() -> None:
    from dsq.estimate.table import ransac_plane

    line = np.linspace(0.0, 1.0, 50)[:, None] * [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="collinear"):
        ransac_plane(line, 0.001, 100, np.random.default_rng(0))
    square = np.array([[0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [1.0, 1.0, 0.5]])
    normal, offset, inliers = ransac_plane(square, 1e-6, 50, np.random.default_rng(0))  # repeats drawn, skipped
    assert np.allclose(np.abs(normal), [0.0, 0.0, 1.0]) and abs(abs(offset) - 0.5) < 1e-12 and inliers.all()
    with pytest.raises(ValueError, match="n >= 3"):
        ransac_plane(square[:2], 0.001, 10, np.random.default_rng(0))


def test_least_squares_plane_of_exact_points_and_refinement_to_a_fixed_point() -> None:
    from dsq.estimate.table import least_squares_plane, ransac_plane, refine_plane

    points, normal, offset = _tilted_frame()
    table = points[:8000]
    exact = table - np.outer(table @ normal + offset, normal)  # projected onto the plane
    fitted, d = least_squares_plane(exact)
    sign = 1.0 if fitted @ normal > 0 else -1.0
    assert np.allclose(sign * fitted, normal, atol=1e-12) and abs(sign * d - offset) < 1e-12
    # Two RANSAC runs of other seeds pick other hypotheses; the refinement takes both to one plane.
    starts = [ransac_plane(points, 0.004, 300, np.random.default_rng(s))[:2] for s in (1, 2)]
    assert not np.array_equal(starts[0][0], starts[1][0])
    refined = [refine_plane(points, n if n @ normal > 0 else -n, d if n @ normal > 0 else -d, 0.004) for n, d in starts]
    assert np.allclose(refined[0][0], refined[1][0], atol=1e-12) and abs(refined[0][1] - refined[1][1]) < 1e-12


def test_fit_plane_is_ransac_refined_then_least_squares_of_its_inliers() -> None:
    from dsq.estimate.table import fit_plane, least_squares_plane, ransac_plane, refine_plane

    points, normal, offset = _tilted_frame()
    sample = points[::3]
    found, d, inliers, hypothesis_inliers = fit_plane(points, sample, 0.004, 400, np.random.default_rng(5))
    # the same three steps by hand, from the same generator state
    start = ransac_plane(sample, 0.004, 400, np.random.default_rng(5))
    refined, refined_d = refine_plane(sample, start[0], start[1], 0.004)
    by_hand = np.abs(points @ refined + refined_d) < 0.004
    assert np.array_equal(inliers, by_hand) and np.array_equal(hypothesis_inliers, start[2])
    fitted, fitted_d = least_squares_plane(points[by_hand])
    sign = 1.0 if fitted @ refined >= 0 else -1.0  # oriented like the refined plane
    assert np.array_equal(found, sign * fitted) and d == sign * fitted_d
    assert abs(abs(found @ normal) - 1.0) < 1e-5 and abs(abs(d) - abs(offset)) < 0.001
    # RANSAC on the rows `candidates` only: with the table's rows left out, the box's face wins
    face_rows = np.flatnonzero(np.arange(len(sample)) * 3 >= 8000)
    face = fit_plane(points, sample, 0.004, 400, np.random.default_rng(5), face_rows)
    assert abs(face[0] @ normal) < 0.05 and face[3].shape == (len(face_rows),)
