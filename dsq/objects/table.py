"""The objects table, ``<objects>/objects.parquet``: its schema, its writer (stage ``synth``)
and the one reader every later stage uses.

One row per object: object_id, class, split, parts (DSQ JSON in the mesh frame), mesh (path
as stage ``synth`` was given it, repository-relative under ``dvc repro``), volume (float64,
m³), regenerations (int32).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import pyarrow as pa
import pyarrow.parquet as pq

from dsq.errors import DsqError

__all__ = ["OBJECTS_FILE", "SCHEMA", "ObjectTableError", "read_object_table", "write_object_table"]

OBJECTS_FILE = "objects.parquet"

SCHEMA = pa.schema(
    [
        ("object_id", pa.string()),
        ("class", pa.string()),
        ("split", pa.string()),
        ("parts", pa.string()),
        ("mesh", pa.string()),
        ("volume", pa.float64()),
        ("regenerations", pa.int32()),
    ]
)


class ObjectTableError(DsqError):
    """A missing, unreadable or incomplete objects table (one line naming the file)."""


def write_object_table(columns: dict[str, list[Any]], folder: Path) -> Path:
    """Write ``columns`` (name → values, the names of :data:`SCHEMA`) as ``folder/objects.parquet``."""
    path = Path(folder) / OBJECTS_FILE
    pq.write_table(pa.Table.from_pydict(columns, schema=SCHEMA), path)
    return path


def read_object_table(objects_dir: str | Path, columns: Sequence[str]) -> list[dict[str, Any]]:
    """The rows (in table order) of ``objects_dir/objects.parquet``, each a dict of ``columns``;
    :class:`ObjectTableError` when the file is missing, unreadable or lacks a column."""
    path = Path(objects_dir) / OBJECTS_FILE
    if not path.is_file():
        raise ObjectTableError(f"objects table not found: {path} (run stage synth first)")
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several kinds for a damaged file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ObjectTableError(f"cannot read {path}: {first}") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ObjectTableError(f"{path}: missing column(s) {', '.join(missing)}")
    return table.select(list(columns)).to_pylist()
