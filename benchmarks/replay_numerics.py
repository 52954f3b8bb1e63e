"""Whether the Bullet replay's verdicts hang on its numerics: the stage's own replays, rerun at
several physics steps and solver iterations (docs/engine_agreement.md, "Numerics").

    python -m benchmarks.replay_numerics [--params params.yaml] [--trials reports/grasp/trials.parquet]
                                         [--sets household] [--methods dsqnet_vis]
                                         [--settings 2:100,1:100,0.5:100,2:300,1:300,0.25:100]
                                         [--reference 0.25:100] [--workers 2] [--limit N]

Every trial of stage ``grasp`` that Bullet replayed (``bullet_verdict`` set) in the chosen sets
and methods is replayed again through :func:`dsq.trials.engine_agreement.replay_trial`, the
stage's own code path, from the row's ``settled_pose`` and the executed grasp in its MCAP log,
once per setting ``step_ms:iterations``. Prints per set, method and setting: the replays, how
many verdicts equal MuJoCo's (the stage's agreement), how many held-or-not verdicts equal the
``--reference`` setting's (convergence), the replay seconds, and the hardware, as JSON
(``--limit``: the first N replays only, for a quick look). A setting whose verdicts differ
from a finer one's is not converged: its agreement with MuJoCo measures the step, not the
contact model. Nothing is written.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import yaml

from dsq.hardware import describe
from dsq.sim.bullet_replay import ReplayNumerics
from dsq.trial_log import read_trial_log
from dsq.trials.engine_agreement import HELD, replay_trial
from dsq.trials.grasp_stage import GraspSettings, object_geometry, trial_objects
from dsq.workers import Backend, run_in_workers

_STATE: dict[str, Any] = {}


def parse_setting(text: str) -> ReplayNumerics:
    """``"1:300"`` → a 1 ms step with 300 solver iterations."""
    try:
        step_ms, iterations = text.split(":")
        return ReplayNumerics(float(step_ms) / 1000.0, int(iterations))
    except ValueError as error:
        raise SystemExit(f"--settings: {text!r} is not step_ms:iterations ({error})") from None


def label(numerics: ReplayNumerics) -> str:
    """``"1 ms / 300"``."""
    return f"{numerics.timestep * 1000:g} ms / {numerics.iterations}"


def _init(params: dict[str, Any], root: str, threads: int) -> None:
    settings = GraspSettings.from_params(params)
    _STATE.update(settings=settings, objects={(o.set, o.source): o for o in trial_objects(settings, Path(root))},
                  geometry={})


def _replay(job: tuple[dict[str, Any], list[ReplayNumerics]]) -> dict[str, Any]:
    row, settings_list = job
    obj = _STATE["objects"][(row["set"], row["source"])]
    key = (obj.set, obj.source)
    if key not in _STATE["geometry"]:
        _STATE["geometry"][key] = object_geometry(obj)
    trial = _STATE["settings"].trial(obj.mass)
    settled = np.asarray(row["settled_pose"], dtype=np.float64).reshape(4, 4)
    chosen = read_trial_log(row["log"]).grasps["chosen"]
    out = {"set": row["set"], "method": row["method"], "trial_id": row["trial_id"], "mujoco": row["mujoco_verdict"],
           "verdicts": [], "seconds": []}
    for numerics in settings_list:
        began = time.perf_counter()
        out["verdicts"].append(replay_trial(_STATE["geometry"][key], trial, settled, chosen, numerics))
        out["seconds"].append(time.perf_counter() - began)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--trials", type=Path, default=Path("reports/grasp/trials.parquet"))
    parser.add_argument("--sets", default="household", help="comma-separated (default household)")
    parser.add_argument("--methods", default="dsqnet_vis", help="comma-separated (default dsqnet_vis)")
    parser.add_argument("--settings", default="2:100,1:100,0.5:100,2:300,1:300,0.25:100",
                        help="comma-separated step_ms:iterations")
    parser.add_argument("--reference", default="0.25:100", help="the finest setting, step_ms:iterations")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None, help="replay only the first N (default all)")
    args = parser.parse_args()

    if not args.trials.is_file():
        raise SystemExit(f"{args.trials}: no trials table (run stage grasp first)")
    params = yaml.safe_load(args.params.read_text())
    table = pq.read_table(args.trials)
    if "settled_pose" not in table.column_names:
        raise SystemExit(f"{args.trials} has no settled_pose column: rerun stage grasp")
    sets, methods = set(args.sets.split(",")), set(args.methods.split(","))
    rows = [r for r in table.to_pylist()
            if r["bullet_verdict"] is not None and r["set"] in sets and r["method"] in methods][: args.limit]
    settings_list = [parse_setting(s) for s in args.settings.split(",")]
    reference = parse_setting(args.reference)
    if reference not in settings_list:
        settings_list.append(reference)
    started = time.perf_counter()
    replays = run_in_workers(_replay, [(r, settings_list) for r in rows], args.workers, _init,
                             (params, str(Path.cwd())), desc="replays", backend=Backend())
    ref = settings_list.index(reference)
    summary: list[dict[str, Any]] = []
    for key in sorted({(r["set"], r["method"]) for r in replays}):
        group = [r for r in replays if (r["set"], r["method"]) == key]
        for i, numerics in enumerate(settings_list):
            summary.append({
                "set": key[0], "method": key[1], "setting": label(numerics), "replays": len(group),
                "agree_with_mujoco": sum(r["verdicts"][i] == r["mujoco"] for r in group),
                "held_as_reference": sum((r["verdicts"][i] == HELD) == (r["verdicts"][ref] == HELD) for r in group),
                "seconds": round(sum(r["seconds"][i] for r in group), 1),
            })
            print(json.dumps(summary[-1]), flush=True)
    print(json.dumps({"reference": label(reference), "summary": summary,
                      "wall_s": round(time.perf_counter() - started, 1), "hardware": describe()}, indent=2))


if __name__ == "__main__":
    main()
