"""Grasping on the completion network's shape: a lever measured on the trials' code path, not a
method of the stage.

    python -m benchmarks.grasp_completion [--params params.yaml] [--trials 10] [--resolution 32]
                                          [--models data/models]

The hull planner (:func:`dsq.grasp.hull.plan_hull_grasps`) is run twice on every placement of
the grasp stage's household set (the stage's own placements and seed, so its ``hull`` rows
are reproduced exactly): once on the visible points, as the stage's ``hull`` method, and once
on the visible points plus the centres of the cells that the completion
(:class:`dsq.completion.completer.Completer`, ``complete.pt`` of ``--models``) fills on a
``--resolution``³ grid over its bounds (``completion_hull``). The completed hull sees the
unseen back of the object, which the visible points' hull extruded to the table does not.
Prints the successes, the failure stages, the per-object counts, McNemar's exact test on the
paired placements and the hardware; nothing is written but a temporary log folder. Runs on
one process (the extra method is registered in this process only).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from dsq.completion.completer import Completer
from dsq.estimate.table import TablePlane
from dsq.grasp.hull import plan_hull_grasps
from dsq.hardware import describe
from dsq.methods import METHODS
from dsq.trials import trial
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
from dsq.trials.household import household_set
from dsq.trials.trial_stats import paired_comparison
from dsq.workers import Backend

#: The lever's name in the trial rows.
LEVER = "completion_hull"


def completed_points(completer: Completer, points: np.ndarray, viewpoint: np.ndarray, table_point: np.ndarray,
                     table_normal: np.ndarray, resolution: int) -> np.ndarray:
    """The visible ``points`` (n, 3) and the centres (m, 3) of the cells of a ``resolution``³ grid
    over the completion's bounds that it fills, stacked (n + m, 3); the table is the plane
    through ``table_point`` (3,) with normal ``table_normal`` (3,, pointing up)."""
    normal = np.asarray(table_normal, np.float64) / np.linalg.norm(table_normal)
    completion = completer.complete(points, viewpoint, TablePlane(normal, -float(normal @ table_point)))
    lo, hi = completion.bounds()
    axes = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.concatenate([points, grid[completion.occupancy(grid)]])


def register(completer: Completer, resolution: int) -> None:
    """Make :data:`LEVER` a point planner of the trials in this process."""

    def plan(points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray, rng: np.random.Generator,
             viewpoint: np.ndarray | None = None, settings: Any = None) -> list:
        filled = completed_points(completer, points, viewpoint, table_point, table_normal, resolution)
        return plan_hull_grasps(filled, table_point, table_normal, rng, viewpoint=viewpoint, settings=settings)

    METHODS[LEVER] = dataclasses.replace(METHODS["hull"], name=LEVER, label="completion's hull")
    trial.POINT_PLANNERS[LEVER] = plan
    trial.METHODS = (*trial.METHODS, LEVER)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--trials", type=int, default=10, help="trials per household object (default 10)")
    parser.add_argument("--resolution", type=int, default=32, help="grid of the completion's cells (default 32)")
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="the folder of complete.pt")
    args = parser.parse_args()

    params = yaml.safe_load(args.params.read_text())
    params["grasp"] = {**params["grasp"], "workers": 1}
    register(Completer.load(args.models / "complete.pt"), args.resolution)
    settings = GraspSettings.from_params(params)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as logs:
        jobs = trial_jobs(household_set("household"), ["hull", LEVER], args.trials, int(params["seed"]), Path(logs))
        rows = run_jobs(jobs, settings, Backend.from_params(params), args.models)
    by_method = {m: [r for r in rows if r["method"] == m] for m in ("hull", LEVER)}
    per_object = collections.defaultdict(dict)
    for method, picked in by_method.items():
        for row in picked:
            per_object[row["object"]][method] = per_object[row["object"]].get(method, 0) + int(row["success"])
    print(json.dumps({
        "trials": len(rows), "seconds": round(time.perf_counter() - started, 1), "resolution": args.resolution,
        "success": {m: sum(r["success"] for r in picked) for m, picked in by_method.items()},
        "failure_stages": {m: collections.Counter(r["failure_stage"] for r in picked if not r["success"])
                           for m, picked in by_method.items()},
        "per_object": per_object,
        "mcnemar": dataclasses.asdict(paired_comparison(rows, LEVER, "hull")),
        "hardware": describe(),
    }, indent=2, default=str))


if __name__ == "__main__":
    main()
