"""Start-up cost of the command line: how long ``python -m dsq recognise`` takes to refuse bad input.

    python -m benchmarks.startup [--repeats 7]

Times three refusals that must come before torch is imported (a missing cloud file, an
output path in a folder that does not exist, missing model files) as whole processes, and
prints the median and maximum of each with the hardware. Target: every one under 0.5 s.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.data_pipeline import hardware

TARGET_S = 0.5


def _time(args: list[str], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "dsq", *args], capture_output=True, text=True)
        times.append(time.perf_counter() - began)
        if run.returncode != 2:
            raise SystemExit(f"expected exit status 2 from {args}, got {run.returncode}: {run.stderr.strip()}")
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        cloud = Path(folder) / "cloud.npy"
        np.save(cloud, np.random.default_rng(0).normal(size=(500, 3)) * 0.03)
        cases = {
            "missing_cloud": ["recognise", str(Path(folder) / "missing.ply")],
            "bad_out_folder": ["recognise", str(cloud), "--out", str(Path(folder) / "nowhere" / "o.json")],
            "missing_models": ["recognise", str(cloud), "--models", str(Path(folder) / "no-models")],
        }
        results = {}
        for name, case in cases.items():
            times = _time(case, args.repeats)
            results[name] = {"median_s": round(float(np.median(times)), 3), "max_s": round(max(times), 3),
                             "target_met": bool(np.median(times) < TARGET_S)}
    print(json.dumps({"repeats": args.repeats, "target_s": TARGET_S, **results, "hardware": hardware()}, indent=2))


if __name__ == "__main__":
    main()
