"""Clear the table: VGN's protocol on the project's simulator (dsq.clutter, docs/clear_table.md).

    python -m benchmarks.clear_table [--scenes 10] [--layout packed|pile|both]
                                     [--methods dsqnet_vis,gt,hull,obb] [--workers 2] [--seed 0]
                                     [--logs DIR] [--records FILE] [--models DIR]

``--scenes`` seeded scenes per layout of 5 objects drawn from the Table 4.3 objects and the
household set, packed (standing side by side) or piled (dropped into a box that is then
taken away); each method clears every scene round by round — one depth image from the fixed
camera, the method's best reachable grasp, executed with the trials' motion, whatever lands
in the bin taken out — until the table is clear, 2 failures in a row or 10 rounds. Prints per
layout and method the grasp success rate (successes / grasps tried) and the percent cleared
(objects in the bin / objects), both with Wilson 95 % intervals, the failure stages, paired
tests of dsqnet_vis (the issue's "sdsfn") against each other method over the same scenes
(McNemar's exact test on the first grasp; the exact sign test on the objects cleared per
scene), the wall time and the hardware, then the same as JSON. ``sdsfn`` and ``box`` are
accepted for ``dsqnet_vis`` and ``obb``. ``--logs`` writes one MCAP per scene and method;
``--records`` the per-round records (JSON).

Threads are pinned to one per worker (OpenMP, BLAS, hence torch) before numpy loads, as in
``benchmarks/scene.py``. The same seed gives the same scenes and the same outcomes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from dsq.hardware import describe  # noqa: E402

ALIASES = {"sdsfn": "dsqnet_vis", "box": "obb"}


def _methods(text: str) -> tuple[str, ...]:
    from dsq.clutter.planning import CLUTTER_METHODS

    names = tuple(ALIASES.get(m.strip(), m.strip()) for m in text.split(",") if m.strip())
    unknown = [m for m in names if m not in CLUTTER_METHODS]
    if unknown or not names:
        raise SystemExit(f"clear_table: unknown method {unknown[0] if unknown else '(none)'}; expected some of "
                         f"{', '.join(CLUTTER_METHODS)} (or sdsfn, box)")
    return tuple(dict.fromkeys(names))


def _table(summary: list[dict], comparisons: list[dict]) -> str:
    lines = [f"{'layout':7} {'method':10} {'scenes':>6} {'grasp success':>28} {'cleared':>28}  failures"]
    for row in summary:
        lo, hi = row["success_wilson_95"]
        clo, chi = row["cleared_wilson_95"]
        success = f"{row['successes']}/{row['grasps']} = {100 * row['success_rate']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
        cleared = f"{row['cleared']}/{row['objects']} = {100 * row['cleared_rate']:5.1f} % [{100 * clo:.0f}, {100 * chi:.0f}]"
        failures = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "-"
        lines.append(f"{row['layout']:7} {row['method']:10} {row['scenes']:6d} {success:>28} {cleared:>28}  {failures}")
        if row["left_on_table"]:
            left = ", ".join(f"{name} {n}" for name, n in row["left_on_table"].items())
            lines.append(f"{'':7} {'':10} left on the table: {left}")
    if comparisons:
        lines.append("")
        lines.append("paired (same scenes): first grasp, McNemar exact | objects cleared per scene, sign test")
        for c in comparisons:
            f, k = c["first_grasp"], c["cleared"]
            lines.append(f"{c['layout']:7} {c['method']} vs {c['other']:6} {c['scenes']:3d} scenes: first grasp "
                         f"{f['only_method']}:{f['only_other']} p = {f['p']:.3g} | cleared more {k['method_more']}:"
                         f"{k['other_more']} (ties {k['ties']}) p = {k['p']:.3g}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=10, help="scenes per layout (default 10)")
    parser.add_argument("--layout", choices=("packed", "pile", "both"), default="both")
    parser.add_argument("--methods", default="dsqnet_vis,gt,hull,obb", help="comma-separated")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logs", type=Path, default=None, help="folder for one MCAP per scene and method")
    parser.add_argument("--records", type=Path, default=None, help="write the per-round records here (JSON)")
    parser.add_argument("--models", type=Path, default=None,
                        help="the networks (default data/models when it exists, else dsq/weights)")
    args = parser.parse_args()
    if args.scenes < 1 or args.workers < 1:
        raise SystemExit("clear_table: --scenes and --workers must be at least 1")

    from dsq.clutter.runner import BenchmarkSettings, run_benchmark
    from dsq.clutter.stats import compare, summarise

    shipped = all((Path("data/models") / f).is_file() for f in ("seg.pt", "fit.pt"))
    models = args.models or (Path("data/models") if shipped else Path("dsq/weights"))
    settings = BenchmarkSettings(
        scenes=args.scenes, layouts=("packed", "pile") if args.layout == "both" else (args.layout,),
        methods=_methods(args.methods), workers=args.workers, seed=args.seed, models_dir=str(models),
        log_dir=None if args.logs is None else str(args.logs))
    began = time.perf_counter()
    records = run_benchmark(settings)
    wall = time.perf_counter() - began
    summary = summarise(records)
    comparisons = compare(records) if "dsqnet_vis" in settings.methods else []
    print(_table(summary, comparisons))
    print(f"\nwall time {wall:.0f} s ({wall / 60:.1f} min) on {describe()}, {settings.workers} workers, "
          f"models {models}, seed {settings.seed}")
    report = {"settings": {"scenes": settings.scenes, "layouts": list(settings.layouts),
                           "methods": list(settings.methods), "workers": settings.workers, "seed": settings.seed,
                           "models": str(models)},
              "summary": summary, "comparisons": comparisons, "wall_s": round(wall, 1), "hardware": describe()}
    print(json.dumps(report, indent=2))
    if args.records is not None:
        args.records.write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
