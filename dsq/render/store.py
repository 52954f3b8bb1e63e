"""The per-object view files of stage ``render`` and their reader (no open3d needed).

``data/views/<object_id>.parquet``, one row per kept view:

==============  =====================================  ===========================================
column          Arrow type                             meaning
==============  =====================================  ===========================================
object_id       string
class           string
view            int16                                  index of the view direction (0 .. views−1)
points          list<fixed_size_list<float32, 3>>      partial cloud, object mesh frame, metres
labels          list<uint8>                            part index (into ``parts``) of each point
camera_pose     fixed_size_list<float64, 16>           row-major 4×4 camera-to-mesh (OpenCV axes)
intrinsics      fixed_size_list<float64, 6>            fx, fy, cx, cy, width, height
==============  =====================================  ===========================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

VIEW_SCHEMA = pa.schema(
    [
        ("object_id", pa.string()),
        ("class", pa.string()),
        ("view", pa.int16()),
        ("points", pa.list_(pa.list_(pa.float32(), 3))),
        ("labels", pa.list_(pa.uint8())),
        ("camera_pose", pa.list_(pa.float64(), 16)),
        ("intrinsics", pa.list_(pa.float64(), 6)),
    ]
)


@dataclass
class View:
    """One rendered view, as the shard stage reads it.

    ``points`` (n, 3) float32 in the object's mesh frame; ``labels`` (n,) uint8 part index;
    ``camera_pose`` (4, 4) float64 camera-to-mesh (OpenCV axes: z forward, x right, y down);
    ``intrinsics`` (6,) float64 fx, fy, cx, cy, width, height.
    """

    object_id: str
    cls: str
    view: int
    points: np.ndarray
    labels: np.ndarray
    camera_pose: np.ndarray
    intrinsics: np.ndarray

    @property
    def camera_centre(self) -> np.ndarray:
        """(3,) optical centre in the mesh frame."""
        return self.camera_pose[:3, 3]


def views_table(
    object_id: str,
    cls: str,
    view_ids: Sequence[int],
    poses: Sequence[np.ndarray],
    points: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    intrinsics: np.ndarray,
) -> pa.Table:
    """The Arrow table (:data:`VIEW_SCHEMA`) of one object's k views: ``poses`` k × (4, 4),
    ``points`` k × (n_i, 3), ``labels`` k × (n_i,), ``intrinsics`` (6,)."""
    k = len(view_ids)
    counts = np.array([len(p) for p in points], dtype=np.int64)
    offsets = pa.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32))
    flat = np.concatenate(points).astype(np.float32) if k else np.empty((0, 3), np.float32)
    labs = np.concatenate(labels).astype(np.uint8) if k else np.empty(0, np.uint8)
    xyz = pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1), pa.float32()), 3)
    pose_flat = np.asarray(poses, dtype=np.float64).reshape(-1)
    intr_flat = np.tile(np.asarray(intrinsics, np.float64), k)
    return pa.Table.from_arrays(
        [
            pa.array([object_id] * k, pa.string()),
            pa.array([cls] * k, pa.string()),
            pa.array(list(view_ids), pa.int16()),
            pa.ListArray.from_arrays(offsets, xyz),
            pa.ListArray.from_arrays(offsets, pa.array(labs, pa.uint8())),
            pa.FixedSizeListArray.from_arrays(pa.array(pose_flat, pa.float64()), 16),
            pa.FixedSizeListArray.from_arrays(pa.array(intr_flat, pa.float64()), 6),
        ],
        schema=VIEW_SCHEMA,
    )


def write_views(table: pa.Table, path: str | Path) -> None:
    """Write one object's views table to ``path`` (Parquet, deterministic bytes).

    No dictionary encoding (it is wasted effort on float coordinates and made writing ~6×
    slower), and the point coordinates byte-stream-split, which makes noisy float32 data
    compress ~20 % better under snappy.
    """
    pq.write_table(
        table,
        str(path),
        compression="snappy",
        use_dictionary=False,
        column_encoding={"points.list.element.list.element": "BYTE_STREAM_SPLIT"},
    )


def read_views(path: str | Path) -> list[View]:
    """All views stored in one object's Parquet file, or in every ``*.parquet`` of a directory
    (sorted by file name), in stored order. Vectorised: one flatten per column, then splits."""
    path = Path(path)
    if path.is_dir():
        return [v for f in sorted(path.glob("*.parquet")) for v in read_views(f)]
    table = pq.read_table(path).combine_chunks()
    n = table.num_rows
    if n == 0:
        return []
    points = table.column("points")
    counts = pc.list_value_length(points).to_numpy().astype(np.int64)
    xyz = pc.list_flatten(pc.list_flatten(points)).to_numpy().astype(np.float32, copy=False)
    labels = pc.list_flatten(table.column("labels")).to_numpy().astype(np.uint8, copy=False)
    poses = pc.list_flatten(table.column("camera_pose")).to_numpy().reshape(n, 4, 4)
    intr = pc.list_flatten(table.column("intrinsics")).to_numpy().reshape(n, 6)
    cuts = np.cumsum(counts)[:-1]
    ids = table.column("object_id").to_pylist()
    classes = table.column("class").to_pylist()
    view_ids = table.column("view").to_pylist()
    return [
        View(ids[i], classes[i], int(view_ids[i]), p, lab, poses[i].copy(), intr[i].copy())
        for i, (p, lab) in enumerate(zip(np.split(xyz.reshape(-1, 3), cuts), np.split(labels, cuts)))
    ]
