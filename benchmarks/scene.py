"""Tabletop scenes: how many objects ``python -m dsq scene`` finds, and how long ``run_scene`` takes.

    python -m benchmarks.scene [--scenes 30] [--repeats 3] [--models dsq/weights]

1. Segmentation: ``--scenes`` seeded frames (640 × 576, the render stage's Azure-Kinect-like
   camera and depth noise) of 3–6 primitives at household sizes (boxes, upright cylinders,
   spheres; ``dsq.scene.synthetic.household_objects``) on a table, seen from 0.7 m at
   35–55° elevation and any azimuth. An object counts as found when a mask of
   ``segment_depth`` overlaps its rendered pixels with IoU >= 0.5; objects the others hide
   (fewer than ``MIN_OBJECT_POINTS`` pixels in view) are counted apart.
2. Time: ``run_scene`` on one such frame with 5 objects, after loading the networks: the
   first run (torch's and the planner's one-off set-up included), then the median of
   ``--repeats`` more runs and its steps.

Prints JSON with the hardware. Threads are pinned to one (OpenMP, BLAS, hence torch) before
numpy loads: on a machine shared with other work, two torch threads made the recognition
10–20 times slower and its time vary by as much from run to run.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from dsq.hardware import describe  # noqa: E402
from dsq.scene.segmentation import MIN_OBJECT_POINTS, SceneError, segment_depth  # noqa: E402
from dsq.scene.synthetic import KINECT_NFOV, household_objects, mask_ious, orbit_pose, render_tabletop  # noqa: E402
from dsq.seeding import rng_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _frame(index: int, count: int | None = None):
    """Scene ``index``: its rendered frame (3–6 objects unless ``count``)."""
    rng = rng_for(0, "benchmark-scene", index)
    count = int(rng.integers(3, 7)) if count is None else count
    objects = household_objects(count, rng)
    pose = orbit_pose(0.7, math.radians(rng.uniform(35.0, 55.0)), rng.uniform(0.0, 2 * math.pi))
    return render_tabletop(objects, pose, KINECT_NFOV, rng)


def segmentation_figures(scenes: int) -> dict:
    """Objects found by ``segment_depth`` in ``scenes`` rendered frames (module docstring, 1)."""
    objects = visible = found = refused = spurious = 0
    seconds = []
    for index in range(scenes):  # one frame at a time; each is vectorised
        frame = _frame(index)
        sizes = np.bincount(frame.labels[frame.labels >= 1] - 1, minlength=frame.objects)
        seen = sizes >= MIN_OBJECT_POINTS
        objects += frame.objects
        visible += int(seen.sum())
        began = time.perf_counter()
        try:
            segmentation = segment_depth(frame.depth, frame.intrinsics)
        except SceneError:
            refused += 1
            continue
        seconds.append(time.perf_counter() - began)
        masks = np.stack([segmentation.mask(k) for k in range(len(segmentation.objects))])
        ious = mask_ious(masks, frame.labels, frame.objects)
        found += int(np.count_nonzero(ious[seen] >= 0.5))
        spurious += max(0, len(masks) - int(np.count_nonzero(ious >= 0.5)))
    return {
        "scenes": scenes,
        "objects": objects,
        "visible_objects": visible,
        "found_iou_0.5": found,
        "found_fraction": round(found / max(visible, 1), 3),
        "extra_masks": spurious,
        "scenes_refused": refused,
        "segment_median_s": round(float(np.median(seconds)), 3) if seconds else None,
    }


def timing_figures(models: Path, repeats: int) -> dict:
    """Wall time of ``run_scene`` on a 5-object frame after loading (module docstring, 2)."""
    from dsq.estimate.recognition import Recogniser
    from dsq.scene.pipeline import run_scene

    frame = _frame(1000, count=5)
    began = time.perf_counter()
    recogniser = Recogniser.load(models, "auto")
    load = time.perf_counter() - began
    began = time.perf_counter()
    run_scene(frame.depth, frame.intrinsics, recogniser, frame.camera_pose)  # warm-up: torch, hand meshes, caches
    first = time.perf_counter() - began
    runs = []
    for _ in range(repeats):
        began = time.perf_counter()
        result = run_scene(frame.depth, frame.intrinsics, recogniser, frame.camera_pose)
        runs.append((time.perf_counter() - began, result))
    wall, result = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    return {
        "frame": f"{frame.intrinsics.width} x {frame.intrinsics.height}",
        "objects_rendered": frame.objects,
        "objects_found": len(result.objects),
        "grasps": len(result.ranking),
        "load_s": round(load, 2),
        "first_run_s": round(first, 2),
        "run_scene_median_s": round(wall, 2),
        "run_scene_all_s": [round(r[0], 2) for r in runs],
        "steps_s": {k: round(v, 2) for k, v in result.timings.items()},
        "device": str(recogniser.device),
        "threads": int(os.environ["OMP_NUM_THREADS"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=30, help="rendered scenes for the segmentation (default 30)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of run_scene (default 3)")
    parser.add_argument("--models", type=Path, default=ROOT / "dsq" / "weights", help="seg.pt and fit.pt")
    args = parser.parse_args()
    print(json.dumps({
        "segmentation": segmentation_figures(args.scenes),
        "timing": timing_figures(args.models, args.repeats),
        "hardware": describe(),
    }, indent=2))


if __name__ == "__main__":
    main()
