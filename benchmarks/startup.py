"""Start-up cost of the command line: ``python -m dsq recognise`` on one cloud, end to end, and
how fast it refuses bad input.

    python -m benchmarks.startup [--repeats 3] [--refusal-repeats 7] [--cloud CLOUD --viewpoint x,y,z]
                                 [--models dsq/weights] [--top 12]

1. *Recognise one cloud*, ``--repeats`` whole processes of ``python -m dsq recognise CLOUD
   --viewpoint … --models … --out …``: the wall time, the seconds its estimate took (timed
   inside the same process, around :func:`dsq.cli.estimate`), and the start-up, the rest
   (imports, reading and checking the cloud, loading the models, writing the output), in wall
   and in CPU seconds (the latter is what the wall time would be on a free core: the start-up
   runs on one thread). Target: start-up ≤ 2 s. The default cloud is a 6 × 4 × 10 cm box on a table as a camera sees it
   (about 6,000 points, a PLY file, the camera at the origin).
2. *Where the imports go*: one more run under ``python -X importtime``: the top-level imports
   by cumulative time (what the command's own code imported) and the packages by self time.
3. *Refusals before torch is imported* (a missing cloud, an output path in a folder that does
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
STARTUP_TARGET_S = 2.0

# The command as ``python -m dsq`` runs it, with the estimate's seconds written to stderr last.
_TIMED = """
import sys, time
import dsq.cli as cli
spent, cpu = [], []
estimate = cli.estimate
def timed(*args, **kwargs):
    began, began_cpu = time.perf_counter(), time.process_time()
    try:
        return estimate(*args, **kwargs)
    finally:
        spent.append(time.perf_counter() - began)
        cpu.append(time.process_time() - began_cpu)
cli.estimate = timed
status = cli.main(sys.argv[1:])
print(f"estimate_s={sum(spent)!r} {sum(cpu)!r}", file=sys.stderr)
sys.exit(status)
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
            "startup_target_met": bool(np.median(startups) <= STARTUP_TARGET_S)}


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
            "packages_self_s": {name: round(s / 1e6, 3) for name, s in packages.most_common(top)}}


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
    parser.add_argument("--repeats", type=int, default=3, help="runs of the whole recognise command (default 3)")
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
                     **_time_recognise(command, args.repeats), "imports": _imports(command, args.top)}
        small = Path(folder) / "small.npy"
        np.save(small, np.random.default_rng(0).normal(size=(500, 3)) * 0.03)
        cases = {
            "missing_cloud": ["recognise", str(Path(folder) / "missing.ply")],
            "bad_out_folder": ["recognise", str(small), "--out", str(Path(folder) / "nowhere" / "o.json")],
            "missing_models": ["recognise", str(small), "--models", str(Path(folder) / "no-models")],
        }
        refusals = {name: _time_refusal(case, args.refusal_repeats) for name, case in cases.items()}
    print(json.dumps({"repeats": args.repeats, "startup_target_s": STARTUP_TARGET_S, "recognise": recognise,
                      "refusal_repeats": args.refusal_repeats, "refusal_target_s": REFUSAL_TARGET_S,
                      **refusals, "hardware": hardware()}, indent=2))


if __name__ == "__main__":
    main()
