"""Point-cloud input: every format reads back the same points, every bad input is a one-line
CloudError naming the file, outliers are removed without eating into the object."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import trimesh

from dsq.cloud.io import (
    MIN_SPREAD,
    OUTLIER_NEIGHBOURS,
    OUTLIER_STD_RATIO,
    SUPPORTED_EXTENSIONS,
    CloudError,
    load_cloud,
    outlier_mask,
    prepare_cloud,
    read_cloud,
    remove_outliers,
    validate_cloud,
    write_cloud_ply,
)
from dsq.config import load_params
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.render.views import render_mesh
from tests.conftest import ROOT


@pytest.fixture
def points() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform(-0.1, 0.1, size=(200, 3))


@pytest.fixture(scope="module")
def rendered() -> dict[str, np.ndarray]:
    """Clean noisy partial views (n, 3) of ~10 cm objects from the project's camera: a sphere,
    a box (flat faces, sparse grazing strips) and a long thin cylinder."""
    settings = RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))
    shapes = {
        "sphere": (trimesh.creation.icosphere(subdivisions=4, radius=0.05), 3),
        "box": (trimesh.creation.box([0.1, 0.06, 0.03]), 2),
        "rod": (trimesh.creation.cylinder(radius=0.012, height=0.22), 1),
    }
    out = {}
    for name, (shape, view) in shapes.items():
        mesh = LabelledMesh(np.asarray(shape.vertices), np.asarray(shape.faces), np.zeros(len(shape.faces), np.int64))
        views, _ = render_mesh(mesh, f"test-{name}", settings)
        out[name] = views[view].points.astype(np.float64) + [0.2, -0.1, 0.6]  # in front of a camera
    return out


def _far_outliers(points: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """``fraction`` of the result's points uniform in the box ±4 m around the object's centre,
    outside the box ±1 m: (m, 3) outliers for ``points`` (n, 3), m = n·fraction/(1−fraction)."""
    count = round(len(points) * fraction / (1.0 - fraction))
    box = rng.uniform(-4.0, 4.0, size=(4 * count, 3))
    box = box[np.abs(box).max(axis=1) >= 1.0][:count]
    assert len(box) == count
    return points.mean(axis=0) + box


def _o3d_cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, 1.0], (len(points), 1)))
    return cloud


def _raises(path_or_none: object, match: str, call, *args, **kwargs) -> CloudError:  # type: ignore[no-untyped-def]
    with pytest.raises(CloudError, match=match) as info:
        call(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    if path_or_none is not None:
        assert message.startswith(str(path_or_none))
    return info.value


# --------------------------------------------------------------------------- formats


@pytest.mark.parametrize("ascii_", [True, False], ids=["ascii", "binary"])
def test_ply_point_cloud(tmp_path: Path, points: np.ndarray, ascii_: bool) -> None:
    path = tmp_path / "cloud.ply"
    assert o3d.io.write_point_cloud(str(path), _o3d_cloud(points), write_ascii=ascii_)
    out = read_cloud(path)
    assert out.shape == (200, 3) and out.dtype == np.float64
    assert np.allclose(out, points, atol=1e-6)


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_ply_mesh_gives_vertices(tmp_path: Path, encoding: str) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    path = tmp_path / "mesh.PLY"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
    out = read_cloud(path)
    assert out.shape == mesh.vertices.shape
    assert np.allclose(out, mesh.vertices, atol=1e-6)


@pytest.mark.parametrize("mode", ["ascii", "binary", "compressed"])
def test_pcd(tmp_path: Path, points: np.ndarray, mode: str) -> None:
    path = tmp_path / "cloud.pcd"
    assert o3d.io.write_point_cloud(
        str(path), _o3d_cloud(points), write_ascii=mode == "ascii", compressed=mode == "compressed"
    )
    assert np.allclose(read_cloud(path), points, atol=1e-6)


def test_pcd_keeps_nan_points_for_validation(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "nan.pcd"
    rows = "\n".join(" ".join(f"{v:.6f}" for v in p) for p in points[:60])
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 62\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 62\nDATA ascii\n" + rows + "\nnan nan nan\n0 nan 0\n"
    )
    out = read_cloud(path)
    assert out.shape == (62, 3)
    _raises(path, "2 of 62 points have NaN", load_cloud, path)


def test_xyz(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "cloud.xyz"
    extra = np.hstack([points, np.ones((len(points), 3))])  # e.g. normals or colours after x y z
    np.savetxt(path, extra, header="x y z nx ny nz")
    assert np.allclose(read_cloud(path), points)
    three = tmp_path / "three.xyz"
    three.write_text("\n".join(f"{x}\t{y}  {z}" for x, y, z in points) + "\n")
    assert np.allclose(read_cloud(three), points)


def test_npy(tmp_path: Path, points: np.ndarray) -> None:
    for name, array in [
        ("three.npy", points),
        ("six.npy", np.hstack([points, points])),
        ("f32.npy", points.astype(np.float32)),
    ]:
        np.save(tmp_path / name, array)
        assert np.allclose(read_cloud(tmp_path / name), points, atol=1e-6)
    records = np.zeros(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("i", "f4")])
    records["x"], records["y"], records["z"] = points.T
    np.save(tmp_path / "records.npy", records)
    assert np.allclose(read_cloud(tmp_path / "records.npy"), points, atol=1e-6)


def test_write_cloud_ply_round_trip(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "sub" / "out.ply"
    write_cloud_ply(path, points)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert np.allclose(read_cloud(path), points, atol=1e-7)
    # open3d reads it too, and no temporary file is left behind.
    assert len(o3d.io.read_point_cloud(str(path)).points) == len(points)
    assert [p.name for p in path.parent.iterdir()] == ["out.ply"]
    with pytest.raises(ValueError):
        write_cloud_ply(tmp_path / "bad.ply", points[:, :2])


# --------------------------------------------------------------------------- file errors


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nothing.ply"
    _raises(path, "no such file", read_cloud, path)


def test_unknown_extension_lists_supported(tmp_path: Path) -> None:
    path = tmp_path / "cloud.obj"
    path.write_text("v 0 0 0\n")
    err = _raises(path, "unsupported", read_cloud, path)
    assert all(ext in str(err) for ext in SUPPORTED_EXTENSIONS)
    bare = tmp_path / "cloud"
    bare.write_text("0 0 0\n")
    _raises(bare, "unsupported", read_cloud, bare)


def test_directory_and_empty_file(tmp_path: Path) -> None:
    folder = tmp_path / "folder.ply"
    folder.mkdir()
    _raises(folder, "directory", read_cloud, folder)
    for ext in SUPPORTED_EXTENSIONS:
        empty = tmp_path / f"empty{ext}"
        empty.write_bytes(b"")
        _raises(empty, "empty", read_cloud, empty)


@pytest.mark.parametrize("ext", SUPPORTED_EXTENSIONS)
def test_unreadable_files(tmp_path: Path, points: np.ndarray, ext: str) -> None:
    garbage = tmp_path / f"garbage{ext}"
    garbage.write_bytes(b"\x00\x01 this is not a point cloud \xff\xfe\n" * 4)
    _raises(garbage, "unreadable", read_cloud, garbage)


def test_truncated_and_odd_files(tmp_path: Path, points: np.ndarray) -> None:
    ply = tmp_path / "cloud.ply"
    write_cloud_ply(ply, points)
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(ply.read_bytes()[:300])
    _raises(truncated, "truncated|unreadable PLY", read_cloud, truncated)

    pcd = tmp_path / "cloud.pcd"
    o3d.io.write_point_cloud(str(pcd), _o3d_cloud(points))
    cut = tmp_path / "cut.pcd"
    cut.write_bytes(pcd.read_bytes()[:400])
    _raises(cut, "truncated PCD|unreadable PCD", read_cloud, cut)
    no_xyz = tmp_path / "rgb.pcd"
    no_xyz.write_text("VERSION 0.7\nFIELDS rgb\nSIZE 4\nTYPE F\nCOUNT 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1\n")
    _raises(no_xyz, "no x y z fields", read_cloud, no_xyz)

    two = tmp_path / "two.xyz"
    two.write_text("0 1\n2 3\n")
    _raises(two, "2 columns", read_cloud, two)
    ragged = tmp_path / "ragged.xyz"
    ragged.write_text("0 1 2\n3 4\n")
    _raises(ragged, "unreadable XYZ", read_cloud, ragged)

    flat = tmp_path / "flat.npy"
    np.save(flat, np.zeros(9))
    _raises(flat, r"shape \(9,\)", read_cloud, flat)
    strings = tmp_path / "strings.npy"
    np.save(strings, np.array([["a", "b", "c"]]))
    _raises(strings, "non-numeric", read_cloud, strings)
    objects = tmp_path / "objects.npy"
    np.save(objects, np.array([[1, None, 3]], dtype=object), allow_pickle=True)
    _raises(objects, "unreadable NPY", read_cloud, objects)


# --------------------------------------------------------------------------- validation


def test_validate_accepts_and_returns_float64(points: np.ndarray) -> None:
    out = validate_cloud(points.astype(np.float32))
    assert out.dtype == np.float64 and out.shape == points.shape


def test_validate_rejections(points: np.ndarray) -> None:
    src = "scan.ply"
    _raises(src, "empty point cloud", validate_cloud, np.zeros((0, 3)), source=src)
    _raises(src, r"shape \(200, 2\)", validate_cloud, points[:, :2], source=src)
    bad = points.copy()
    bad[3, 0] = np.nan
    bad[7] = np.inf
    bad[9, 2] = -np.inf
    _raises(src, "3 of 200 points have NaN or infinite", validate_cloud, bad, source=src)
    _raises(src, "only 20 points; at least 50", validate_cloud, points[:20], source=src)
    assert len(validate_cloud(points[:20], min_points=10)) == 20
    _raises(src, "same location", validate_cloud, np.ones((100, 3)), source=src)
    err = _raises(src, "looks like millimetres", validate_cloud, points * 1000.0, source=src)
    assert "199.8" in str(err)  # the extent, in the data's unit
    assert len(validate_cloud(points * 10.0)) == 200  # 2 m is still plausible
    _raises(None, "point cloud: only", validate_cloud, points[:5])


def test_load_cloud_names_the_file(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "mm.npy"
    np.save(path, points * 1000.0)
    _raises(path, "millimetres", load_cloud, path)
    np.save(path, points)
    assert np.allclose(load_cloud(path), points)


# --------------------------------------------------------------------------- lines and planes


def test_validate_refuses_points_on_a_line() -> None:
    rng = np.random.default_rng(1)
    t = rng.uniform(0.0, 0.2, size=(500, 1))
    line = np.array([0.3, 0.1, 0.5]) + t * np.array([0.6, 0.0, 0.8])
    err = _raises("pen.ply", "points lie on a line", validate_cloud, line, source="pen.ply")
    assert "a single object's surface is needed" in str(err)
    # Scanned lines: depth-like noise (σ 1.2 mm, one direction across the line, as the camera's
    # axial noise) and isotropic noise (σ 0.3 mm) still spread far less than MIN_SPREAD.
    across = np.array([0.8, 0.0, -0.6])
    _raises(None, "on a line", validate_cloud, line + rng.normal(0.0, 0.0012, size=(500, 1)) * across)
    _raises(None, r"on a line \(spread [\d.]+ mm across it", validate_cloud, line + rng.normal(0.0, 0.0003, size=(500, 3)))
    # A few stray points do not widen it into a strip.
    strays = np.vstack([line, line[:5] + [0.0, 0.03, 0.0]])
    _raises(None, "on a line", validate_cloud, strays)


def test_validate_accepts_flat_and_thin_clouds(rendered: dict[str, np.ndarray]) -> None:
    rng = np.random.default_rng(2)
    # A box face seen head-on: exactly planar (third direction 0) is a legitimate view.
    face = np.column_stack([rng.uniform(-0.05, 0.05, 400), rng.uniform(-0.03, 0.03, 400), np.zeros(400)])
    assert len(validate_cloud(face)) == 400
    # A pen: a visible strip 8 mm wide.
    pen = np.column_stack([rng.uniform(0, 0.14, 400), rng.uniform(-0.004, 0.004, 400), rng.normal(0, 0.001, 400)])
    assert len(validate_cloud(pen)) == 400
    assert 2 * MIN_SPREAD > 0.008 > MIN_SPREAD
    for points in rendered.values():
        assert len(validate_cloud(points)) == len(points)


# --------------------------------------------------------------------------- extent messages


def test_far_outliers_are_not_called_millimetres(points: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    scan = np.vstack([points, points[:6] + rng.choice([-3.8, 3.8], size=(6, 3))])
    err = _raises("scan.ply", "outliers", validate_cloud, scan, source="scan.ply")
    message = str(err)
    assert "millimetres" not in message
    assert "6 of 206 far points" in message and "remove outliers" in message
    # Millimetres (with a few far points too) are still called millimetres ...
    mm = points * 1000.0
    _raises(None, "looks like millimetres", validate_cloud, np.vstack([mm, mm[:3] * 20.0]))
    # ... and a 20 m room is neither: 20 m / 1000 = 2 cm would be an object, 8 m / 1000 not.
    room = rng.uniform(-4.0, 4.0, size=(500, 3))
    err = _raises(None, "crop the scan", validate_cloud, room)
    assert "millimetres" not in str(err) and "outliers" not in str(err)


# --------------------------------------------------------------------------- outlier removal


def test_remove_outliers_takes_out_20_percent_far_points(rendered: dict[str, np.ndarray]) -> None:
    rng = np.random.default_rng(4)
    for name, clean in rendered.items():
        far = _far_outliers(clean, 0.2, rng)
        noisy = np.vstack([clean, far])
        mask = outlier_mask(noisy)
        assert mask[len(clean):].all(), name  # every far point goes
        assert mask[: len(clean)].mean() < 0.02, name  # the object stays
        kept, removed = remove_outliers(noisy)
        assert kept.dtype == np.float64 and kept.shape == (len(noisy) - removed, 3)
        assert np.array_equal(kept, noisy[~mask])  # input order kept


def test_remove_outliers_takes_out_a_far_cluster(rendered: dict[str, np.ndarray]) -> None:
    """20 % outliers that are not scattered but clustered (a second object, a wall patch 2 m
    away): the statistical filter alone keeps them, each having close neighbours."""
    rng = np.random.default_rng(5)
    clean = rendered["sphere"]
    blob = clean.mean(axis=0) + [2.0, 0.5, 0.0] + rng.normal(0.0, 0.02, size=(len(clean) // 4, 3))
    noisy = np.vstack([clean, blob])
    mask = outlier_mask(noisy)
    assert mask[len(clean):].all() and mask[: len(clean)].mean() < 0.02
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(noisy))
    _, index = cloud.remove_statistical_outlier(OUTLIER_NEIGHBOURS, OUTLIER_STD_RATIO)
    assert np.isin(np.arange(len(clean), len(noisy)), index).mean() > 0.9


def test_remove_outliers_keeps_clean_views_and_detached_parts(rendered: dict[str, np.ndarray]) -> None:
    for name, clean in rendered.items():
        kept, removed = remove_outliers(clean)
        assert removed < 0.02 * len(clean), name
        assert len(kept) + removed == len(clean)
    # A view in two pieces (a mug's body and its handle seen apart, a torus arc's two ends):
    # the smaller piece, 3 cm away and a fifth of the points, is part of the object.
    rng = np.random.default_rng(6)
    body = np.column_stack([rng.uniform(0, 0.08, 2000), rng.uniform(0, 0.1, 2000), rng.normal(0, 0.001, 2000)])
    handle = np.column_stack([rng.uniform(0.11, 0.13, 500), rng.uniform(0.03, 0.07, 500), rng.normal(0, 0.001, 500)])
    assert not outlier_mask(np.vstack([body, handle]))[2000:].any()
    # A long thin part attached to a compact one (a hammer's handle) is kept however far it reaches.
    head = rng.normal(0.0, 0.01, size=(3000, 3))
    shaft = np.column_stack([np.linspace(0.0, 0.5, 800), rng.normal(0, 0.003, (800, 2))])
    assert not outlier_mask(np.vstack([head, shaft]))[3000:].any()


def test_remove_outliers_edge_cases(points: np.ndarray) -> None:
    rng = np.random.default_rng(7)
    noisy = np.vstack([points, points.mean(axis=0) + rng.uniform(2, 3, size=(20, 3))])
    first, second = remove_outliers(noisy), remove_outliers(noisy.copy())
    assert first[1] == second[1] >= 20 and np.array_equal(first[0], second[0])  # deterministic
    assert remove_outliers(points[:2])[1] == 0
    assert remove_outliers(np.ones((30, 3)))[1] == 0
    with pytest.raises(ValueError, match="NaN or infinite"):
        remove_outliers(np.vstack([points, [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match="shape"):
        remove_outliers(points[:, :2])


def test_load_cloud_removes_outliers_before_the_geometric_checks(
    tmp_path: Path, rendered: dict[str, np.ndarray]
) -> None:
    rng = np.random.default_rng(8)
    clean = rendered["sphere"]
    noisy = np.vstack([clean, _far_outliers(clean, 0.2, rng)])
    path = tmp_path / "scan.npy"
    np.save(path, noisy)
    err = _raises(path, "outliers", load_cloud, path)  # the default validates the points as read
    assert "millimetres" not in str(err)
    kept = load_cloud(path, remove_outliers=True)
    assert len(clean) * 0.98 < len(kept) <= len(clean)
    prepared = prepare_cloud(read_cloud(path), source=path, remove_outliers=True)
    assert np.array_equal(prepared.points, kept) and prepared.read == len(noisy)
    assert prepared.removed == len(noisy) - len(kept)
    assert prepare_cloud(clean).removed == 0
    # Basic checks still come first and name the file; a refusal after removal says so.
    np.save(path, np.vstack([noisy, [np.inf, 0.0, 0.0]]))
    _raises(path, "1 of .* NaN or infinite", load_cloud, path, remove_outliers=True)
    line = np.column_stack([np.linspace(0, 0.2, 300), np.zeros(300), np.zeros(300)])
    np.save(path, np.vstack([line, line[:30] + 3.0]))
    err = _raises(path, "on a line", load_cloud, path, remove_outliers=True)
    assert re.search(r"\(after removing (3\d) of 330 points as outliers\)$", str(err))
