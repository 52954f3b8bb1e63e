"""Whole pick-and-place trial wall time: seconds per trial of stage ``grasp``'s code path.

    python -m benchmarks.trials [--params params.yaml] [--methods dsqnet_vis,gt] [--trials 1]
                                [--objects snack_box,cube,...]

Runs ``--trials`` trials of every Table 4.3 object (default: all of them) for each method,
one after the other in this process (one worker: every core goes to the one trial, as on the
2-core reference machine), with the models in ``data/models`` and the objects drawn at their
YCB sizes as the stage draws them, and logs to a temporary folder. Prints, per method, the median, 90th
percentile and maximum wall time of a whole trial (placement, settling, rendering,
perception, estimation, planning, IK and the simulated motion, log writing included), the
median planning time, the success count, and the hardware.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from dsq.hardware import describe
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
from dsq.trials.trial_objects import THESIS_OBJECTS, thesis_instances
from dsq.workers import Backend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--methods", default="dsqnet_vis,gt", help="comma-separated (default dsqnet_vis,gt)")
    parser.add_argument("--trials", type=int, default=1, help="trials per object and method (default 1)")
    parser.add_argument("--objects", default=",".join(THESIS_OBJECTS), help="comma-separated Table 4.3 objects")
    args = parser.parse_args()

    params = yaml.safe_load(args.params.read_text())
    params["grasp"] = {**params["grasp"], "workers": 1}
    methods = args.methods.split(",")
    objects = thesis_instances(args.objects.split(","), params["seed"], params["grasp"]["instances_per_object"])
    with tempfile.TemporaryDirectory() as logs:
        jobs = trial_jobs(objects, methods, args.trials, params["seed"], Path(logs))
        started = time.perf_counter()
        rows = run_jobs(jobs, GraspSettings.from_params(params), Backend.from_params(params), Path("data/models"))
        total = time.perf_counter() - started
    report: dict = {"trials": len(rows), "seconds": round(total, 1)}
    for method in methods:
        sel = [r for r in rows if r["method"] == method]
        wall = np.array([r["wall_s"] for r in sel])
        report[method] = {
            "trials": len(sel),
            "successes": int(sum(r["success"] for r in sel)),
            "wall_s_median": round(float(np.median(wall)), 3),
            "wall_s_p90": round(float(np.percentile(wall, 90)), 3),
            "wall_s_max": round(float(wall.max()), 3),
            "plan_ms_median": round(float(np.median([r["plan_ms"] for r in sel])), 1),
        }
    report["hardware"] = describe()
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
