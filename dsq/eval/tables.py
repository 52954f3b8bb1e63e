"""The evaluation's tables: ``predictions.parquet`` (one row per sample and method) and its
summaries ``primitives.csv`` (Table 4.1), ``objects.csv`` (Table 4.2) and ``external.csv``
(objects no one in the project made, :mod:`dsq.eval.external`; one row per mesh), written
with :func:`dsq.tables.write_csv`.

Each summary has one row per class and a final ``all`` row (over every sample of the table),
with, per method, the IoU mean, its (population) standard deviation, the mean fitting loss
of the visible points (cm²) and the median time per sample (ms); ``count`` is the number of
samples, the same for every method of a table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dsq.atomic import atomic_file
from dsq.methods import table_methods

#: Arrow schema of ``reports/eval/predictions.parquet`` (DESIGN.md §5, plus table, fitting loss
#: and part count).
PREDICTION_SCHEMA = pa.schema([
    ("sample_id", pa.string()),
    ("object_id", pa.string()),
    ("class", pa.string()),
    ("view", pa.int16()),
    ("method", pa.string()),
    ("table", pa.string()),
    ("primitives", pa.string()),
    ("mesh", pa.string()),
    ("iou", pa.float64()),
    ("time_ms", pa.float64()),
    ("fit_loss_cm2", pa.float64()),
    ("parts", pa.int16()),
    # External objects: the 4×4 similarity (JSON) from the shipped mesh file into the sample
    # frame, so the ground truth can be rebuilt; empty for the project's own objects.
    ("mesh_pose", pa.string()),
])

def write_predictions(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Write the prediction rows (dicts with the :data:`PREDICTION_SCHEMA` columns)."""
    table = pa.Table.from_pylist(list(rows), schema=PREDICTION_SCHEMA)
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def summarise(rows: Sequence[dict[str, Any]], table: str, classes: Sequence[str]) -> list[dict[str, Any]]:
    """The summary rows of one table (see the module docstring), classes in ``classes`` order
    (those without samples left out), then ``all``."""
    methods = table_methods(table)
    mine = [r for r in rows if r["table"] == table]
    out = []
    for cls in [*classes, "all"]:
        sel = mine if cls == "all" else [r for r in mine if r["class"] == cls]
        if not sel:
            continue
        entry: dict[str, Any] = {"class": cls}
        counts = set()
        for m in methods:
            of = [r for r in sel if r["method"] == m]
            counts.add(len(of))
            iou = np.array([r["iou"] for r in of], dtype=float)
            entry[f"{m}_iou_mean"] = float(iou.mean()) if len(of) else float("nan")
            entry[f"{m}_iou_std"] = float(iou.std()) if len(of) else float("nan")
            entry[f"{m}_fit_loss_cm2"] = float(np.nanmean([r["fit_loss_cm2"] for r in of])) if of else float("nan")
            entry[f"{m}_time_ms_median"] = float(np.median([r["time_ms"] for r in of])) if of else float("nan")
        if len(counts) != 1:
            raise ValueError(f"{table}/{cls}: methods have different sample counts {sorted(counts)}")
        entry["count"] = counts.pop()
        out.append(entry)
    return out


def headline(summaries: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Headline numbers of both tables: mean IoU and median time per method, SDSFN's margins."""
    out: dict[str, Any] = {}
    for table, summary in summaries.items():
        overall = next((r for r in summary if r["class"] == "all"), None)
        if overall is None:
            continue
        out[table] = {
            "count": overall["count"],
            "iou_mean": {m: overall[f"{m}_iou_mean"] for m in table_methods(table)},
            "fit_loss_cm2": {m: overall[f"{m}_fit_loss_cm2"] for m in table_methods(table)},
            "time_ms_median": {m: overall[f"{m}_time_ms_median"] for m in table_methods(table)},
        }
    if "primitives" in out:
        iou = out["primitives"]["iou_mean"]
        out["primitives"]["sdsfn_minus_optim"] = iou["sdsfn"] - iou["optim"]
        out["primitives"]["sdsfn_vis_minus_sdsfn"] = iou["sdsfn_vis"] - iou["sdsfn"]
        out["primitives"]["optim_vis_minus_optim"] = iou["optim_vis"] - iou["optim"]
    if "external" in out:
        iou = out["external"]["iou_mean"]
        out["external"]["dsqnet_vis_minus_hull"] = iou["dsqnet_vis"] - iou["hull"]
    if "objects" in out:
        iou = out["objects"]["iou_mean"]
        out["objects"]["dsqnet_minus_icp"] = iou["dsqnet"] - iou["icp"]
        out["objects"]["dsqnet_vis_minus_dsqnet"] = iou["dsqnet_vis"] - iou["dsqnet"]
    return out
