"""Point-cloud input: every format reads back the same points, every bad input is a one-line
CloudError naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import trimesh

from dsq.cloud_io import (
    SUPPORTED_EXTENSIONS,
    CloudError,
    load_cloud,
    read_cloud,
    validate_cloud,
    write_cloud_ply,
)


@pytest.fixture
def points() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform(-0.1, 0.1, size=(200, 3))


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
    _raises(truncated, "unreadable PLY", read_cloud, truncated)

    pcd = tmp_path / "cloud.pcd"
    o3d.io.write_point_cloud(str(pcd), _o3d_cloud(points))
    cut = tmp_path / "cut.pcd"
    cut.write_bytes(pcd.read_bytes()[:400])
    _raises(cut, "unreadable PCD", read_cloud, cut)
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
    err = _raises(src, "millimetres; convert to metres", validate_cloud, points * 1000.0, source=src)
    assert "199.8" in str(err)  # the extent, in the data's unit
    assert len(validate_cloud(points * 10.0)) == 200  # 2 m is still plausible
    _raises(None, "point cloud: only", validate_cloud, points[:5])


def test_load_cloud_names_the_file(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "mm.npy"
    np.save(path, points * 1000.0)
    _raises(path, "millimetres", load_cloud, path)
    np.save(path, points)
    assert np.allclose(load_cloud(path), points)
