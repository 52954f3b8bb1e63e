"""Table files of every stage: summary CSVs (floats to 6 significant digits) and Parquet row
tables, written atomically and read back. Below every stage, so that a stage, the report and
the tests read one format through one reader."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Sequence

import pyarrow.parquet as pq

from dsq.atomic import atomic_file

__all__ = ["read_csv", "read_rows", "write_csv"]


def write_csv(summary: Sequence[dict[str, Any]], path: Path, columns: Sequence[str] | None = None) -> None:
    """Write summary rows as CSV (floats with 6 significant digits). ``columns`` name the
    header (default: the first row's keys), so that a table with no rows is a header line."""
    if columns is None:
        if not summary:
            raise ValueError(f"{path.name}: no rows and no columns to write")
        columns = list(summary[0])
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in summary:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    with atomic_file(path) as tmp:
        tmp.write_text(buffer.getvalue())


def read_csv(path: Path) -> list[dict[str, Any]]:
    """Summary rows back from CSV: ``count`` as int, other numeric cells as float, the rest
    (class, object, method names) as text."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key, value in row.items():
            if key == "count":
                row[key] = int(value)
                continue
            try:
                row[key] = float(value)
            except ValueError:
                pass
    return rows


def read_rows(path: Path, columns: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The rows of a Parquet table (``columns`` only, when given) as dicts."""
    return pq.read_table(path, columns=None if columns is None else list(columns)).to_pylist()
