"""Levers on the trained completion network at inference time, measured on the evaluate stage's
own out-of-distribution samples: none of them is a method of the stage.

    python -m benchmarks.completion_levers [--params params.yaml] [--models data/models]
                                           [--turns 4] [--thresholds 0.4,0.45,0.5,0.55]
                                           [--predictions reports/eval/predictions.parquet]
                                           [--meshes N] [--workers 2]

Every sample of both out-of-distribution tables (:func:`dsq.eval.external.external_samples`
with the stage's seed, views and meshes) is completed once by ``complete.pt`` of ``--models``
and scored on the stage's voxel grid (:func:`dsq.eval.evaluation.iou_completion_mesh`'s: the
completion's occupied cells and the mesh's bounds, ``evaluate.iou_resolution``), five ways:

- ``stage``: the stage's own completion (probability > 0.5); it reproduces the stage's
  ``completion`` rows, and the benchmark says how many of them it matched;
- ``turns``: test-time turns: the probability averaged over ``--turns`` rolls of the view about
  its axis, every second one mirrored (the turns training draws at random,
  :func:`dsq.completion.training.turn_batch`), each encoded and decoded anew;
- ``threshold t``: the stage's probability cut at each of ``--thresholds`` (a sensitivity: a
  threshold picked on these meshes would be tuned on evaluation, so none is adopted from it);
- ``with hull``: the completion united with the visible points' hull (extruded to the table where
  it is known, :func:`dsq.eval.external.visible_hull`), which is the best naive completion on
  both tables and the better one on flat boxes;
- ``oracle`` (from ``--predictions``, when that file is there): per sample the best IoU of every
  method the stage scored but the ceiling, an upper bound on any rule that picks one of them.

Prints per table the mean IoU of each, the difference to the stage's completion and, for each,
the paired bootstrap against the best naive completion (:func:`dsq.eval.tables.naive_comparison`,
resampling meshes); then the hardware. Nothing is written.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dsq.completion.completer import Completer, ShapeCompletion
from dsq.completion.data import DOMAIN
from dsq.completion.training import turn_batch
from dsq.config import load_params
from dsq.eval.evaluation import EvaluateSettings
from dsq.eval.external import EXTERNAL_MESHES, PROTOCOLS, external_samples, visible_hull
from dsq.eval.tables import naive_comparison
from dsq.hardware import describe
from dsq.methods import METHODS, table_methods
from dsq.metrics.iou import mesh_bounds, mesh_occupancy, voxel_grid, voxel_iou
from dsq.render.settings import RenderSettings

_STATE: dict[str, Any] = {}


def turned_probability(completion: ShapeCompletion, points: np.ndarray, turns: int) -> np.ndarray:
    """The occupancy probability (m,) of ``points`` (m, 3) (cloud frame) averaged over ``turns``
    rolls of the view about its axis by 2π·⌊j/2⌋/⌈turns/2⌉, mirrored in x for odd j (0 outside
    the network's domain); ``turns`` = 1 is :meth:`ShapeCompletion.probability`."""
    local = completion.frame.to_frame(points)
    inside = np.all((local > DOMAIN[0]) & (local < DOMAIN[1]), axis=1)
    queries = torch.from_numpy(local[inside].astype(np.float32))[None]
    table = torch.from_numpy(completion.frame.table_code)[None].float()
    rolls = math.ceil(turns / 2)
    total = torch.zeros(queries.shape[1])
    with torch.no_grad():
        for j in range(turns):
            angle = torch.tensor([2.0 * math.pi * (j // 2) / rolls])
            inputs, code_table, turned = turn_batch(completion.inputs, table, queries, angle, torch.tensor([j % 2 == 1]))
            code = completion.net.encode(inputs, code_table)
            total += torch.sigmoid(completion.net.decode(code, turned, inputs, code_table))[0]
    out = np.zeros(len(local))
    out[inside] = (total / turns).numpy()
    return out


def _init(models: str, threads: int) -> None:
    torch.set_num_threads(threads)
    _STATE["completer"] = Completer.load(Path(models) / "complete.pt")


def score_sample(job: tuple[Any, int, int, tuple[float, ...], int]) -> dict[str, Any]:
    """The IoUs of one external sample under every lever (module docstring)."""
    sample, resolution, turns, thresholds, seed = job
    completion = _STATE["completer"].complete(sample.points, sample.camera, sample.table, seed)
    lo_c, hi_c = completion.bounds()
    lo_m, hi_m = mesh_bounds(sample.mesh)
    centres, _, _ = voxel_grid(np.minimum(lo_c, lo_m), np.maximum(hi_c, hi_m), resolution)
    truth = mesh_occupancy(sample.mesh, centres)
    possible = ~completion.free.seen_empty(centres)
    if completion.table is not None:
        possible &= completion.table.height(centres) >= 0.0
    single = np.zeros(len(centres))
    single[possible] = completion.probability(centres[possible])
    turned = np.zeros(len(centres))
    turned[possible] = turned_probability(completion, centres[possible], turns)
    hull = visible_hull(sample.points, sample.table)
    hull_cells = mesh_occupancy(hull, centres) if hull is not None else np.zeros(len(centres), bool)
    stage = possible & (single > 0.5)
    iou = {"stage": voxel_iou(stage, truth), "turns": voxel_iou(possible & (turned > 0.5), truth),
           "with hull": voxel_iou(stage | hull_cells, truth)}
    iou.update({f"threshold {t:g}": voxel_iou(possible & (single > t), truth) for t in thresholds})
    return {"sample_id": sample.sample_id, "object_id": sample.name, "table": sample.protocol, "iou": iou}


def stage_rows(path: Path) -> list[dict[str, Any]]:
    """The out-of-distribution rows of the stage's ``predictions.parquet`` (empty when absent)."""
    if not path.is_file():
        return []
    import pyarrow.parquet as pq

    data = pq.read_table(path, columns=["sample_id", "object_id", "method", "table", "iou"]).to_pylist()
    return [r for r in data if r["table"] in PROTOCOLS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="the folder of complete.pt")
    parser.add_argument("--turns", type=int, default=4, help="test-time turns, half of them mirrored (default 4)")
    parser.add_argument("--thresholds", default="0.4,0.45,0.5,0.55", help="probability cuts, comma-separated")
    parser.add_argument("--predictions", type=Path, default=Path("reports/eval/predictions.parquet"))
    parser.add_argument("--meshes", type=int, default=None, help="the first N external meshes (default: the stage's)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.turns < 1:
        parser.error("--turns must be at least 1")
    thresholds = tuple(float(t) for t in args.thresholds.split(","))
    params = load_params(args.params)
    settings = EvaluateSettings.from_params(params)
    names = EXTERNAL_MESHES[: args.meshes or settings.external.meshes]
    samples = external_samples(settings.seed, settings.external.views_per_mesh, RenderSettings.from_params(params),
                               names)
    jobs = [(s, settings.iou_resolution, args.turns, thresholds, settings.seed) for s in samples]
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.workers, _init, (str(args.models), 1)) as pool:
        scored = pool.map(score_sample, jobs, chunksize=1)
    seconds = time.perf_counter() - start

    recorded = stage_rows(args.predictions)
    stage_iou = {(r["sample_id"], r["method"]): r["iou"] for r in recorded}
    matched = sum(abs(stage_iou.get((s["sample_id"], "completion"), math.nan) - s["iou"]["stage"]) < 1e-9
                  for s in scored)
    print(f"{len(scored)} samples of {len(names)} meshes; the stage's completion rows matched: {matched} of "
          f"{sum((s['sample_id'], 'completion') in stage_iou for s in scored)} recorded")
    levers = list(scored[0]["iou"])
    for table in PROTOCOLS:
        mine = [s for s in scored if s["table"] == table]
        ids = {s["sample_id"] for s in mine}
        naive = [r for r in recorded if r["table"] == table and r["sample_id"] in ids
                 and r["method"] in table_methods(table) and METHODS[r["method"]].kind in ("points", "truth")]
        rows = naive + [{"sample_id": s["sample_id"], "object_id": s["object_id"], "table": table, "method": lever,
                         "iou": s["iou"][lever]} for s in mine for lever in levers]
        others = [r for r in recorded if r["table"] == table and r["method"] != "ceiling" and r["sample_id"] in ids]
        if others:
            best: dict[str, float] = {}
            for r in others:
                best[r["sample_id"]] = max(best.get(r["sample_id"], 0.0), r["iou"])
            rows += [{"sample_id": s["sample_id"], "object_id": s["object_id"], "table": table, "method": "oracle",
                      "iou": best[s["sample_id"]]} for s in mine]
            levers_here = [*levers, "oracle"]
        else:
            levers_here = levers
        base = float(np.mean([s["iou"]["stage"] for s in mine]))
        print(f"\n{table} ({len(mine)} samples)\n| lever | mean IoU | − stage | − best naive [paired 95 %] |\n"
              "| --- | --- | --- | --- |")
        for lever in levers_here:
            value = float(np.mean([r["iou"] for r in rows if r["method"] == lever]))
            versus = naive_comparison(rows, table, settings.seed, method=lever) if naive else {}
            against = (f"{versus['best_naive']} {versus['difference']:+.3f} [{versus['ci95'][0]:+.3f}, "
                       f"{versus['ci95'][1]:+.3f}]") if versus else "–"
            print(f"| {lever} | {value:.4f} | {value - base:+.4f} | {against} |")
    print(f"\n{seconds:.0f} s; {describe()}, {args.workers} worker process(es), one torch thread each")


if __name__ == "__main__":
    main()
