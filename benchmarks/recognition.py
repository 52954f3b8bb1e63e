"""Recognition speed: median milliseconds per object for segmentation + fitting, without and
with the visibility-consistent refinement.

    python benchmarks/recognition.py [--models data/models] [--objects 60]

Runs ``Recogniser.recognise`` (the code path of ``python -m dsq recognise``) on one rendered
view of each test-split object in ``data/views`` (raw partial clouds, every class), after a
warm-up, first without a viewpoint, then with the view's camera centre (so with the
refinement), and prints the medians, 90th percentiles and the hardware. Targets on 2 CPU
threads: 50 ms without the refinement, 150 ms with it. Thesis: 36 ms per object on a GPU.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from benchmarks.data_pipeline import hardware


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--objects-dir", type=Path, default=Path("data/objects"))
    parser.add_argument("--views", type=Path, default=Path("data/views"))
    parser.add_argument("--objects", type=int, default=60, help="how many test objects (default 60)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    from dsq.estimate.recognition import Recogniser
    from dsq.render.store import read_views
    from dsq.train.runtime import configure_threads

    cores = configure_threads()
    recogniser = Recogniser.load(args.models, args.device)
    objects = pq.read_table(args.objects_dir / "objects.parquet", columns=["object_id", "split"]).to_pylist()
    test_ids = [o["object_id"] for o in objects if o["split"] == "test"]
    rng = np.random.default_rng(0)
    chosen = rng.permutation(test_ids)[: args.objects]
    clouds = []
    for object_id in chosen:
        views = read_views(args.views / f"{object_id}.parquet")
        view = views[int(rng.integers(len(views)))]
        clouds.append((view.points.astype(np.float64), view.camera_centre.copy()))
    for cloud, camera in clouds[:3]:
        recogniser.recognise(cloud, camera)  # warm-up
    times, refined, parts = [], [], []
    for cloud, camera in clouds:
        began = time.perf_counter()
        parts.append(len(recogniser.recognise(cloud)))
        times.append((time.perf_counter() - began) * 1000)
        began = time.perf_counter()
        recogniser.recognise(cloud, camera)
        refined.append((time.perf_counter() - began) * 1000)
    print(json.dumps({
        "objects": len(clouds),
        "median_ms": round(float(np.median(times)), 1),
        "p90_ms": round(float(np.percentile(times, 90)), 1),
        "with_refinement_median_ms": round(float(np.median(refined)), 1),
        "with_refinement_p90_ms": round(float(np.percentile(refined, 90)), 1),
        "mean_points": round(float(np.mean([len(c) for c, _ in clouds]))),
        "mean_parts": round(float(np.mean(parts)), 2),
        "device": args.device,
        "threads": cores,
        "hardware": hardware(),
    }, indent=2))


if __name__ == "__main__":
    main()
