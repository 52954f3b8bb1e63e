"""Stage ``grasp``: simulated pick-and-place trials of every trial object with every method
(the thesis's Table 4.3), one MCAP log per trial.

Every (object, trial index) pair gets one placement seed, shared by all methods, so the
methods meet the same placements. Trials are spread over ``grasp.workers`` spawned
processes (one torch thread each); each worker loads the models once and builds each
object's collision geometry once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq import params_schema
from dsq.config import Field, validate
from dsq.seeding import rng_for
from dsq.sim.trial import FAILURE_STAGES, TrialSettings, trial_scene_config
from dsq.workers import run_in_workers

FIELDS: list[Field] = params_schema.GRASP


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a success rate: (low, high) in [0, 1]."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    # The interval always holds p; rounding can put an end a hair past it when p is 0 or 1.
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


@dataclass
class TrialJob:
    """One trial to run: its id, object (a :class:`dsq.sim.trial_objects.TrialObject`),
    method, placement seed and where its log goes."""

    trial_id: str
    obj: Any
    method: str
    seed: int
    log_path: str


# --------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {}


def _init_worker(models_dir: str, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)
    _STATE.update(models_dir=models_dir, geometry={}, recogniser=None)


def _recogniser() -> Any:
    if _STATE["recogniser"] is None:
        from dsq.estimate.recognition import Recogniser

        _STATE["recogniser"] = Recogniser.load(_STATE["models_dir"], "cpu")
    return _STATE["recogniser"]


def _geometry(obj: Any) -> Any:
    from dsq.sim.collision import geometry_from_mesh, geometry_from_parts

    cache = _STATE["geometry"]
    if obj.name not in cache:
        cache[obj.name] = geometry_from_parts(obj.parts) if obj.parts else geometry_from_mesh(obj.mesh, obj.pieces)
    return cache[obj.name]


def _estimator(method: str, optim_iterations: int) -> Any:
    import torch

    from dsq.data.resample import resample
    from dsq.estimate.optimisation import fit_by_optimisation

    def sdsfn(points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray, viewpoint: np.ndarray) -> list:
        with torch.no_grad():
            return _recogniser().recognise(points, viewpoint)

    def optim(points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray, viewpoint: np.ndarray) -> list:
        with torch.no_grad():
            labels = _recogniser().segment(points)
        clouds = [resample(points[labels == p], 256, rng_for(0, "grasp-optim", int(p)), 0.0005)[0].astype(np.float64)
                  for p in np.unique(labels)]
        return [f.dsq for f in fit_by_optimisation(clouds, iterations=optim_iterations)]

    return {"sdsfn": sdsfn, "optim": optim}.get(method)


def _perceive(settings: Any) -> Any:
    from dsq.sim.perception import render_scene_cloud, segment_object, table_workspace

    def perceive(scene: Any, camera: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        points, _ = render_scene_cloud(scene, camera, settings, rng)
        seen, plane = segment_object(points, np.array([0.0, 0.0, 1.0]), int(rng.integers(2**31)),
                                     workspace=table_workspace(scene.config))
        normal = np.asarray(plane[:3], dtype=np.float64)  # unit, pointing up
        centre = seen.mean(axis=0) if len(seen) else np.zeros(3)
        # The table point: the object's centroid dropped onto the fitted plane.
        return seen, centre - (float(normal @ centre) + float(plane[3])) * normal, normal

    return perceive


def _run_job(job: TrialJob, params: dict[str, Any]) -> dict[str, Any]:
    from dsq.grasp.raw import plan_raw_grasps
    from dsq.render.settings import RenderSettings
    from dsq.sim.trial import run_trial
    from dsq.sim.trial_log import TrialLogger

    cfg = params["grasp"]
    settings = TrialSettings(camera=cfg["camera"], grasp_samples=cfg["grasp_samples"], max_attempts=cfg["max_attempts"],
                             log_rate=cfg["log_rate"],
                             scene=trial_scene_config(cfg["density"]))
    render = RenderSettings.from_params(params)
    obj = job.obj
    metadata = {"trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "source": obj.source,
                "method": job.method, "seed": job.seed, "params": {"grasp": cfg, "render": params["render"]}}
    with TrialLogger(Path(job.log_path), metadata) as log:
        result = run_trial(_geometry(obj), np.asarray(obj.mesh.vertices), obj.parts, job.method,
                           np.random.default_rng(job.seed), settings, _perceive(render),
                           _estimator(job.method, cfg["optim_iterations"]), plan_raw_grasps, log)
    return {
        "trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "seed": job.seed,
        "method": job.method, "success": result.success, "failure_stage": result.failure_stage,
        "plan_ms": result.plan_ms, "log": job.log_path, "estimate_ms": result.estimate_ms, "wall_s": result.wall_s,
        "candidates": result.candidates, "observed_points": result.observed_points, "source": obj.source,
    }


# --------------------------------------------------------------------------- driver


def trial_jobs(objects: Sequence[Any], methods: Sequence[str], trials: int, seed: int, log_dir: Path) -> list[TrialJob]:
    """Every (object, trial, method) job, placements seeded per (object, trial) alone."""
    jobs = []
    for obj in objects:
        for k in range(trials):
            placement_seed = int(rng_for(seed, "grasp-placement", obj.set, obj.name, k).integers(2**31))
            for method in methods:
                if method == "gt" and not obj.parts:
                    continue  # a user mesh has no true parts to plan on
                trial_id = f"{obj.set}-{obj.name}-{method}-{k:03d}"
                jobs.append(TrialJob(trial_id, obj, method, placement_seed, str(log_dir / f"{trial_id}.mcap")))
    return jobs


def _run(job: tuple[TrialJob, dict[str, Any]]) -> dict[str, Any]:
    return _run_job(*job)


def run_jobs(jobs: list[TrialJob], params: dict[str, Any], models_dir: Path, progress: bool = False) -> list[dict]:
    """Run every job (in ``grasp.workers`` processes); rows in job order."""
    return run_in_workers(_run, [(j, params) for j in jobs], params["grasp"]["workers"], _init_worker,
                          (str(models_dir),), progress, "grasp")


def summarise_trials(rows: Sequence[dict[str, Any]], methods: Sequence[str]) -> tuple[list[dict], list[dict], dict]:
    """Success per (object, method) with Wilson 95 % intervals, the failure-stage counts per
    method, and the headline numbers per method."""
    objects = list(dict.fromkeys(r["object"] for r in rows))
    per_object = []
    for obj in objects + ["all"]:
        for m in methods:
            sel = [r for r in rows if r["method"] == m and (obj == "all" or r["object"] == obj)]
            if not sel:
                continue
            k = sum(bool(r["success"]) for r in sel)
            low, high = wilson_interval(k, len(sel))
            per_object.append({"object": obj, "method": m, "successes": k, "trials": len(sel),
                               "rate": k / len(sel), "wilson_low": low, "wilson_high": high})
    failures = []
    headline: dict[str, Any] = {}
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        if not sel:
            continue
        counts = {stage: sum(r["failure_stage"] == stage for r in sel) for stage in FAILURE_STAGES}
        failures.append({"method": m, "trials": len(sel), **counts})
        k = sum(bool(r["success"]) for r in sel)
        low, high = wilson_interval(k, len(sel))
        headline[m] = {"success_rate": k / len(sel), "successes": k, "trials": len(sel), "wilson_95": [low, high],
                       "failures": counts,
                       "plan_ms_median": float(np.median([r["plan_ms"] for r in sel])),
                       "trial_wall_s_median": float(np.median([r["wall_s"] for r in sel]))}
    return per_object, failures, headline


def _mesh_sets(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """``grasp.mesh_sets``: a list of ``{folder: path, scale: number > 0, name: optional}``."""
    from dsq.config import ParamError

    sets = cfg.get("mesh_sets") or []
    if not isinstance(sets, list):
        raise ParamError(f"params: 'grasp.mesh_sets' must be a list of {{folder, scale}}, got {sets!r}")
    for i, entry in enumerate(sets):
        ok = isinstance(entry, dict) and isinstance(entry.get("folder"), str) and \
            isinstance(entry.get("scale", 1.0), (int, float)) and not isinstance(entry.get("scale", 1.0), bool) \
            and entry.get("scale", 1.0) > 0
        if not ok:
            raise ParamError(f"params: 'grasp.mesh_sets[{i}]' must be {{folder: path, scale: number > 0}}, got {entry!r}")
    return sets


def run_grasp_stage(params: dict[str, Any], objects_dir: Path, models_dir: Path, out_dir: Path,
                    root: Path = Path("."), progress: bool = False) -> dict[str, Any]:
    """Run stage ``grasp``: write ``out_dir``/{trials.parquet, summary.csv, failures.csv,
    metrics.json, success.png, logs/} and return the metrics."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from dsq.atomic import atomic_dir, atomic_file, check_output_dir, write_json
    from dsq.eval.tables import write_csv
    from dsq.hardware import describe
    from dsq.nets.model_file import load_payload
    from dsq.sim.grasp_figures import pick_trial, success_bars, trial_figure
    from dsq.sim.trial_log import read_trial_log
    from dsq.sim.trial_objects import load_mesh_set, match_thesis_objects

    validate(params, FIELDS)
    cfg = params["grasp"]
    mesh_sets = _mesh_sets(cfg)
    check_output_dir(out_dir / "logs", "grasp")  # a user's folder is refused before any work
    if any(m in ("sdsfn", "optim") for m in cfg["methods"]):
        for name, kind in (("seg.pt", "segmentation"), ("fit.pt", "fitting")):
            load_payload(models_dir / name, kind)
    started = time.perf_counter()
    objects = match_thesis_objects(objects_dir, root, cfg["objects"])
    for entry in mesh_sets:
        objects += load_mesh_set(root / entry["folder"], float(entry.get("scale", 1.0)), entry.get("name"))
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_dir(out_dir / "logs", "grasp") as logs:
        jobs = trial_jobs(objects, cfg["methods"], cfg["trials_per_object"], params["seed"], logs)
        rows = run_jobs(jobs, params, models_dir, progress)
        final = out_dir / "logs"
        for r in rows:
            r["log"] = str(final / Path(r["log"]).name)
    per_object, failures, headline = summarise_trials(rows, cfg["methods"])
    with atomic_file(out_dir / "trials.parquet") as tmp:
        pq.write_table(pa.Table.from_pylist(rows), tmp, compression="zstd")
    write_csv(per_object, out_dir / "summary.csv")
    write_csv(failures, out_dir / "failures.csv")
    success_bars(per_object, cfg["methods"], out_dir / "success.png")
    shown = pick_trial(rows)
    if shown is not None:
        trial_figure(read_trial_log(shown["log"]), out_dir / "trial.png",
                     f"{shown['object']} ({shown['method']}), trial {shown['trial_id']}")
    metrics = {
        "methods": headline,
        "objects": {o.name: {"class": o.cls, "stand_in": o.source, "extents_m": [round(float(v), 4) for v in o.extents]}
                    for o in objects},
        "trials": len(rows),
        "seconds": time.perf_counter() - started,
        "workers": cfg["workers"],
        "hardware": describe(),
        "profile": params.get("profile", ""),
    }
    write_json(metrics, out_dir / "metrics.json")
    return metrics
