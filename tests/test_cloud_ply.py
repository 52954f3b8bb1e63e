"""The numpy PLY reader (dsq.cloud.ply) gives trimesh's vertices exactly, on every layout it
reads, and leaves the others to trimesh; read_cloud gives the same either way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import trimesh

from dsq.cloud.io import CloudError, read_cloud, write_cloud_ply
from dsq.cloud.ply import read_ply_vertices
from dsq.input_limits import PlyElement, ply_layout


def _trimesh_vertices(path: Path) -> np.ndarray:
    loaded = trimesh.load(str(path), file_type="ply", process=False)
    return np.asarray(loaded.vertices, dtype=np.float64)


def _numpy_vertices(path: Path) -> np.ndarray | None:
    layout = ply_layout(path)
    assert layout is not None
    return read_ply_vertices(path, layout)


@pytest.fixture
def points() -> np.ndarray:
    # Values with more digits than float32 holds, so a read at the wrong width shows.
    return np.random.default_rng(3).uniform(-0.3, 0.3, size=(257, 3))


def _binary(path: Path, order: str, properties: list[tuple[str, str]], columns: dict[str, np.ndarray],
            before: str = "", after: str = "", extra: bytes = b"", prefix: bytes = b"") -> None:
    """A binary PLY of one vertex element with ``properties`` (name, PLY type), optionally
    after the element declared by ``before`` (its bytes ``prefix``) and before ``after``."""
    types = {"float": "f4", "double": "f8", "uchar": "u1", "int": "i4"}
    dtype = np.dtype([(name, order + types[kind]) for name, kind in properties])
    records = np.zeros(len(columns["x"]), dtype=dtype)
    for name, values in columns.items():
        records[name] = values
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (f"ply\nformat {fmt} 1.0\ncomment made by a test\n{before}element vertex {len(records)}\n"
              + "".join(f"property {kind} {name}\n" for name, kind in properties) + after + "end_header\n")
    path.write_bytes(header.encode() + prefix + records.tobytes() + extra)


def test_layout_of_a_mesh(tmp_path: Path) -> None:
    mesh = trimesh.creation.box()
    path = tmp_path / "box.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
    layout = ply_layout(path)
    assert layout is not None and layout.format == "binary_little_endian"
    vertex, face = layout.elements
    width = 4 if b"property float x" in path.read_bytes()[:layout.header_bytes] else 8  # trimesh's choice
    assert (vertex.name, vertex.count, vertex.record_bytes) == ("vertex", 8, 3 * width)
    assert (face.name, face.count, face.record_bytes) == ("face", 12, None)
    assert path.read_bytes()[layout.header_bytes - len(b"end_header\n"):layout.header_bytes] == b"end_header\n"


def test_record_bytes_add_up_the_declared_types() -> None:
    element = PlyElement("vertex", 4, (("x", "f4"), ("y", "f8"), ("red", "u1"), ("n", "i2")))
    assert element.record_bytes == 4 + 8 + 1 + 2


def test_not_a_ply(tmp_path: Path) -> None:
    path = tmp_path / "cloud.ply"
    path.write_bytes(b"pcd\nelement vertex 3\n")
    assert ply_layout(path) is None


@pytest.mark.parametrize("ascii_", [True, False], ids=["ascii", "binary"])
def test_open3d_clouds_with_normals_and_colours(tmp_path: Path, points: np.ndarray, ascii_: bool) -> None:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, 1.0], (len(points), 1)))
    cloud.colors = o3d.utility.Vector3dVector(np.full((len(points), 3), 0.5))
    path = tmp_path / "cloud.ply"
    assert o3d.io.write_point_cloud(str(path), cloud, write_ascii=ascii_)
    out = _numpy_vertices(path)
    assert out is not None and out.dtype == np.float64
    np.testing.assert_array_equal(out, _trimesh_vertices(path))


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_mesh_vertices_before_faces(tmp_path: Path, encoding: str) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    path = tmp_path / "mesh.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding=encoding))
    out = _numpy_vertices(path)
    assert out is not None
    np.testing.assert_array_equal(out, _trimesh_vertices(path))


def test_ascii_float_properties_are_read_as_float32(tmp_path: Path, points: np.ndarray) -> None:
    rows = "\n".join(" ".join(f"{v:.12f}" for v in p) for p in points)
    path = tmp_path / "cloud.ply"
    path.write_text(f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\n"
                    f"property float z\nend_header\n{rows}\n")
    out = _numpy_vertices(path)
    np.testing.assert_array_equal(out, points.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(out, _trimesh_vertices(path))


def test_ascii_vertices_after_another_element(tmp_path: Path, points: np.ndarray) -> None:
    rows = "\n".join(" ".join(f"{v:.17g}" for v in p) for p in points)
    path = tmp_path / "cloud.ply"
    path.write_text("ply\nformat ascii 1.0\nelement camera 2\nproperty float fx\nproperty list uchar int ids\n"
                    f"element vertex {len(points)}\nproperty double x\nproperty double y\nproperty double z\n"
                    f"end_header\n500 3 1 2 3\n510 1 7\n{rows}\n")
    np.testing.assert_array_equal(_numpy_vertices(path), points)


@pytest.mark.parametrize("order", ["<", ">"], ids=["little", "big"])
def test_binary_byte_orders_and_extra_properties(tmp_path: Path, points: np.ndarray, order: str) -> None:
    path = tmp_path / "cloud.ply"
    properties = [("red", "uchar"), ("z", "double"), ("x", "float"), ("y", "double"), ("intensity", "int")]
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "red": np.arange(len(points)) % 256,
               "intensity": np.arange(len(points))}
    _binary(path, order, properties, columns, after="element face 0\nproperty list uchar int vertex_indices\n")
    out = _numpy_vertices(path)
    expected = np.stack([points[:, 0].astype(np.float32), points[:, 1], points[:, 2]], axis=1)
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(out, _trimesh_vertices(path))


def test_binary_vertices_after_a_fixed_size_element(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "cloud.ply"
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    prefix = np.array([1.5, 2.5], dtype="<f8").tobytes()
    _binary(path, "<", [("x", "double"), ("y", "double"), ("z", "double")], columns,
            before="element scale 2\nproperty double s\n", prefix=prefix)
    np.testing.assert_array_equal(_numpy_vertices(path), points)


def test_layouts_left_to_trimesh(tmp_path: Path, points: np.ndarray) -> None:
    """Vertices after a list element in a binary file, and vertices with a list property, are
    trimesh's; read_cloud still reads them."""
    path = tmp_path / "faces_first.ply"
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    face = np.array([3], dtype="u1").tobytes() + np.array([0, 1, 2], dtype="<i4").tobytes()
    _binary(path, "<", [("x", "double"), ("y", "double"), ("z", "double")], columns,
            before="element face 1\nproperty list uchar int vertex_indices\n", prefix=face)
    assert _numpy_vertices(path) is None
    np.testing.assert_array_equal(read_cloud(path), _trimesh_vertices(path))
    assert (tmp_path / "nox.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float u\n"
                                             "end_header\n1\n")
    assert _numpy_vertices(tmp_path / "nox.ply") is None


def test_no_vertex_element_gives_no_points(tmp_path: Path) -> None:
    path = tmp_path / "empty.ply"
    path.write_text("ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n")
    assert _numpy_vertices(path).shape == (0, 3)


def test_the_projects_own_clouds_read_back(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "cloud.ply"
    write_cloud_ply(path, points)
    np.testing.assert_array_equal(read_cloud(path), points.astype(np.float32).astype(np.float64))


def test_truncated_binary_and_malformed_ascii_are_one_line(tmp_path: Path, points: np.ndarray) -> None:
    path = tmp_path / "cut.ply"
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    _binary(path, "<", [("x", "float"), ("y", "float"), ("z", "float")], columns,
            after="element face 2\nproperty list uchar int vertex_indices\n")
    path.write_bytes(path.read_bytes()[:-100])  # the face list hides the shortfall from the size check
    with pytest.raises(CloudError, match=r"cut\.ply: unreadable PLY \(ValueError: truncated") as info:
        read_cloud(path)
    assert "\n" not in str(info.value)
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
                   "end_header\n0 0 0\n1 one 2\n")
    with pytest.raises(CloudError, match=r"bad\.ply: unreadable PLY \(ValueError") as info:
        read_cloud(bad)
    assert "\n" not in str(info.value)
