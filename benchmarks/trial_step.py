"""How far the trials' outcomes hang on MuJoCo's step: stage ``grasp``'s trials rerun at several
physics steps (docs/simulation.md, "The step").

    python -m benchmarks.trial_step [--params params.yaml] [--sets thesis] [--methods gt,hull]
                                    [--objects cube,mug,...] [--steps 2,1,0.5] [--workers 2]

Runs every trial of the chosen sets, methods and objects (default all: the stage's objects,
placements and seeds, and its code path, :func:`dsq.trials.grasp_stage.run_jobs`) once per step
in milliseconds, without the Bullet replay. The step changes everything after the drop: where the object settles, so
the cloud, the estimate and the grasp, then the grasp's physics. Prints per set, method and
step the successes and how many trials end as at the finest step (success, and the same
failure stage), the seconds, and the hardware, as JSON; nothing is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from dsq.hardware import describe
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs, trial_objects
from dsq.workers import Backend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--sets", default="thesis", help="comma-separated (default thesis)")
    parser.add_argument("--methods", default="gt,hull", help="comma-separated (default gt,hull)")
    parser.add_argument("--objects", default=None, help="comma-separated object names (default all)")
    parser.add_argument("--steps", default="2,1,0.5", help="comma-separated steps in ms, in any order; the finest is the reference")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    try:
        steps = [float(s) / 1000.0 for s in args.steps.split(",")]
    except ValueError:
        raise SystemExit(f"--steps: {args.steps!r} is not a comma-separated list of milliseconds") from None
    if not all(0.0 < s <= 0.01 for s in steps):
        raise SystemExit(f"--steps: every step must lie in (0, 10] ms, got {args.steps}")
    params = yaml.safe_load(args.params.read_text())
    settings = GraspSettings.from_params(params)
    sets, methods = set(args.sets.split(",")), args.methods.split(",")
    names = None if args.objects is None else set(args.objects.split(","))
    objects = [o for o in trial_objects(settings) if o.set in sets and (names is None or o.name in names)]
    if not objects:
        raise SystemExit(f"no trial objects in sets {args.sets!r} named {args.objects!r}")
    outcomes: dict[float, dict[str, Any]] = {}
    seconds: dict[float, float] = {}
    with tempfile.TemporaryDirectory() as logs:
        for step in steps:
            jobs = [dataclasses.replace(job, replay=False, timestep=step)
                    for job in trial_jobs(objects, methods, settings.trials_per_object, settings.seed, Path(logs))]
            began = time.perf_counter()
            rows = run_jobs(jobs, dataclasses.replace(settings, workers=args.workers), Backend(), Path("data/models"))
            seconds[step] = time.perf_counter() - began
            outcomes[step] = {r["trial_id"]: r for r in rows}
    finest = min(steps)
    summary = []
    for set_name in sorted(sets):
        for method in methods:
            ids = [t for t, r in outcomes[finest].items() if r["set"] == set_name and r["method"] == method]
            for step in steps:
                mine, ref = outcomes[step], outcomes[finest]
                summary.append({
                    "set": set_name, "method": method, "step_ms": step * 1000.0, "trials": len(ids),
                    "successes": sum(bool(mine[t]["success"]) for t in ids),
                    "success_as_finest": sum(mine[t]["success"] == ref[t]["success"] for t in ids),
                    "outcome_as_finest": sum((mine[t]["success"], mine[t]["failure_stage"])
                                             == (ref[t]["success"], ref[t]["failure_stage"]) for t in ids),
                })
                print(json.dumps(summary[-1]), flush=True)
    print(json.dumps({"finest_ms": finest * 1000.0, "summary": summary,
                      "seconds": {f"{s * 1000:g} ms": round(t, 1) for s, t in seconds.items()},
                      "hardware": describe()}, indent=2))


if __name__ == "__main__":
    main()
