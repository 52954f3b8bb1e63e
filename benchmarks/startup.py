"""Start-up cost of the command line: ``python -m dsq recognise`` on one cloud, end to end, and
how fast it refuses bad input.

    python -m benchmarks.startup [--repeats 5] [--refusal-repeats 7] [--cloud CLOUD --viewpoint x,y,z]
                                 [--models dsq/weights] [--top 12]

1. *Recognise one cloud*, ``--repeats`` whole processes of ``python -m dsq recognise CLOUD
   --viewpoint … --models … --out …``: the wall time, the seconds its estimate took (timed
   inside the same process, around :func:`dsq.cli.estimate`), and the start-up, the rest
   (imports, reading and checking the cloud, loading the models, writing the output, the
   interpreter's exit), in wall and in CPU seconds (the latter is what the wall time would be on
   a free core: the start-up runs on one thread). Target: the whole command ≤ 2 s wall
   (median). The default cloud is a 6 × 4 × 10 cm box on a table as a camera sees it (about
   6,000 points, a binary PLY file, the camera at the origin).
2. *The floor*: ``--repeats`` processes that only ``import torch`` (which the networks need)
   and end as the command does (:func:`dsq.cli.exit_with`): their wall time, and the import's
   own seconds inside them (the rest is starting and ending the interpreter).
3. *Where the imports go*: one more recognise run under ``python -X importtime``: the top-level
   imports by cumulative time (what the command's own code imported), the packages by self
   time, and which of the libraries the command has no use for (:data:`UNNEEDED`: open3d,
   trimesh, pyarrow, …) were loaded (``tests/test_startup_imports.py`` keeps that list empty).
4. *Refusals before torch is imported* (a missing cloud, an output path in a folder that does
   not exist, missing model files), ``--refusal-repeats`` each. Target: under 0.5 s.

Prints medians and maxima with the hardware, as JSON. The CPU may be shared: repeat, and
compare runs made at the same time.
"""

from __future__ import annotations

import argparse
import collections
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.data_pipeline import hardware

REFUSAL_TARGET_S = 0.5
#: The whole ``python -m dsq recognise`` on one cloud, median wall seconds.
WALL_TARGET_S = 2.0
#: Its start-up (the wall time less the estimate), median wall seconds.
STARTUP_TARGET_S = 2.0
#: Libraries the recognise command has no use for (each costs 0.1–0.9 s to import).
UNNEEDED = ("open3d", "trimesh", "pyarrow", "mujoco", "manifold3d", "matplotlib", "dash", "plotly")

# Ends as the command does (dsq.cli.exit_with), so the floor and the command pay the same exit.
_TORCH = ("import gc, time\nbegan = time.perf_counter()\nimport torch\nprint(time.perf_counter() - began)\n"
          "gc.freeze()")

# The command as ``python -m dsq`` runs it (dsq.cli.run: the collector paused for the imports),
# with the estimate's seconds written to stderr last.
_TIMED = """
import sys, time
import dsq.cli as cli
spent, cpu = [], []
estimate, exit_with = cli.estimate, cli.exit_with
def timed(*args, **kwargs):
    began, began_cpu = time.perf_counter(), time.process_time()
    try:
        return estimate(*args, **kwargs)
    finally:
        spent.append(time.perf_counter() - began)
        cpu.append(time.process_time() - began_cpu)
def timed_exit(status):
    print(f"estimate_s={sum(spent)!r} {sum(cpu)!r}", file=sys.stderr)
    exit_with(status)
cli.estimate, cli.exit_with = timed, timed_exit
cli.run(sys.argv[1:])
"""


def _box_cloud(path: Path) -> str:
    """Write the default cloud to ``path`` (PLY); returns its ``--viewpoint`` (the origin)."""
    import trimesh

    from dsq.cloud.io import write_cloud_ply

    eye = np.array([0.35, 0.1, 0.45])
    box = trimesh.creation.box((0.06, 0.04, 0.10))
    box.apply_translation((0.0, 0.0, 0.05))
    points, faces = trimesh.sample.sample_surface_even(box, 12000, seed=0)
    facing = np.einsum("ij,ij->i", box.face_normals[faces], eye - points) > 0.0
    write_cloud_ply(path, points[facing] - eye)
    return "0,0,0"


def _recognise(cloud: Path, viewpoint: str, models: Path, out: Path) -> list[str]:
    return ["recognise", str(cloud), f"--viewpoint={viewpoint}", "--models", str(models), "--out", str(out)]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _time_recognise(args: list[str], repeats: int) -> dict[str, object]:
    """Wall and CPU seconds of whole runs, of their estimates, and of the rest (the start-up)."""
    rows = []
    for _ in range(repeats):
        began, began_cpu = time.perf_counter(), _children_cpu()
        run = subprocess.run([sys.executable, "-c", _TIMED, *args], capture_output=True, text=True)
        wall, cpu = time.perf_counter() - began, _children_cpu() - began_cpu
        if run.returncode != 0:
            raise SystemExit(f"recognise failed ({run.returncode}): {run.stderr.strip()[-2000:]}")
        estimate, estimate_cpu = map(float, run.stderr.strip().splitlines()[-1].split("=", 1)[1].split())
        rows.append((wall, estimate, wall - estimate, cpu - estimate_cpu))
    walls, estimates, startups, startup_cpus = (np.array(column) for column in zip(*rows))
    return {"wall_s": walls.round(2).tolist(), "estimate_s": estimates.round(2).tolist(),
            "startup_s": startups.round(2).tolist(), "startup_cpu_s": startup_cpus.round(2).tolist(),
            "wall_median_s": round(float(np.median(walls)), 2), "startup_median_s": round(float(np.median(startups)), 2),
            # A shared CPU stretches the wall time; the CPU time is what a free core would take.
            "startup_cpu_median_s": round(float(np.median(startup_cpus)), 2),
            "wall_target_met": bool(np.median(walls) <= WALL_TARGET_S),
            "startup_target_met": bool(np.median(startups) <= STARTUP_TARGET_S)}


