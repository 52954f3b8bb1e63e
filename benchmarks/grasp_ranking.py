"""How the trials' success depends on the planners' ranking, standoff and observed-points test
(dsq/grasp/planner.py, dsq/grasp/selection.py): the top-down ranking against the weight-aware
one and its torque-only ablation, backing off from the table or not, and keeping the observed
points out of the hand or not, run on the stage's code path. An ablation to choose the defaults by, on
instances and placements other than the test ones (the trials' are the ``grasp.ranking``,
``grasp.standoff_mm`` and ``grasp.observed_points`` params).

    python -m benchmarks.grasp_ranking [--params params.yaml] [--methods gt,dsqnet_vis]
                                       [--rankings top_down,weight_aware,torque_only]
                                       [--standoffs 0,4.375] [--observed off,on]
                                       [--objects bottle,hammer,...] [--trials 3] [--seed N]
                                       [--mesh-folder DIR [--mesh-scale S]] [--models data/models]
                                       [--workers 2]

Runs ``--trials`` trials of every ``--objects`` object (Table 4.3 names; the stage's YCB-sized
instances drawn from ``--seed``, default the params' seed, so another seed gives other
instances and placements) and of every mesh in ``--mesh-folder`` (no true parts: no ``gt``),
for each method under each ranking, each standoff (mm) and each observed-points switch (default
the params' own). They reach the planners as the stage's do, through ``GraspSettings.ranking``,
``standoff_mm`` and ``observed_points``; the same placements meet every variant, so the variants are
compared pairwise by placement (McNemar's exact test against the first one). Prints per variant
(``ranking``, with ``@standoff`` and ``±observed`` where several are crossed) and method the success count,
the failure stages, the p-value, the median planning time, and the hardware; nothing is
written but a temporary log folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from dsq.grasp.planner import MAX_STANDOFF, RANKINGS
from dsq.hardware import describe
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
from dsq.trials.trial import FAILURE_STAGES
from dsq.trials.trial_objects import THESIS_OBJECTS, load_mesh_set, thesis_instances
from dsq.trials.trial_stats import paired_comparison
from dsq.workers import Backend


def ranked(settings: GraspSettings, ranking: str, standoff_mm: float | None = None,
           observed_points: bool | None = None) -> GraspSettings:
    """``settings`` with the trials' ``ranking`` (one of :data:`dsq.grasp.planner.RANKINGS`),
    ``standoff_mm`` and ``observed_points`` (None: the settings' own)."""
    if ranking not in RANKINGS:
        raise SystemExit(f"unknown ranking {ranking!r}; known: {', '.join(RANKINGS)}")
    settings = dataclasses.replace(settings, ranking=ranking)
    if standoff_mm is not None:
        if not 0.0 <= standoff_mm <= 1000 * 2 * MAX_STANDOFF:
            raise SystemExit(f"standoff {standoff_mm} mm outside [0, {2000 * MAX_STANDOFF:.2f}] mm")
        settings = dataclasses.replace(settings, standoff_mm=standoff_mm)
    if observed_points is not None:
        settings = dataclasses.replace(settings, observed_points=observed_points)
    return settings


def _switches(text: str) -> list[bool | None]:
    """``--observed``'s values: off/on each, or [None] (the params' own) for ''."""
    values = {"off": False, "on": True}
    out = [values.get(v) for v in text.split(",") if v]
    if any(v is None for v in out):
        raise SystemExit(f"--observed takes off and on, comma-separated; got {text!r}")
    return out or [None]


def summary(rows: list[dict], rankings: list[str], methods: list[str]) -> dict:
    """Per ranking and method: successes, failure stages, McNemar against the first ranking
    (paired by placement) and the median planning time."""
    out: dict = {}
    base = rankings[0]
    for ranking in rankings:
        out[ranking] = {}
        for m in methods:
            sel = [r for r in rows if r["ranking"] == ranking and r["method"] == m]
            if not sel:
                continue
            # Pair against the first ranking by placement: the ranking stands in for the method.
            paired = [{**r, "method": r["ranking"]} for r in rows if r["method"] == m and r["ranking"] in (ranking, base)]
            cmp = paired_comparison(paired, ranking, base)
            out[ranking][m] = {
                "successes": int(sum(r["success"] for r in sel)), "trials": len(sel),
                "failures": {s: sum(r["failure_stage"] == s for r in sel) for s in FAILURE_STAGES},
                f"vs_{base}": {"pairs": cmp.pairs, "only_this": cmp.only_method, "only_base": cmp.only_other,
                               "p": round(cmp.p, 4)},
                "plan_ms_median": round(float(np.median([r["plan_ms"] for r in sel])), 1),
                "by_object": {o: f"{sum(r['success'] for r in sel if r['object'] == o)}/"
                                 f"{sum(r['object'] == o for r in sel)}"
                              for o in dict.fromkeys(r["object"] for r in sel)},
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--methods", default="gt,dsqnet_vis", help="comma-separated (default gt,dsqnet_vis)")
    parser.add_argument("--rankings", default=",".join(RANKINGS), help=f"comma-separated, the first is the base "
                        f"of the comparisons (default {','.join(RANKINGS)})")
    parser.add_argument("--standoffs", default="", help="comma-separated standoffs (mm) crossed with the rankings "
                        "(default: the params' grasp.standoff_mm)")
    parser.add_argument("--observed", default="", help="off,on: the DSQ planner's observed-points test crossed with "
                        "the rest (default: the params' grasp.observed_points)")
    parser.add_argument("--objects", default=",".join(THESIS_OBJECTS), help="comma-separated Table 4.3 objects "
                        "('' for none)")
    parser.add_argument("--trials", type=int, default=3, help="trials per object, method and ranking (default 3)")
    parser.add_argument("--seed", type=int, default=None, help="instances' and placements' seed (default: params)")
    parser.add_argument("--mesh-folder", type=Path, default=None, help="a folder of meshes to add (no gt on them)")
    parser.add_argument("--mesh-scale", type=float, default=1.0, help="their scale to metres (default 1)")
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="seg.pt and fit.pt (dsqnet_vis)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    params = yaml.safe_load(args.params.read_text())
    seed = int(params["seed"] if args.seed is None else args.seed)
    params = {**params, "seed": seed, "grasp": {**params["grasp"], "workers": args.workers}}
    methods = args.methods.split(",")
    standoffs = [float(v) for v in args.standoffs.split(",") if v] or [None]
    switches = _switches(args.observed)
    variants = {(r + ("" if len(standoffs) == 1 else f"@{v:g}mm")
                 + ("" if len(switches) == 1 else ("+observed" if o else "-observed"))): (r, v, o)
                for r in args.rankings.split(",") for v in standoffs for o in switches}
    names = [n for n in args.objects.split(",") if n]
    objects = list(thesis_instances(names, seed, params["grasp"]["instances_per_object"])) if names else []
    if args.mesh_folder is not None:
        objects += load_mesh_set(args.mesh_folder, args.mesh_scale)
    base = GraspSettings.from_params(params)
    backend = Backend.from_params(params)
    rows: list[dict] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as logs:
        for k, (name, (ranking, standoff, observed)) in enumerate(variants.items()):
            settings = ranked(base, ranking, standoff, observed)
            folder = Path(logs) / str(k)
            folder.mkdir()
            jobs = [dataclasses.replace(j, trial_id=f"{name}|{j.trial_id}")
                    for j in trial_jobs(objects, methods, args.trials, seed, folder)]
            for row in run_jobs(jobs, settings, backend, args.models):
                rows.append({**row, "ranking": name})
    report = {"trials": len(rows), "seconds": round(time.perf_counter() - started, 1), "seed": seed,
              "objects": sorted({f"{o.set}/{o.name}" for o in objects}), "rankings": summary(rows, list(variants), methods),
              "hardware": describe()}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
