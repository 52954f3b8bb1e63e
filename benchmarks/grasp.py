"""Grasp-planning speed: milliseconds per object for ``dsq.grasp.plan_grasps``, on one core.

    python -m benchmarks.grasp [--objects 5] [--samples 300] [--max-checked 200]

Generates ``--objects`` instances of each of the twelve classes (the synth stage's
generator, ground-truth DSQs: 1–3 parts), stands each on a table plane under its lowest mesh
vertex, and times ``plan_grasps`` after a warm-up (hand meshes loaded, caches filled). Prints
the median, 90th percentile and maximum per class and overall, the mean number of grasps,
and the hardware. Threads are pinned to one (BLAS and OpenMP) before numpy loads.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from dsq.grasp.hand import load_panda_hand  # noqa: E402
from dsq.grasp.planner import PlannerSettings  # noqa: E402
from dsq.grasp.selection import plan_grasps  # noqa: E402
from dsq.hardware import describe  # noqa: E402
from dsq.objects.synthesis import CLASSES, generate_object  # noqa: E402
from dsq.shape.surface import dsq_mesh  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=5, help="instances per class (default 5)")
    parser.add_argument("--samples", type=int, default=PlannerSettings.samples)
    parser.add_argument("--max-checked", type=int, default=PlannerSettings.max_checked)
    args = parser.parse_args()
    settings = PlannerSettings(samples=args.samples, max_checked=args.max_checked)

    scenes = []
    for cls in CLASSES:
        for index in range(args.objects):
            obj, _ = generate_object(cls, index, seed=0, circle_segments=32, max_regenerations=10)
            lowest = min(float(dsq_mesh(d, 8).vertices[:, 2].min()) for d in obj.parts)
            scenes.append((cls, obj.parts, np.array([0.0, 0.0, lowest])))
    load_panda_hand()
    up = np.array([0.0, 0.0, 1.0])
    for _, parts, table in scenes[:3]:
        plan_grasps(parts, table, up, np.random.default_rng(0), settings)

    per_class: dict[str, list[float]] = {}
    found: list[int] = []
    for i, (cls, parts, table) in enumerate(scenes):
        rng = np.random.default_rng(i)
        began = time.perf_counter()
        grasps = plan_grasps(parts, table, up, rng, settings)
        per_class.setdefault(cls, []).append((time.perf_counter() - began) * 1000)
        found.append(len(grasps))
    every = [t for times in per_class.values() for t in times]
    print(json.dumps({
        "objects": len(scenes),
        "median_ms": round(float(np.median(every)), 1),
        "p90_ms": round(float(np.percentile(every, 90)), 1),
        "max_ms": round(float(np.max(every)), 1),
        "per_class_median_ms": {c: round(float(np.median(t)), 1) for c, t in per_class.items()},
        "mean_grasps": round(float(np.mean(found)), 1),
        "objects_without_grasps": int(np.sum(np.array(found) == 0)),
        "samples": args.samples,
        "max_checked": args.max_checked,
        "threads": 1,
        "hardware": describe(),
    }, indent=2))


if __name__ == "__main__":
    main()
