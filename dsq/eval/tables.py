"""The evaluation's tables: ``predictions.parquet`` (one row per sample and method) and its
summaries ``primitives.csv`` (Table 4.1), ``objects.csv`` (Table 4.2), ``free_pose.csv`` and
``tabletop.csv`` (objects no one in the project made, :mod:`dsq.eval.external`; one row per
mesh), written with :func:`dsq.tables.write_csv`.

Each summary has one row per class and a final ``all`` row (over every sample of the table),
with, per method, the IoU mean, its (population) standard deviation, the mean fitting loss
of the visible points (cm²) and the median time per sample (ms); ``count`` is the number of
samples, the same for every method of a table. Where the table has a ``ceiling``
(:mod:`dsq.eval.ceiling`), every other method also has ``{method}_of_ceiling``: its mean IoU
over the ceiling's.

:func:`naive_comparison` gives the out-of-distribution tables' paired comparison of the
headline method with the best naive completion: the mean per-mesh IoU difference with a
bootstrap 95 % interval that resamples meshes (the views of one mesh are not independent).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dsq.atomic import atomic_file
from dsq.methods import HEADLINE, METHODS, table_methods
from dsq.seeding import rng_for

#: Bootstrap resamples of the paired comparison.
BOOTSTRAP_RESAMPLES = 2000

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
        if "ceiling" in methods:
            for m in methods:
                if m != "ceiling":
                    entry[f"{m}_of_ceiling"] = entry[f"{m}_iou_mean"] / max(entry["ceiling_iou_mean"], 1e-12)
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
    if "tabletop" in out:
        iou = out["tabletop"]["iou_mean"]
        out["tabletop"]["table_gain"] = iou["dsqnet_vis"] - iou["dsqnet_vis_no_table"]
    if "objects" in out:
        iou = out["objects"]["iou_mean"]
        out["objects"]["dsqnet_minus_icp"] = iou["dsqnet"] - iou["icp"]
        out["objects"]["dsqnet_vis_minus_dsqnet"] = iou["dsqnet_vis"] - iou["dsqnet"]
    return out


def naive_comparison(rows: Sequence[dict[str, Any]], table: str, seed: int,
                     resamples: int = BOOTSTRAP_RESAMPLES, method: str | None = None) -> dict[str, Any]:
    """``method`` (the headline method of ``table`` unless told) against its best naive completion (the ``points``
    method with the highest mean IoU), paired by sample: mean IoUs, the difference of means,
    its bootstrap 95 % interval over meshes (``resamples`` resamples of the per-mesh mean
    differences, from ``rng_for(seed, "bootstrap", table)``), and the fraction of the ceiling
    reached (mean IoU over the ceiling's mean). Empty for a table without rows."""
    ours = HEADLINE[table] if method is None else method
    mine = [r for r in rows if r["table"] == table]
    if not mine:
        return {}
    iou = {(r["sample_id"], r["method"]): float(r["iou"]) for r in mine}
    samples = sorted({r["sample_id"] for r in mine})
    mesh_of = {r["sample_id"]: r["object_id"] for r in mine}

    def mean(method: str) -> float:
        return float(np.mean([iou[s, method] for s in samples]))

    naive = [m for m in table_methods(table) if METHODS[m].kind == "points"]
    best = max(naive, key=mean)
    meshes = sorted(set(mesh_of.values()))
    per_mesh = np.array([np.mean([iou[s, ours] - iou[s, best] for s in samples if mesh_of[s] == name])
                         for name in meshes])
    picks = rng_for(seed, "bootstrap", table).integers(len(meshes), size=(resamples, len(meshes)))
    boot = per_mesh[picks].mean(axis=1)
    out = {"method": ours, "best_naive": best, "iou": mean(ours), "best_naive_iou": mean(best),
           "difference": mean(ours) - mean(best), "difference_per_mesh": float(per_mesh.mean()),
           "ci95": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
           "meshes": len(meshes), "samples": len(samples), "resamples": resamples}
    if "ceiling" in table_methods(table):
        out["ceiling_iou"] = mean("ceiling")
        out["of_ceiling"] = mean(ours) / max(mean("ceiling"), 1e-12)
    return out