def _time_torch(repeats: int) -> dict[str, object]:
    """Wall seconds of processes that only import torch, and of the import inside them."""
    walls, imports = [], []
    for _ in range(repeats):
        began = time.perf_counter()
        run = subprocess.run([sys.executable, "-c", _TORCH], capture_output=True, text=True, check=True)
        walls.append(time.perf_counter() - began)
        imports.append(float(run.stdout.strip()))
    return {"wall_s": np.round(walls, 2).tolist(), "import_s": np.round(imports, 2).tolist(),
            "wall_median_s": round(float(np.median(walls)), 2), "import_median_s": round(float(np.median(imports)), 2)}


def _imports(args: list[str], top: int) -> dict[str, object]:
    """One run under ``-X importtime``: total, top-level imports and packages, seconds."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "dsq", *args], capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"recognise failed ({run.returncode}): {run.stderr.strip()[-2000:]}")
    rows = []
    for line in run.stderr.splitlines():
        if line.startswith("import time:") and "self [us]" not in line:
            own, cumulative, name = line.split(":", 1)[1].split("|")
            rows.append((int(own), int(cumulative), name))
    packages: collections.Counter[str] = collections.Counter()
    for own, _, name in rows:
        packages[name.strip().split(".")[0]] += own
    top_level = sorted(((c, n.strip()) for _, c, n in rows if not n.startswith("  ")), reverse=True)[:top]
    return {"total_s": round(sum(own for own, _, _ in rows) / 1e6, 2),
            "top_level_cumulative_s": {name: round(c / 1e6, 3) for c, name in top_level},
            "packages_self_s": {name: round(s / 1e6, 3) for name, s in packages.most_common(top)},
            "unneeded_loaded": sorted(set(UNNEEDED) & set(packages))}


def _time_refusal(args: list[str], repeats: int) -> dict[str, object]:
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "dsq", *args], capture_output=True, text=True)
        times.append(time.perf_counter() - began)
        if run.returncode != 2:
            raise SystemExit(f"expected exit status 2 from {args}, got {run.returncode}: {run.stderr.strip()}")
    return {"median_s": round(float(np.median(times)), 3), "max_s": round(max(times), 3),
            "target_met": bool(np.median(times) < REFUSAL_TARGET_S)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5,
                        help="runs of the whole recognise command, and of importing torch (default 5)")
    parser.add_argument("--refusal-repeats", type=int, default=7, help="runs of each refusal (default 7)")
    parser.add_argument("--cloud", type=Path, default=None, help="the cloud to recognise (default: a box view)")
    parser.add_argument("--viewpoint", default=None, help="its --viewpoint (needed with --cloud)")
    parser.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[1] / "dsq" / "weights")
    parser.add_argument("--top", type=int, default=12, help="import entries to list (default 12)")
    args = parser.parse_args()
    if (args.cloud is None) != (args.viewpoint is None):
        parser.error("give --cloud and --viewpoint together")
    with tempfile.TemporaryDirectory() as folder:
        cloud, viewpoint = args.cloud, args.viewpoint
        if cloud is None:
            cloud = Path(folder) / "box.ply"
            viewpoint = _box_cloud(cloud)
        command = _recognise(cloud, viewpoint, args.models, Path(folder) / "shapes.json")
        recognise = {"command": "python -m dsq " + " ".join(command[:-2]) + " --out shapes.json",
                     **_time_recognise(command, args.repeats), "import_torch": _time_torch(args.repeats),
                     "imports": _imports(command, args.top)}
        small = Path(folder) / "small.npy"
        np.save(small, np.random.default_rng(0).normal(size=(500, 3)) * 0.03)
        cases = {
            "missing_cloud": ["recognise", str(Path(folder) / "missing.ply")],
            "bad_out_folder": ["recognise", str(small), "--out", str(Path(folder) / "nowhere" / "o.json")],
            "missing_models": ["recognise", str(small), "--models", str(Path(folder) / "no-models")],
        }
        refusals = {name: _time_refusal(case, args.refusal_repeats) for name, case in cases.items()}
    print(json.dumps({"repeats": args.repeats, "wall_target_s": WALL_TARGET_S, "startup_target_s": STARTUP_TARGET_S,
                      "recognise": recognise,
                      "refusal_repeats": args.refusal_repeats, "refusal_target_s": REFUSAL_TARGET_S,
                      **refusals, "hardware": hardware()}, indent=2))


if __name__ == "__main__":
    main()
