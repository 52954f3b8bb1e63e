"""Hostile inputs: how long each refusal takes and how much memory its process peaks at.

    python -m benchmarks.safety

Builds each hostile input of the safety rules (README "Safety") in a temporary folder, runs
the command a user would run on it as a whole process, and prints its exit status, wall
time and peak resident memory (``wait4``'s ``ru_maxrss`` of that process alone) with the
hardware. Target: exit status 2 with one line, within 5 s and under 1 GB, for every case.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks.data_pipeline import hardware

TARGET_S = 5.0
TARGET_BYTES = 1 << 30
ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], cwd: Path) -> dict[str, object]:
    began = time.perf_counter()
    child = subprocess.Popen(args, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    stderr = child.stderr.read()
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - began
    code = os.waitstatus_to_exitcode(status)
    peak = usage.ru_maxrss * 1024  # KiB on Linux
    one_line = stderr.startswith("error: ") and stderr.count("\n") == 1
    return {"exit": code, "one_line": one_line, "seconds": round(seconds, 2), "peak_mib": round(peak / 2**20),
            "met": code == 2 and one_line and seconds <= TARGET_S and peak <= TARGET_BYTES,
            "message": stderr.strip()[:160]}


def _cases(tmp: Path) -> dict[str, list[str]]:
    py = sys.executable
    tiny = yaml.safe_load((ROOT / "profiles" / "tiny.yaml").read_text())
    bomb = tmp / "bomb.yaml"
    bomb.write_text("a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 10)))
    (tmp / "deep.yaml").write_text("seed: " + "[" * 50_000 + "]" * 50_000 + "\n")
    pcd = tmp / "claims.pcd"
    pcd.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 100000000\nHEIGHT 1\n"
                   "POINTS 100000000\nDATA ascii\n0 0 0.5\n")
    big = tmp / "big.npy"  # 30 million points, the full 720 MB (a sparse file)
    with open(big, "wb") as handle:
        np.lib.format.write_array_header_1_0(handle, {"descr": "<f8", "fortran_order": False,
                                                      "shape": (30_000_000, 3)})
        handle.truncate(handle.tell() + 30_000_000 * 24)
    meshes = tmp / "meshes"  # a mesh set whose one mesh has 10 million faces
    meshes.mkdir()
    with open(meshes / "scan.obj", "wb") as handle:
        handle.write(b"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n" + b"f 1 2 3\n" * 10_000_000)
    big_set = {**tiny, "grasp": {**tiny["grasp"], "mesh_sets": [{"folder": str(meshes), "scale": 1.0}]}}
    (tmp / "mesh_set.yaml").write_text(yaml.safe_dump(big_set))
    escape = {**tiny, "grasp": {**tiny["grasp"], "mesh_sets": [{"folder": str(meshes), "name": "../../victim"}]}}
    (tmp / "escape.yaml").write_text(yaml.safe_dump(escape))
    user = tmp / "user"
    user.mkdir()
    (user / "metrics.json").write_text("MY\n")
    cloud = tmp / "cloud.npy"
    rng = np.random.default_rng(0)
    np.save(cloud, np.column_stack([rng.uniform(-0.05, 0.05, (2000, 2)), 0.5 + rng.normal(0, 0.001, 2000)]))
    stage = [py, "-m", "stages.synth", "--out", str(tmp / "objects"), "--params"]
    grasp = [py, "-m", "stages.grasp", "--models", str(ROOT / "dsq" / "weights"), "--params"]
    return {
        "params: alias bomb": [*stage, str(bomb)],
        "params: 50 000 levels deep": [*stage, str(tmp / "deep.yaml")],
        "pcd: declares 1e8 points": [py, "-m", "dsq", "recognise", str(pcd)],
        "npy: 3e7 points": [py, "-m", "dsq", "recognise", str(big)],
        "mesh set: 1e7 faces": [*grasp, str(tmp / "mesh_set.yaml"), "--out", str(tmp / "g1")],
        "mesh set: name ../../victim": [*grasp, str(tmp / "escape.yaml"), "--out", str(tmp / "g2")],
        "grasp into a user's folder": [*grasp, str(ROOT / "profiles" / "tiny.yaml"), "--out", str(user)],
        "viewpoint 0,0,-1e300": [py, "-m", "dsq", "recognise", str(cloud), "--viewpoint=0,0,-1e300"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        results = {name: _run(args, tmp) for name, args in _cases(tmp).items()}
    print(json.dumps({"target_s": TARGET_S, "target_mib": TARGET_BYTES >> 20, "cases": results,
                      "all_met": all(r["met"] for r in results.values()), "hardware": hardware()}, indent=2))


if __name__ == "__main__":
    main()
