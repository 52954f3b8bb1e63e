"""Tabletop scenes: how many objects ``python -m dsq scene`` finds, and how long ``run_scene`` takes.

    python -m benchmarks.scene [--scenes 30] [--repeats 3] [--commands 5] [--models dsq/weights]

1. Segmentation: ``--scenes`` seeded frames (640 × 576, the render stage's Azure-Kinect-like
   camera and depth noise) of 3–6 primitives at household sizes (boxes, upright cylinders,
   spheres; ``dsq.scene.synthetic.household_objects``) on a table, seen from 0.7 m at
   35–55° elevation and any azimuth. An object counts as found when a mask of
   ``segment_depth`` overlaps its rendered pixels with IoU >= 0.5; objects the others hide
   (fewer than ``MIN_OBJECT_POINTS`` pixels in view) are counted apart.
2. Time: ``run_scene`` on one such frame with 5 objects, after loading the networks: the
   first run (torch's and the planner's one-off set-up included), then the median of
   ``--repeats`` more runs and its steps.
3. One command: ``python -m dsq scene depth.png --intrinsics camera.json --camera-pose
   pose.json --out scene.json`` on that frame (a 16-bit PNG in millimetres, ROS
   ``CameraInfo`` fields as JSON, the 4 × 4 pose), ``--commands`` whole processes: the wall
   time of each and the median, against the target (≤ 4 s), and the steps the last one
   printed. The processes get the environment the benchmark was started with (without the
   one-thread pinning below), as a user's shell would give them.

Prints JSON with the hardware. Threads are pinned to one (OpenMP, BLAS, hence torch) before
numpy loads: on a machine shared with other work, two torch threads made the recognition
10–20 times slower and its time vary by as much from run to run.
"""

from __future__ import annotations

import os

#: The thread variables this process pinned itself (not the user's), left out of the commands' environment.
PINNED = tuple(v for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS") if v not in os.environ)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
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


#: ``python -m dsq scene`` on a 5-object frame, median wall seconds.
COMMAND_TARGET_S = 4.0


def command_figures(models: Path, commands: int) -> dict:
    """Whole ``python -m dsq scene`` processes on the 5-object frame (module docstring, 3)."""
    from PIL import Image

    frame = _frame(1000, count=5)
    k = frame.intrinsics
    env = {name: value for name, value in os.environ.items() if name not in PINNED}
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        Image.fromarray(np.round(frame.depth * 1000.0).astype(np.uint16)).save(work / "depth.png")
        (work / "camera.json").write_text(json.dumps(
            {"width": k.width, "height": k.height, "K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]}))
        (work / "pose.json").write_text(json.dumps(np.asarray(frame.camera_pose).tolist()))
        command = [sys.executable, "-m", "dsq", "scene", str(work / "depth.png"), "--intrinsics",
                   str(work / "camera.json"), "--camera-pose", str(work / "pose.json"), "--models", str(models),
                   "--out", str(work / "scene.json")]
        walls, steps = [], ""
        for _ in range(commands):
            (work / "scene.json").unlink(missing_ok=True)
            began = time.perf_counter()
            run = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
            walls.append(time.perf_counter() - began)
            if run.returncode != 0:
                raise SystemExit(f"benchmarks.scene: python -m dsq scene failed: {run.stderr.strip()[-500:]}")
            steps = next((line for line in run.stderr.splitlines() if line.startswith("scene:")), "")
        objects = len(json.loads((work / "scene.json").read_text())["objects"])
    median = float(np.median(walls))
    return {
        "command": "python -m dsq scene depth.png --intrinsics camera.json --camera-pose pose.json "
                   f"--models {models} --out scene.json",
        "objects_found": objects,
        "wall_s": [round(w, 2) for w in walls],
        "wall_median_s": round(median, 2),
        "target_s": COMMAND_TARGET_S,
        "target_met": median <= COMMAND_TARGET_S,
        "steps": steps,
        "omp_num_threads": env.get("OMP_NUM_THREADS"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=30, help="rendered scenes for the segmentation (default 30)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of run_scene (default 3)")
    parser.add_argument("--commands", type=int, default=5, help="whole python -m dsq scene processes (default 5; 0: none)")
    parser.add_argument("--models", type=Path, default=ROOT / "dsq" / "weights", help="seg.pt and fit.pt")
    args = parser.parse_args()
    print(json.dumps({
        "segmentation": segmentation_figures(args.scenes),
        "timing": timing_figures(args.models, args.repeats),
        "command": command_figures(args.models, args.commands) if args.commands > 0 else None,
        "hardware": describe(),
    }, indent=2))


if __name__ == "__main__":
    main()
