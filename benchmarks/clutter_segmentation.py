"""How many objects ``segment_depth`` parts in the clear-the-table benchmark's frames.

    python -m benchmarks.clutter_segmentation [--seeds 7,8] [--scenes 10] [--layout packed|pile|both]
                                              [--thresholds 0.2,0.25,0.3,0.35,0.4] [--params params.yaml]

For every seed, the first frame of the clear-table benchmark's ``--scenes`` scenes per layout
(:func:`dsq.clutter.runner.scene_draws` on the params file's ``clear_table`` section with that
seed: the same objects, layouts and camera as stage ``clear_table``, whose own seed is the
params' ``seed``; choose others to tune on), segmented with depth jumps only and with the
concave creases at each of ``--thresholds`` (:data:`dsq.scene.creases.CREASE_CONCAVITY` the
default). The truth is the renderer's owner of each pixel. An object counts when at least
``MIN_OBJECT_POINTS`` of its pixels are in view, and as found when a mask overlaps them with
IoU ≥ .5. Prints per layout the objects found, the masks in all, the objects found per class
that were not, and the median seconds of ``segment_depth``, then the same as JSON with the
hardware.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from dsq.hardware import describe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def first_frames(params: dict, seed: int, scenes: int, layouts: list[str]) -> list[dict[str, Any]]:
    """The first frame of each scene: ``layout``, ``index``, ``depth`` (H, W) m, ``intrinsics``,
    ``owner`` (H, W) int64 (−1: no object), ``names`` per object, ``visible`` the objects with
    at least ``MIN_OBJECT_POINTS`` pixels."""
    from dsq.clutter.runner import BenchmarkSettings, laid_out_scene, scene_jobs
    from dsq.clutter.scene import render_depth
    from dsq.scene.segmentation import MIN_OBJECT_POINTS
    from dsq.seeding import rng_for

    params = {**params, "seed": seed, "clear_table": {**params["clear_table"], "scenes": scenes, "layouts": layouts}}
    frames = []
    for job in scene_jobs(BenchmarkSettings.from_params(params)):
        scene, rounds = laid_out_scene(job)
        objects = scene.objects
        area = rounds.layout.area_box(scene.config.table_top)
        # The same image and noise as the benchmark's round 0 (dsq.clutter.rounds).
        view = render_depth(scene, rounds.render, rng_for(job.seed, "clutter-view", 0), area)
        counts = np.bincount(view.owner[view.owner >= 0], minlength=len(objects))
        frames.append({"layout": job.layout, "index": job.index, "depth": view.depth, "intrinsics": view.intrinsics,
                       "owner": view.owner, "names": [o.label for o in objects],
                       "visible": [i for i in range(len(objects)) if counts[i] >= MIN_OBJECT_POINTS]})
    return frames


def score(frame: dict[str, Any], masks: np.ndarray) -> tuple[int, list[str]]:
    """Objects of ``frame`` found by ``masks`` (m, H, W) bool, and the names of those missed."""
    from dsq.scene.synthetic import mask_ious

    # mask_ious takes the truth as label k + 1 of object k, 0 or less for none.
    ious = mask_ious(masks, frame["owner"] + 1, len(frame["names"]))
    missed = [frame["names"][i] for i in frame["visible"] if ious[i] < 0.5]
    return len(frame["visible"]) - len(missed), missed


def measure(frames: list[dict[str, Any]], creases: bool, threshold: float | None) -> dict[str, Any]:
    """Per layout: objects, found, masks, the missed per name, median seconds."""
    from dsq.scene.creases import CREASE_CONCAVITY
    from dsq.scene.segmentation import SceneError, segment_depth

    out: dict[str, Any] = {}
    for layout in dict.fromkeys(f["layout"] for f in frames):
        objects = found = masks = 0
        missed: collections.Counter = collections.Counter()
        seconds = []
        for frame in (f for f in frames if f["layout"] == layout):
            objects += len(frame["visible"])
            began = time.perf_counter()
            try:
                seg = segment_depth(frame["depth"], frame["intrinsics"], 0, creases,
                                    CREASE_CONCAVITY if threshold is None else threshold)
                stack = np.stack([seg.mask(k) for k in range(len(seg.objects))])
            except SceneError:
                stack = np.zeros((0, *frame["depth"].shape), dtype=bool)
            seconds.append(time.perf_counter() - began)
            n, names = score(frame, stack)
            found, masks = found + n, masks + len(stack)
            missed.update(names)
        out[layout] = {"objects": objects, "found_iou_0.5": found, "masks": masks,
                       "missed": dict(missed.most_common()), "segment_median_s": round(float(np.median(seconds)), 3)}
    return out


def main() -> None:
    import yaml

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="7,8", help="benchmark seeds, comma-separated (default 7,8; the stage's is "
                                                       "params.yaml's seed)")
    parser.add_argument("--scenes", type=int, default=10, help="scenes per layout and seed (default 10)")
    parser.add_argument("--layout", choices=("packed", "pile", "both"), default="both")
    parser.add_argument("--thresholds", default="",
                        help="crease thresholds, comma-separated (default: dsq.scene.creases.CREASE_CONCAVITY)")
    parser.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    args = parser.parse_args()
    params = yaml.safe_load(args.params.read_text())
    layouts = ["packed", "pile"] if args.layout == "both" else [args.layout]
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    thresholds = [float(t) for t in args.thresholds.split(",") if t.strip()] or [None]
    began = time.perf_counter()
    frames = [f for seed in seeds for f in first_frames(params, seed, args.scenes, layouts)]
    runs = [{"creases": False, **measure(frames, False, None)}]
    runs += [{"creases": True, "threshold": t, **measure(frames, True, t)} for t in thresholds]
    for run in runs:
        label = "depth jumps only" if not run["creases"] else f"creases {run.get('threshold') or 'default'}"
        parts = [f"{layout} {run[layout]['found_iou_0.5']}/{run[layout]['objects']} found, "
                 f"{run[layout]['masks']} masks, {run[layout]['segment_median_s']:.3f} s"
                 for layout in layouts]
        print(f"{label:18} " + " | ".join(parts))
        for layout in layouts:
            if run[layout]["missed"]:
                print(f"{'':18}   {layout} missed: " + ", ".join(f"{k} {v}" for k, v in run[layout]["missed"].items()))
    print(json.dumps({"seeds": seeds, "scenes": args.scenes, "runs": runs, "wall_s": round(time.perf_counter() - began, 1),
                      "hardware": describe()}, indent=2))


if __name__ == "__main__":
    main()
