"""Arrow schemas of the segmentation and fitting shards, and their array round trip.

Point arrays are fixed-size lists of float32 (DESIGN.md §3), so a shard column converts to a
dense (rows, count, 3) numpy array with two flattens and no per-row work.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq


def points_type(count: int) -> pa.DataType:
    """``fixed_size_list<fixed_size_list<float32, 3>, count>``."""
    return pa.list_(pa.list_(pa.float32(), 3), count)


#: Columns every sample carries: which object, which split, which view.
_IDENTITY_FIELDS: list[tuple[str, pa.DataType]] = [
    ("sample_id", pa.string()),
    ("object_id", pa.string()),
    ("class", pa.string()),
    ("split", pa.string()),
    ("view", pa.int16()),
]


def seg_schema(points: int) -> pa.Schema:
    """Segmentation samples: one partial view of one object, canonical frame."""
    return pa.schema(
        _IDENTITY_FIELDS
        + [
            ("num_parts", pa.int8()),
            ("points", points_type(points)),
            ("labels", pa.list_(pa.uint8(), points)),
            ("canonical_from_mesh", pa.list_(pa.float64(), 16)),
        ]
    )


def fit_schema(points: int, surface: int) -> pa.Schema:
    """Fitting samples: the visible points of one primitive, its full ground-truth surface and
    its DSQ, all in the canonical frame of the visible points."""
    return pa.schema(
        _IDENTITY_FIELDS
        + [
            ("part", pa.int8()),
            ("primitive", pa.string()),
            ("points", points_type(points)),
            ("surface", points_type(surface)),
            ("dsq", pa.string()),
            ("canonical_from_mesh", pa.list_(pa.float64(), 16)),
        ]
    )


def identity_columns(sample_ids: list[str], obj: dict, views: list[int]) -> list[pa.Array]:
    """The identity columns of one object's samples, in schema order."""
    k = len(sample_ids)
    return [
        pa.array(sample_ids, pa.string()),
        pa.array([obj["object_id"]] * k, pa.string()),
        pa.array([obj["class"]] * k, pa.string()),
        pa.array([obj["split"]] * k, pa.string()),
        pa.array(views, pa.int16()),
    ]


def points_array(values: np.ndarray) -> pa.FixedSizeListArray:
    """(rows, count, 3) float → Arrow ``fixed_size_list<fixed_size_list<float32, 3>, count>``."""
    rows, count, _ = values.shape
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1), pa.float32())
    return pa.FixedSizeListArray.from_arrays(pa.FixedSizeListArray.from_arrays(flat, 3), count)


def fixed_array(values: np.ndarray, dtype: pa.DataType) -> pa.FixedSizeListArray:
    """(rows, width) → Arrow ``fixed_size_list<dtype, width>``."""
    rows, width = values.shape
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), dtype), width)


def column_points(table: pa.Table, name: str) -> np.ndarray:
    """A points column as a dense (rows, count, 3) float32 array."""
    column = table.column(name).combine_chunks()
    count = column.type.list_size
    flat = pc.list_flatten(pc.list_flatten(column)).to_numpy()
    return flat.reshape(len(column), count, 3)


def column_fixed(table: pa.Table, name: str) -> np.ndarray:
    """A fixed-size list column as a dense (rows, width) array."""
    column = table.column(name).combine_chunks()
    return pc.list_flatten(column).to_numpy().reshape(len(column), column.type.list_size)


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.parquet"


def read_split(root: str | Path, split: str) -> pa.Table:
    """All shards of one split under ``root`` (``root/split=<split>/shard-*.parquet``)."""
    files = sorted((Path(root) / f"split={split}").glob("shard-*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no shards for split '{split}'")
    return pa.concat_tables([pq.read_table(f) for f in files])
