"""The documented size limits of users' files, checked from the files' headers before anything
is allocated: a header that declares more than the file holds (truncated, or lying) and a
file beyond a limit are refused with one line.

| input | limit |
| --- | --- |
| point cloud (PLY, PCD, XYZ, NPY) | :data:`MAX_CLOUD_POINTS` points, :data:`MAX_CLOUD_BYTES` bytes |
| mesh of a mesh set (OBJ, STL, PLY) | :data:`MAX_MESH_FACES` faces, :data:`MAX_MESH_BYTES` bytes |
| params file | ``dsq.config.MAX_PARAMS_BYTES``, nesting and alias expansion bounded there |
| model file | ``dsq.nets.model_file.MAX_MODEL_BYTES`` |

A PLY header is read once into a :class:`PlyLayout` (:func:`ply_layout`: format, elements in
file order, their properties' types), from which the size checks and the numpy vertex reader
(:mod:`dsq.cloud.ply`) both work.

Pure Python and numpy, so the command line refuses a bad file before torch or open3d loads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsq.errors import DsqError

__all__ = [
    "MAX_CLOUD_BYTES",
    "MAX_CLOUD_POINTS",
    "MAX_MESH_BYTES",
    "MAX_MESH_FACES",
    "PLY_SCALAR_TYPES",
    "InputSizeError",
    "PlyElement",
    "PlyLayout",
    "check_mesh_file",
    "check_npy_size",
    "check_ply_size",
    "count_lines",
    "ply_header",
    "ply_layout",
]

#: One object's view holds tens of thousands of points (the Azure-Kinect-like camera at 0.5 m:
#: 4000 median, 24 000 at most); two million is a whole depth frame at 1080p.
MAX_CLOUD_POINTS = 2_000_000
#: A cloud file's size (XYZ text of two million points is about 60 MB).
MAX_CLOUD_BYTES = 256 << 20
#: A trial mesh's faces: convex decomposition and collision meshes of a 10-million-face scan
#: need tens of GB; a household scan (YCB's 16k meshes) has about 30 000.
MAX_MESH_FACES = 200_000
MAX_MESH_BYTES = 256 << 20


class InputSizeError(DsqError):
    """A file beyond a documented limit, or one that holds less than its header declares."""


#: PLY scalar types → numpy type codes (without byte order).
PLY_SCALAR_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
#: How much of a file is searched for ``end_header``.
HEADER_BYTES = 64 << 10


@dataclass(frozen=True)
class PlyElement:
    """One element of a PLY header: its name, declared count and properties as (name, numpy
    type code); a list property, or a scalar of an unknown type, has the type ``None``."""

    name: str
    count: int
    properties: tuple[tuple[str, str | None], ...]

    @property
    def record_bytes(self) -> int | None:
        """Bytes per record in a binary file, or ``None`` when a property's size varies."""
        if any(code is None for _, code in self.properties):
            return None
        return sum(int(code[1]) for _, code in self.properties)  # type: ignore[index]


@dataclass(frozen=True)
class PlyLayout:
    """A PLY header: ``format`` (``ascii``, ``binary_little_endian`` or
    ``binary_big_endian``), its elements in file order, and the header's length in bytes and
    in lines."""

    format: str
    elements: tuple[PlyElement, ...]
    header_bytes: int
    header_lines: int


def ply_layout(path: str | Path) -> PlyLayout | None:
    """The layout the header of ``path`` declares, or ``None`` when the file does not start
    with ``ply`` or has no ``end_header`` in its first :data:`HEADER_BYTES`."""
    with open(path, "rb") as handle:
        head = handle.read(HEADER_BYTES)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return None
    length = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
    fmt, elements = "", []
    for line in head[:end].decode("ascii", errors="replace").splitlines():
        words = line.split()
        if words[:1] == ["format"] and len(words) > 1:
            fmt = words[1]
        elif words[:1] == ["element"] and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"] and elements and len(words) >= 3:
            code = PLY_SCALAR_TYPES.get(words[1]) if len(words) == 3 else None
            elements[-1][2].append((words[-1], code))
    return PlyLayout(fmt, tuple(PlyElement(name, count, tuple(props)) for name, count, props in elements), length,
                     head[:length].count(b"\n"))



def count_lines(path: Path, start: int = 0) -> int:
    """Newlines of ``path`` from byte ``start`` on, counted in 1 MiB blocks."""
    count = 0
    with open(path, "rb") as handle:
        handle.seek(start)
        while block := handle.read(1 << 20):
            count += block.count(b"\n")
    return count


