"""How the trials' success depends on the grip force and the finger friction: an ablation of
the physics, run on the stage's code path (not a default of the stage).

    python -m benchmarks.grasp_physics [--params params.yaml] [--methods dsqnet_vis,gt] [--trials 3]
                                       [--objects snack_box,cube,...] [--workers 2]

Runs ``--trials`` trials of every Table 4.3 object (the stage's YCB-sized instances and
placements) for each method under four physics settings: the sourced defaults (70 N, μ 0.5;
:mod:`dsq.sim.physics`), the URDF's 20 N grip, finger pads of μ 0.8 (rubber), and both. The
same placements meet every setting, so the settings are compared pairwise (McNemar's exact
test against the defaults). Prints per setting and method the success count, the failure
stages and the p-value, and the hardware; nothing is written but a temporary log folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import yaml

from dsq.hardware import describe
from dsq.sim.physics import GRIP_FORCE, SLIDING_FRICTION, TrialPhysics
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
from dsq.trials.trial import FAILURE_STAGES
from dsq.trials.trial_objects import THESIS_OBJECTS, thesis_instances
from dsq.trials.trial_stats import paired_comparison
from dsq.workers import Backend

SETTINGS = {
    f"{GRIP_FORCE:g} N, mu {SLIDING_FRICTION:g} (default)": TrialPhysics(),
    f"20 N, mu {SLIDING_FRICTION:g}": TrialPhysics(grip_force=20.0),
    f"{GRIP_FORCE:g} N, mu 0.8": TrialPhysics(finger_friction=0.8),
    "20 N, mu 0.8": TrialPhysics(grip_force=20.0, finger_friction=0.8),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--methods", default="dsqnet_vis,gt", help="comma-separated (default dsqnet_vis,gt)")
    parser.add_argument("--trials", type=int, default=3, help="trials per object, method and setting (default 3)")
    parser.add_argument("--objects", default=",".join(THESIS_OBJECTS), help="comma-separated Table 4.3 objects")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    params = yaml.safe_load(args.params.read_text())
    params["grasp"] = {**params["grasp"], "workers": args.workers}
    methods = args.methods.split(",")
    objects = thesis_instances(args.objects.split(","), params["seed"], params["grasp"]["instances_per_object"])
    rows: list[dict] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as logs:
        jobs = []
        for name, physics in SETTINGS.items():
            folder = Path(logs) / str(len(jobs))
            folder.mkdir()
            jobs += [dataclasses.replace(j, physics=physics, trial_id=f"{name}|{j.trial_id}")
                     for j in trial_jobs(objects, methods, args.trials, params["seed"], folder)]
        for row in run_jobs(jobs, GraspSettings.from_params(params), Backend.from_params(params), Path("data/models")):
            setting, _ = row["trial_id"].split("|", 1)
            rows.append({**row, "setting": setting})
    report: dict = {"trials": len(rows), "seconds": round(time.perf_counter() - started, 1), "settings": {}}
    default = next(iter(SETTINGS))
    for setting in SETTINGS:
        report["settings"][setting] = {}
        for m in methods:
            sel = [r for r in rows if r["setting"] == setting and r["method"] == m]
            # Pair against the default setting by placement: rename the setting into the method.
            paired = [{**r, "method": r["setting"]} for r in rows if r["method"] == m and r["setting"] in (setting, default)]
            cmp = paired_comparison(paired, setting, default)
            report["settings"][setting][m] = {
                "successes": int(sum(r["success"] for r in sel)), "trials": len(sel),
                "failures": {s: sum(r["failure_stage"] == s for r in sel) for s in FAILURE_STAGES},
                "vs_default": {"only_this": cmp.only_method, "only_default": cmp.only_other, "p": round(cmp.p, 4)},
            }
    report["hardware"] = describe()
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
