"""A PLY file's vertices read with numpy alone, from its header's layout
(:func:`dsq.input_limits.ply_layout`).

Reading a cloud must not import trimesh: its import costs about 0.4 s, a fifth of the command
line's start-up target (docs/performance.md, "Start-up"). :func:`read_ply_vertices` reads the
layouts clouds and meshes are written in (a ``vertex`` element of scalar properties that include
x, y and z, in ASCII or binary of either byte order, after elements of fixed size in a binary
file); for any other layout it returns ``None`` and the caller falls back to trimesh. Each
coordinate is read at its declared type, then widened to float64, as trimesh does, so both give
the same numbers (``tests/test_cloud_ply.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsq.input_limits import PlyLayout

__all__ = ["read_ply_vertices"]


def read_ply_vertices(path: str | Path, layout: PlyLayout) -> np.ndarray | None:
    """The x, y, z of the ``vertex`` element of the PLY ``path`` whose header is ``layout``:
    (n, 3) float64, or (0, 3) when the file has no vertex element; ``None`` when the layout is
    one this reader leaves to trimesh. Raises ``ValueError`` when the data do not parse or a
    binary file is shorter than the vertices need."""
    names = [element.name for element in layout.elements]
    if "vertex" not in names:
        return np.zeros((0, 3))
    index = names.index("vertex")
    vertex = layout.elements[index]
    codes = dict(vertex.properties)
    columns = [name for name, _ in vertex.properties]
    if vertex.record_bytes is None or any(axis not in codes for axis in "xyz") or len(set(columns)) < len(columns):
        return None
    if vertex.count == 0:
        return np.zeros((0, 3))
    if layout.format == "ascii":
        # The vertex rows follow the header and one line per record of each element before them.
        skip = layout.header_lines + sum(element.count for element in layout.elements[:index])
        rows = np.loadtxt(path, dtype=np.float64, skiprows=skip, max_rows=vertex.count, ndmin=2,
                          usecols=[columns.index(axis) for axis in "xyz"])
        if rows.shape[0] != vertex.count:
            raise ValueError(f"{rows.shape[0]} vertex rows where the header declares {vertex.count}")
        # At the declared type first, as trimesh reads it (a 'float' property is float32).
        return np.stack([rows[:, k].astype(codes[axis]).astype(np.float64) for k, axis in enumerate("xyz")], axis=1)
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(layout.format)
    before = layout.elements[:index]
    if order is None or any(element.record_bytes is None for element in before):
        return None
    offset = layout.header_bytes + sum(element.count * element.record_bytes for element in before)  # type: ignore[operator]
    dtype = np.dtype([(name, order + code) for name, code in vertex.properties])  # type: ignore[operator]
    need = offset + vertex.count * dtype.itemsize
    size = Path(path).stat().st_size
    if size < need:
        raise ValueError(f"truncated ({size:,} bytes; its vertices need {need:,})")
    records = np.fromfile(path, dtype=dtype, count=vertex.count, offset=offset)
    return np.stack([records[axis].astype(np.float64) for axis in "xyz"], axis=1)

