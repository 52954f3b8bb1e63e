"""The size checks of users' files, read from their headers (dsq/input_limits.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from dsq.cloud.io import write_cloud_ply
from dsq.input_limits import (
    InputSizeError,
    _count_token,
    check_mesh_file,
    check_npy_size,
    check_ply_size,
    count_lines,
    ply_header,
)


def test_ply_header_gives_counts_and_record_sizes(tmp_path: Path) -> None:
    path = tmp_path / "c.ply"
    write_cloud_ply(path, np.zeros((7, 3)))
    fmt, elements, length = ply_header(path)
    assert fmt == "binary_little_endian" and elements == {"vertex": (7, 12)}
    assert path.stat().st_size == length + 7 * 12  # header + 7 float32 triples
    assert check_ply_size(path, "vertex", 7, "points") == 7
    with pytest.raises(InputSizeError, match="declares 7 points; at most 6"):
        check_ply_size(path, "vertex", 6, "points")
    path.write_bytes(path.read_bytes()[:-1])
    with pytest.raises(InputSizeError, match="truncated"):
        check_ply_size(path, "vertex", 7, "points")
    mesh = tmp_path / "m.ply"
    trimesh.creation.box().export(mesh)  # faces are lists: no fixed record size
    assert ply_header(mesh)[1]["face"] == (12, None)


def test_npy_shape_is_read_without_loading(tmp_path: Path) -> None:
    path = tmp_path / "a.npy"
    np.save(path, np.zeros((5, 3), np.float32))
    assert check_npy_size(path, 5) == (5, 3)
    with pytest.raises(InputSizeError, match="holds 5 points; at most 4"):
        check_npy_size(path, 4)
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(InputSizeError, match="truncated"):
        check_npy_size(path, 5)


def test_counts_cross_block_boundaries(tmp_path: Path) -> None:
    """A token split across the 1 MiB read blocks is counted once; lines from an offset."""
    path = tmp_path / "t.obj"
    head = b"#" * ((1 << 20) - 2) + b"\n"  # the next "\nf " straddles the block boundary
    path.write_bytes(head + b"f 1 2 3\n" * 3 + b"v 0 0 0\n")
    assert _count_token(path, b"\nf ") == 3
    assert count_lines(path) == 5 and count_lines(path, len(head)) == 4
    assert check_mesh_file(path) == 3


def test_an_ascii_stl_counts_its_facets(tmp_path: Path) -> None:
    path = tmp_path / "c.stl"
    path.write_text(trimesh.creation.box().export(file_type="stl_ascii"))
    assert check_mesh_file(path) == 12
