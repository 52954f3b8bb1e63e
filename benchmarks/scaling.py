"""Throughput against the number of workers, with the hardware: grasp trials per second on 1
and 2 Ray workers, training steps per second on 1 and 2 gloo processes, and the per-sample
cost of a training step at the paper profile's network sizes (for docs/performance.md).

    python -m benchmarks.scaling [--params params.yaml] [--objects spam,apple,bottle,mug]
                                 [--trials 2] [--steps 10] [--no-paper-steps]
                                 [--paper-device cpu|cuda]

(a) Ray (needs ``pip install -e ".[cluster]"``): real pick-and-place trials through stage
``grasp``'s code path (:func:`dsq.trials.grasp_stage.trial_jobs` + ``run_jobs`` with
``cluster.backend: ray``), methods ``gt`` and ``obb`` (no trained models needed), on a local
Ray instance of this machine's cores. For each worker count a fresh instance, then a
warm-up run on another object (so every worker process has imported the simulator, and no
timed object's collision geometry is cached yet), then the timed run: trials per second,
and whether its rows equal the 1-worker run's.

(b) gloo: :func:`dsq.train.distributed.measure_steps_per_second`, a small SDSFN's training
steps (forward, backward, all-reduce, AdamW) on one fixed global batch, in 1 and 2 processes
of one thread each, then in one process with every core as threads (the stages' default).

(c) Paper sizes, one process with every core: seconds per training sample of the
segmentation DGCNN (3000 points) and of SDSFN (1500 points, 1500 surface points) with the
``paper`` profile's widths, k and heads, timed on batches of 4 and 8 on the CPU (the cost
is per sample), on the profile's batches with ``--paper-device cuda``.

Prints one JSON object. The 1-minute load average before and after is in it: on a shared
machine every rate is lower than on an idle one.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from dsq.config import load_params
from dsq.hardware import cores, describe

METHODS = ["gt", "obb"]


def _trial_rate(params: dict[str, Any], objects: list[str], warm_object: str, trials: int,
                workers_list: list[int]) -> dict[str, Any]:
    from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
    from dsq.trials.trial_objects import thesis_instances
    from dsq.workers import Backend
    from dsq.workers_ray import import_ray

    ray = import_ray()
    seed = params["seed"]
    timed = thesis_instances(objects, seed, params["grasp"]["instances_per_object"])
    warm = thesis_instances([warm_object], seed, 1)
    keys = ("trial_id", "success", "failure_stage", "candidates", "observed_points", "seed")
    out: dict[str, Any] = {"methods": METHODS, "objects": objects, "trials_per_object": trials, "runs": []}
    first: list[dict] | None = None
    with tempfile.TemporaryDirectory() as scratch:
        for workers in workers_list:
            run = {**params, "cluster": {"backend": "ray", "address": ""},
                   "grasp": {**params["grasp"], "workers": workers}}
            began = time.perf_counter()
            ray.init(address="local", num_cpus=cores(), include_dashboard=False, logging_level="WARNING")
            init_s = time.perf_counter() - began
            try:
                logs = Path(scratch, f"w{workers}")
                (logs / "warm").mkdir(parents=True)
                began = time.perf_counter()
                run_jobs(trial_jobs(warm, METHODS, max(workers, 1), seed, logs / "warm"), GraspSettings.from_params(run),
                         Backend.from_params(run), Path("data/models"))
                warm_s = time.perf_counter() - began
                jobs = trial_jobs(timed, METHODS, trials, seed, logs)
                began = time.perf_counter()
                rows = run_jobs(jobs, GraspSettings.from_params(run), Backend.from_params(run), Path("data/models"))
                seconds = time.perf_counter() - began
            finally:
                ray.shutdown()
            picked = [{k: r[k] for k in keys} for r in rows]
            first = first if first is not None else picked
            out["runs"].append({
                "workers": workers, "trials": len(rows), "seconds": round(seconds, 2),
                "trials_per_second": round(len(rows) / seconds, 3),
                "successes": sum(bool(r["success"]) for r in rows),
                "rows_equal_first_run": picked == first,
                "ray_init_seconds": round(init_s, 1), "warm_up_seconds": round(warm_s, 1),
            })
    base = out["runs"][0]["trials_per_second"]
    for r in out["runs"]:
        r["speed_up"] = round(r["trials_per_second"] / base, 2)
    return out


def _gloo_rate(steps: int) -> dict[str, Any]:
    from dsq.train.distributed import measure_steps_per_second

    runs = []
    # One core per process, as each Ray worker has one: 1 and 2 processes; then the stages'
    # one-process path with every core as intra-op threads.
    for world, threads in ((1, 1), (2, 1), (1, None)):
        m = measure_steps_per_second(world, steps=steps, threads=threads)
        runs.append({k: (round(v, 4) if isinstance(v, float) else v) for k, v in m.items()})
        runs[-1]["threads"] = threads or cores()
    base = runs[0]["steps_per_second"]
    for r in runs:
        r["speed_up"] = round(r["steps_per_second"] / base, 2)
    return {"network": "SDSFN, widths 32-32-64, k 16, embedding 128, head 128-64 (the function's defaults)",
            "runs": runs}


def _paper_steps(paper: dict[str, Any], device: str = "cpu", steps: int = 2, warmup: int = 1) -> dict[str, Any]:
    """Seconds per sample of one training step at the paper profile's sizes, one process, on
    ``device`` (``cuda``: a measured GPU cost, to use in place of docs/performance.md's assumed
    speed-up factor)."""
    import torch

    from dsq.nets.fit_loss import fit_loss
    from dsq.nets.matching import matched_cross_entropy
    from dsq.nets.sdsfn import build_sdsfn
    from dsq.nets.segmentation import build_segmentation_net

    torch.set_num_threads(cores())
    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    def sync() -> None:
        if device == "cuda":
            torch.cuda.synchronize()

    def timed(net: torch.nn.Module, loss_of: Any, batch: int) -> float:
        net.to(device)
        optimiser = torch.optim.AdamW(net.parameters(), lr=1e-3)
        seconds = []
        for i in range(warmup + steps):
            sync()
            began = time.perf_counter()
            loss = loss_of(net)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            sync()
            if i >= warmup:
                seconds.append(time.perf_counter() - began)
        return statistics.median(seconds) / batch

    seg_cfg, fit_cfg, shard = paper["train_seg"], paper["train_fit"], paper["shard"]
    seg_batch, fit_batch = (4, 8) if device == "cpu" else (seg_cfg["batch_size"], fit_cfg["batch_size"])

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(a).to(device)

    n_seg, n_fit, n_surface = shard["seg_points"], shard["fit_points"], shard["surface_points"]
    pts = tensor(rng.normal(0, 0.03, (seg_batch, n_seg, 3)).astype(np.float32))
    labels = tensor(rng.integers(0, 3, (seg_batch, n_seg)))
    seg = timed(build_segmentation_net(seg_cfg), lambda net: matched_cross_entropy(net(pts), labels), seg_batch)
    fit_pts = tensor(rng.normal(0, 0.03, (fit_batch, n_fit, 3)).astype(np.float32))
    surface = tensor(rng.normal(0, 0.03, (fit_batch, n_surface, 3)).astype(np.float32))
    z = torch.zeros(fit_batch, 3, device=device)
    z[:, 2] = 1.0

    def fit_step(net: torch.nn.Module) -> torch.Tensor:
        params, pose = net(fit_pts)
        return fit_loss(params, pose, surface, z, fit_cfg["z_weight"], fit_cfg["relative_loss"])[0]

    fit = timed(build_sdsfn(fit_cfg, True), fit_step, fit_batch)
    return {"device": device, "threads": cores(), "timed_steps": steps,
            "segmentation": {"points": n_seg, "batch": seg_batch, "widths": seg_cfg["widths"], "k": seg_cfg["k"],
                             "seconds_per_sample": round(seg, 4)},
            "fitting": {"points": n_fit, "surface_points": n_surface, "batch": fit_batch,
                        "widths": fit_cfg["widths"], "k": fit_cfg["k"], "seconds_per_sample": round(fit, 4)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--objects", default="spam,apple,bottle,mug", help="Table 4.3 objects of the timed trials")
    parser.add_argument("--warm-object", default="cube", help="the warm-up run's object (not among --objects)")
    parser.add_argument("--trials", type=int, default=2, help="placements per object (each: gt and obb)")
    parser.add_argument("--steps", type=int, default=10, help="timed training steps per gloo run")
    parser.add_argument("--no-paper-steps", action="store_true", help="skip (c), the paper-size step costs")
    parser.add_argument("--paper-device", choices=("cpu", "cuda"), default="cpu",
                        help="where (c) runs (cuda: the paper's batch sizes)")
    args = parser.parse_args()

    params = load_params(args.params)
    objects = args.objects.split(",")
    if args.warm_object in objects:
        parser.error("--warm-object must not be one of --objects (its geometry would be cached)")
    report: dict[str, Any] = {"hardware": describe(), "load_average_1m_before": round(os.getloadavg()[0], 2)}
    report["ray_trials"] = _trial_rate(params, objects, args.warm_object, args.trials, [1, 2])
    report["gloo_training"] = _gloo_rate(args.steps)
    if not args.no_paper_steps:
        report["paper_step_costs"] = _paper_steps(load_params(Path(__file__).resolve().parents[1] / "profiles" / "paper.yaml"),
                                                  args.paper_device)
    report["load_average_1m_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
