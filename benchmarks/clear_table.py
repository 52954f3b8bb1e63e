"""Clear the table: VGN's protocol on the project's simulator (dsq.clutter, docs/clear_table.md).

    python -m benchmarks.clear_table [--params params.yaml] [--scenes 20] [--layout packed|pile|both]
                                     [--methods dsqnet_vis,gt,hull,obb] [--workers 2] [--seed 0]
                                     [--ranking top_down|weight_aware|torque_only]
                                     [--logs DIR] [--records FILE] [--models DIR]

The same computation as stage ``clear_table`` (:mod:`dsq.clutter.stage`: ``measure`` and
``metrics_of``), on the params file's ``clear_table`` section and ``seed`` (the defaults shown
are the small profile's), each flag given overriding its key; the values are checked as the
stage checks them.

``--scenes`` seeded scenes per layout of 5 objects drawn from the Table 4.3 objects and the
household set, packed (standing side by side) or piled (dropped into a box that is then
taken away); each method clears every scene round by round — one depth image from the fixed
camera, the method's best reachable grasp, executed with the trials' motion, whatever lands
in the bin taken out — until the table is clear, 2 failed grasps in a row, a round without a
grasp (VGN's rule: it ends the scene and is no grasp tried) or 10 rounds. Prints per layout
and method the grasp success rate (successes / grasps tried; per round beside it, the round
without a grasp counted as a failure) and the percent cleared
(objects in the bin / objects), both with Wilson 95 % intervals, the failure stages, paired
tests of dsqnet_vis (the issue's "sdsfn") against each other method over the same scenes
(McNemar's exact test on the first grasp; the exact sign test on the objects cleared per
scene), the wall time and the hardware, then the same as JSON. ``sdsfn`` and ``box`` are
accepted for ``dsqnet_vis`` and ``obb``. ``--logs`` writes one MCAP per scene and method (a
new or empty folder, or one an earlier run wrote); ``--records`` the per-round records (JSON).

Threads are pinned to one per worker (OpenMP, BLAS, hence torch) before numpy loads, as in
``benchmarks/scene.py``. The same seed gives the same scenes and the same outcomes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from dsq.errors import DsqError  # noqa: E402
from dsq.hardware import describe  # noqa: E402

ALIASES = {"sdsfn": "dsqnet_vis", "box": "obb"}


def _methods(text: str) -> tuple[str, ...]:
    from dsq.params_schema import CLUTTER_METHODS

    names = tuple(ALIASES.get(m.strip(), m.strip()) for m in text.split(",") if m.strip())
    unknown = [m for m in names if m not in CLUTTER_METHODS]
    if unknown or not names:
        raise SystemExit(f"clear_table: unknown method {unknown[0] if unknown else '(none)'}; expected some of "
                         f"{', '.join(CLUTTER_METHODS)} (or sdsfn, box)")
    return tuple(dict.fromkeys(names))


def _table(summary: list[dict], comparisons: list[dict]) -> str:
    lines = [f"{'layout':7} {'method':10} {'scenes':>6} {'grasp success':>28} {'per round':>18} {'cleared':>28}  failures"]
    for row in summary:
        lo, hi = row["success_wilson_95"]
        clo, chi = row["cleared_wilson_95"]
        success = f"{row['successes']}/{row['grasps']} = {100 * row['success_rate']:5.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
        per_round = f"{row['successes']}/{row['rounds']} = {100 * row['success_rate_rounds']:5.1f} %"
        cleared = f"{row['cleared']}/{row['objects']} = {100 * row['cleared_rate']:5.1f} % [{100 * clo:.0f}, {100 * chi:.0f}]"
        failures = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "-"
        lines.append(f"{row['layout']:7} {row['method']:10} {row['scenes']:6d} {success:>28} {per_round:>18} "
                     f"{cleared:>28}  {failures}")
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


def _params(args: argparse.Namespace) -> dict[str, Any]:
    """The params file of ``args.params`` with the flags given written over its keys."""
    from dsq.config import load_params

    params = load_params(args.params)
    section = dict(params.get("clear_table") or {})
    if args.scenes is not None:
        section["scenes"] = args.scenes
    if args.layout is not None:
        section["layouts"] = ["packed", "pile"] if args.layout == "both" else [args.layout]
    if args.methods is not None:
        section["methods"] = list(_methods(args.methods))
    if args.workers is not None:
        section["workers"] = args.workers
    if args.ranking is not None:
        section["ranking"] = args.ranking
    return {**params, "clear_table": section, **({} if args.seed is None else {"seed": args.seed})}


def _measure(settings: Any, logs: Path | None) -> Any:
    """The stage's measurement, the logs (if asked for) written into a folder this tool owns."""
    from dsq.atomic import atomic_dir
    from dsq.clutter.stage import measure

    if logs is None:
        return measure(settings)
    with atomic_dir(logs, "clear_table") as tmp:
        return measure(dataclasses.replace(settings, log_dir=str(tmp)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"),
                        help="params file whose clear_table section and seed the flags override")
    parser.add_argument("--scenes", type=int, default=None, help="scenes per layout (small profile: 20)")
    parser.add_argument("--layout", choices=("packed", "pile", "both"), default=None)
    parser.add_argument("--methods", default=None, help="comma-separated (small profile: dsqnet_vis,gt,hull,obb)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--ranking", default=None,
                        help="the planners' ranking: top_down, weight_aware or torque_only (default the params', "
                             "else top_down)")
    parser.add_argument("--logs", type=Path, default=None, help="folder for one MCAP per scene and method")
    parser.add_argument("--records", type=Path, default=None, help="write the per-round records here (JSON)")
    parser.add_argument("--models", type=Path, default=None,
                        help="the networks (default data/models when it exists, else dsq/weights)")
    args = parser.parse_args()

    from dsq.atomic import atomic_file, check_output_dir
    from dsq.clutter.runner import BenchmarkSettings
    from dsq.clutter.stage import metrics_of
    from dsq.environment import run_record
    from dsq.params_schema import profile_of

    shipped = all((Path("data/models") / f).is_file() for f in ("seg.pt", "fit.pt"))
    models = args.models or (Path("data/models") if shipped else Path("dsq/weights"))
    try:
        params = _params(args)
        settings = BenchmarkSettings.from_params(params, models)
        if args.logs is not None:
            check_output_dir(args.logs, "clear_table")  # a user's folder is refused before any work
    except DsqError as exc:
        raise SystemExit(f"clear_table: {exc}") from None
    began = time.perf_counter()
    measurement = _measure(settings, args.logs)
    wall = time.perf_counter() - began
    print(_table(measurement.summary, measurement.comparisons))
    print(f"\nwall time {wall:.0f} s ({wall / 60:.1f} min) on {describe()}, {settings.workers} workers, "
          f"models {models}, seed {settings.seed}")
    report = metrics_of(measurement, settings, run_record(began, settings.workers, profile_of(params)))
    print(json.dumps(report, indent=2, sort_keys=True))
    if args.records is not None:
        with atomic_file(args.records) as tmp:
            tmp.write_text(json.dumps(measurement.records, indent=1))


if __name__ == "__main__":
    main()