def _summary(layout: PlyLayout) -> tuple[str, dict[str, tuple[int, int | None]], int]:
    return layout.format, {e.name: (e.count, e.record_bytes) for e in layout.elements}, layout.header_bytes


def ply_header(path: Path) -> tuple[str, dict[str, tuple[int, int | None]], int]:
    """A PLY's format, its elements as name → (declared count, bytes per element or None
    when it has list properties), and the header's length in bytes; :class:`InputSizeError`
    for a header that is not PLY."""
    layout = ply_layout(path)
    if layout is None:
        raise InputSizeError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    return _summary(layout)


def check_ply_size(path: Path, element: str, limit: int, what: str, layout: PlyLayout | None = None) -> int:
    """The declared count of ``element`` in the PLY ``path``, refused above ``limit`` or
    when a binary file is shorter than its fixed-size elements need; ``layout``: its header,
    when the caller has read it already."""
    fmt, elements, length = ply_header(path) if layout is None else _summary(layout)
    count = elements.get(element, (0, 0))[0]
    if count > limit:
        raise InputSizeError(f"{path}: declares {count:,} {what}; at most {limit:,} are read")
    if fmt.startswith("binary"):
        need = length + sum(n * size for n, size in elements.values() if size is not None)
        if all(size is not None for _, size in elements.values()) and path.stat().st_size < need:
            raise InputSizeError(f"{path}: truncated ({path.stat().st_size:,} bytes; its header declares {need:,})")
    return count


def check_npy_size(path: Path, limit_rows: int) -> tuple[int, ...]:
    """The shape an NPY file's header declares, refused above ``limit_rows`` rows or when the
    file holds fewer bytes than that shape needs."""
    with open(path, "rb") as handle:
        try:
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
        except (ValueError, OSError, SyntaxError) as exc:
            raise InputSizeError(f"{path}: unreadable NPY header ({str(exc).splitlines()[0][:80]})") from None
        offset = handle.tell()
    rows = int(shape[0]) if shape else 1
    if rows > limit_rows:
        raise InputSizeError(f"{path}: holds {rows:,} points; at most {limit_rows:,} are read "
                             "(downsample it first, e.g. with open3d's voxel_down_sample)")
    if not dtype.hasobject:
        need = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if path.stat().st_size < need:
            raise InputSizeError(f"{path}: truncated ({path.stat().st_size:,} bytes; its header declares {need:,})")
    return tuple(int(s) for s in shape)


def check_mesh_file(path: Path) -> int:
    """The face count of a mesh file (OBJ, STL or PLY) read from its header or its lines,
    without loading it; :class:`InputSizeError` above :data:`MAX_MESH_FACES` faces or
    :data:`MAX_MESH_BYTES` bytes, or for a binary STL or PLY shorter than it declares."""
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_MESH_BYTES:
        raise InputSizeError(f"{path}: {size >> 20} MiB; meshes of at most {MAX_MESH_BYTES >> 20} MiB and "
                             f"{MAX_MESH_FACES:,} faces are read (simplify it first)")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        faces = check_ply_size(path, "face", MAX_MESH_FACES, "faces (simplify it first)")
    elif suffix == ".stl":
        with open(path, "rb") as handle:
            head = handle.read(4096)
        if head.lstrip().startswith(b"solid") and b"facet" in head:  # ASCII STL
            faces = _count_token(path, b"facet normal")
        else:
            head = head[:84]
            faces = int(np.frombuffer(head[80:84], "<u4")[0]) if len(head) == 84 else 0
            if size < 84 + 50 * faces:
                raise InputSizeError(f"{path}: truncated binary STL ({size:,} bytes for {faces:,} declared faces)")
    else:  # OBJ: one face per line that starts with "f"
        faces = _count_token(path, b"\nf ") + _count_token(path, b"\nf\t")
    if faces > MAX_MESH_FACES:
        raise InputSizeError(f"{path}: {faces:,} faces; meshes of at most {MAX_MESH_FACES:,} faces are read "
                             "(simplify it first, e.g. with open3d's simplify_quadric_decimation)")
    return faces


def _count_token(path: Path, token: bytes) -> int:
    """Occurrences of ``token`` in ``path`` (read in 1 MiB blocks, overlapping by its length;
    a token at the very start counts when it begins with a newline)."""
    count, tail = 0, b"\n"
    with open(path, "rb") as handle:
        while block := handle.read(1 << 20):
            joined = tail + block
            count += joined.count(token)
            tail = joined[-(len(token) - 1):] if len(token) > 1 else b""
    return count
