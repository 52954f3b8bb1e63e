"""Stage ``grasp``: simulated pick-and-place trials of every trial object with every method
(the thesis's Table 4.3), one MCAP log per trial.

The Table 4.3 objects are drawn at trial time at their YCB sizes and masses
(:func:`dsq.sim.trial_objects.thesis_instances`, ``grasp.instances_per_object`` each);
trial k of an object uses instance k mod n, so each instance meets several placements.
Every (set, object, trial index) gets one placement seed, shared by all methods, so the
methods meet the same placements and their outcomes are paired (McNemar's exact test,
:mod:`dsq.sim.trial_stats`). ``grasp.mesh_sets`` adds sets of meshes no one here made: the
``household`` set shipped with installed packages (:mod:`dsq.sim.household`) or a folder.
Trials are spread over ``grasp.workers`` workers (one torch thread each; spawned processes, or
Ray tasks with ``cluster.backend: ray``, :mod:`dsq.workers`); each worker process loads the
models once and builds each instance's collision geometry once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq import params_schema
from dsq.atomic import path_inside
from dsq.config import Field, validate
from dsq.seeding import rng_for
from dsq.sim.trial import FAILURE_STAGES, TrialSettings, trial_scene_config
from dsq.sim.trial_stats import PairedComparison, paired_comparison, wilson_interval
from dsq.workers import Backend, run_in_workers

FIELDS: list[Field] = params_schema.GRASP


@dataclass
class TrialJob:
    """One trial to run: its id, object (a :class:`dsq.sim.trial_objects.TrialObject`),
    method, placement seed, where its log goes, and its ``physics``
    (:class:`dsq.sim.physics.TrialPhysics`; None: the sourced defaults, which the stage
    always uses; only the physics benchmark sets it)."""

    trial_id: str
    obj: Any
    method: str
    seed: int
    log_path: str
    physics: Any = None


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

    cache, key = _STATE["geometry"], (obj.set, obj.source)  # one geometry per instance
    if key not in cache:
        cache[key] = geometry_from_parts(obj.parts) if obj.parts else geometry_from_mesh(obj.mesh, obj.pieces)
    return cache[key]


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


def _point_planner(method: str) -> Any:
    """The planner of a method that plans on the observed points alone, else None."""
    if method == "raw":
        from dsq.grasp.raw import plan_raw_grasps

        return plan_raw_grasps
    if method == "obb":
        from dsq.grasp.obb import plan_obb_grasps

        return plan_obb_grasps
    if method == "hull":
        from dsq.grasp.hull import plan_hull_grasps

        return plan_hull_grasps
    return None


def _run_job(job: TrialJob, params: dict[str, Any], perceive: Any = None) -> dict[str, Any]:
    from dsq.render.settings import RenderSettings
    from dsq.sim.trial import run_trial
    from dsq.sim.trial_log import TrialLogger

    cfg = params["grasp"]
    settings = TrialSettings(camera=cfg["camera"], grasp_samples=cfg["grasp_samples"], max_attempts=cfg["max_attempts"],
                             log_rate=cfg["log_rate"],
                             scene=trial_scene_config(cfg["density"], job.obj.mass, job.physics))
    obj = job.obj
    metadata = {"trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "source": obj.source,
                "method": job.method, "seed": job.seed, "params": {"grasp": cfg, "render": params["render"]}}
    with TrialLogger(Path(job.log_path), metadata) as log:
        result = run_trial(_geometry(obj), np.asarray(obj.mesh.vertices), obj.parts, job.method,
                           np.random.default_rng(job.seed), settings, perceive or _perceive(RenderSettings.from_params(params)),
                           _estimator(job.method, cfg["optim_iterations"]), _point_planner(job.method), log)
    return {
        "trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "seed": job.seed,
        "method": job.method, "success": result.success, "failure_stage": result.failure_stage,
        "plan_ms": result.plan_ms, "log": job.log_path, "estimate_ms": result.estimate_ms, "wall_s": result.wall_s,
        "candidates": result.candidates, "observed_points": result.observed_points, "source": obj.source,
    }


# --------------------------------------------------------------------------- driver


def trial_jobs(objects: Sequence[Any], methods: Sequence[str], trials: int, seed: int, log_dir: Path) -> list[TrialJob]:
    """Every (object, trial, method) job. ``objects`` may hold several instances of one
    (set, name): trial k uses instance k mod n. Placements are seeded per (set, name, k)
    alone, so every method meets the same placement and instance."""
    groups: dict[tuple[str, str], list[Any]] = {}
    for obj in objects:
        groups.setdefault((obj.set, obj.name), []).append(obj)
    jobs = []
    for (set_name, name), instances in groups.items():
        for k in range(trials):
            obj = instances[k % len(instances)]
            placement_seed = int(rng_for(seed, "grasp-placement", set_name, name, k).integers(2**31))
            for method in methods:
                if method == "gt" and not obj.parts:
                    continue  # a mesh has no true parts to plan on
                trial_id = f"{set_name}-{name}-{method}-{k:03d}"
                log = path_inside(log_dir, f"{trial_id}.mcap", "trial log")  # never outside logs/
                jobs.append(TrialJob(trial_id, obj, method, placement_seed, str(log)))
    return jobs


def _placement_key(job: TrialJob) -> tuple:
    """Jobs with one key meet the same scene up to the moment of perception."""
    return (job.obj.set, job.obj.source, job.seed, job.physics)


def _run_group(group: tuple[list[TrialJob], dict[str, Any]]) -> list[dict[str, Any]]:
    """The jobs of one placement, one after the other, perceiving the scene once: the scene,
    the camera and the perception's own random stream are the same for every method up to
    then, so the shared cloud is the one each would have rendered."""
    from dsq.render.settings import RenderSettings

    jobs, params = group
    perceive, seen = _perceive(RenderSettings.from_params(params)), []

    def shared(scene: Any, camera: np.ndarray, rng: np.random.Generator) -> Any:
        if not seen:
            seen.append(perceive(scene, camera, rng))
        return seen[0]

    return [_run_job(job, params, shared) for job in jobs]


def run_jobs(jobs: list[TrialJob], params: dict[str, Any], models_dir: Path, progress: bool = False) -> list[dict]:
    """Run every job (on ``grasp.workers`` workers of the ``cluster`` backend), the jobs of
    one placement together in one worker (:func:`_run_group`); rows in job order."""
    groups: dict[tuple, list[int]] = {}
    for i, job in enumerate(jobs):
        groups.setdefault(_placement_key(job), []).append(i)
    ordered = list(groups.values())
    results = run_in_workers(_run_group, [([jobs[i] for i in idx], params) for idx in ordered],
                             params["grasp"]["workers"], _init_worker, (str(models_dir),), progress, "grasp",
                             Backend.from_params(params))
    rows: list[dict] = [{}] * len(jobs)
    for idx, group_rows in zip(ordered, results):
        for i, row in zip(idx, group_rows):
            rows[i] = row
    return rows


#: Methods reported as diagnostics, outside the headline comparison (``raw`` needs both
#: contacts observed, which one view almost never gives).
DIAGNOSTIC_METHODS = ("raw",)


def _rate(sel: Sequence[dict[str, Any]]) -> dict[str, Any]:
    k = sum(bool(r["success"]) for r in sel)
    low, high = wilson_interval(k, len(sel))
    return {"successes": k, "trials": len(sel), "rate": k / len(sel), "wilson_low": low, "wilson_high": high}


#: The columns of comparisons.csv: the set, then a PairedComparison's fields.
COMPARISON_COLUMNS: tuple[str, ...] = ("set", *PairedComparison.__dataclass_fields__)


def summarise_trials(rows: Sequence[dict[str, Any]], methods: Sequence[str]
                     ) -> tuple[list[dict], list[dict], dict, list[dict]]:
    """Per (set, object, method) successes with Wilson 95 % intervals (object ``all`` per
    set), failure-stage counts per (set, method), the headline per set and method, and
    McNemar's exact test of ``sdsfn`` against every other method per set."""
    sets = list(dict.fromkeys(r["set"] for r in rows))
    per_object, failures, comparisons = [], [], []
    headline: dict[str, Any] = {}
    for set_name in sets:
        in_set = [r for r in rows if r["set"] == set_name]
        objects = list(dict.fromkeys(r["object"] for r in in_set))
        for obj in objects + ["all"]:
            for m in methods:
                sel = [r for r in in_set if r["method"] == m and (obj == "all" or r["object"] == obj)]
                if sel:
                    per_object.append({"set": set_name, "object": obj, "method": m, **_rate(sel)})
        headline[set_name] = {}
        for m in methods:
            sel = [r for r in in_set if r["method"] == m]
            if not sel:
                continue
            counts = {stage: sum(r["failure_stage"] == stage for r in sel) for stage in FAILURE_STAGES}
            failures.append({"set": set_name, "method": m, "trials": len(sel), **counts})
            rate = _rate(sel)
            headline[set_name][m] = {
                "success_rate": rate["rate"], "successes": rate["successes"], "trials": rate["trials"],
                "wilson_95": [rate["wilson_low"], rate["wilson_high"]], "failures": counts,
                "diagnostic": m in DIAGNOSTIC_METHODS,
                "plan_ms_median": float(np.median([r["plan_ms"] for r in sel])),
                "trial_wall_s_median": float(np.median([r["wall_s"] for r in sel])),
            }
        if "sdsfn" in headline[set_name]:
            for m in methods:
                if m != "sdsfn" and m in headline[set_name]:
                    comparisons.append({"set": set_name, **paired_comparison(in_set, "sdsfn", m).to_json()})
    return per_object, failures, headline, comparisons


#: Mesh sets that installed packages ship, by the name a ``grasp.mesh_sets`` entry gives.
BUILTIN_MESH_SETS = ("household",)


def _mesh_sets(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """``grasp.mesh_sets``: a list of ``{builtin: household}`` or ``{folder: path, scale:
    number > 0, name: optional}``."""
    from dsq.config import ParamError

    sets = cfg.get("mesh_sets") or []
    shape = f"{{builtin: {'|'.join(BUILTIN_MESH_SETS)}}} or {{folder: path, scale: number > 0}}"
    if not isinstance(sets, list):
        raise ParamError(f"params: 'grasp.mesh_sets' must be a list of {shape}, got {sets!r}")
    for i, entry in enumerate(sets):
        if isinstance(entry, dict) and set(entry) == {"builtin"}:
            ok = entry["builtin"] in BUILTIN_MESH_SETS
        else:
            scale = entry.get("scale", 1.0) if isinstance(entry, dict) else None
            ok = isinstance(entry, dict) and isinstance(entry.get("folder"), str) and \
                isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0
        if not ok:
            raise ParamError(f"params: 'grasp.mesh_sets[{i}]' must be {shape}, got {entry!r}")
        if "name" in entry:  # it names trial ids and log files: a plain name only
            from dsq.atomic import OutputError, check_plain_name

            try:
                check_plain_name(entry["name"], f"params: 'grasp.mesh_sets[{i}].name'")
            except OutputError as exc:
                raise ParamError(str(exc)) from None
    return sets


def trial_objects(params: dict[str, Any], root: Path = Path(".")) -> list[Any]:
    """Every trial object of the params: ``grasp.instances_per_object`` instances of each
    ``grasp.objects`` entry, then the ``grasp.mesh_sets`` (in order)."""
    from dsq.sim.household import household_set
    from dsq.sim.trial_objects import load_mesh_set, thesis_instances

    cfg = params["grasp"]
    objects = list(thesis_instances(cfg["objects"], params["seed"], cfg["instances_per_object"]))
    for entry in _mesh_sets(cfg):
        if "builtin" in entry:
            objects += household_set(entry["builtin"])
        else:
            objects += load_mesh_set(root / entry["folder"], float(entry.get("scale", 1.0)), entry.get("name"))
    return objects


def run_grasp_stage(params: dict[str, Any], models_dir: Path, out_dir: Path, root: Path = Path("."),
                    progress: bool = False) -> dict[str, Any]:
    """Run stage ``grasp``: write ``out_dir``/{trials.parquet, summary.csv, failures.csv,
    comparisons.csv, metrics.json, success.png, trial.png, logs/} and return the metrics."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from dsq.atomic import (
        atomic_dir,
        atomic_file,
        check_output_dir,
        claim_results_dir,
        open_results_dir,
        write_json,
    )
    from dsq.environment import package_versions
    from dsq.eval.tables import write_csv
    from dsq.hardware import describe
    from dsq.nets.model_file import load_payload
    from dsq.sim.grasp_figures import pick_trial, success_bars, trial_figure
    from dsq.sim.trial_log import read_trial_log

    validate(params, FIELDS)
    Backend.from_params(params).check()  # backend ray without Ray: one line, before any work
    cfg = params["grasp"]
    _mesh_sets(cfg)
    claim_results_dir(out_dir)  # a user's folder is refused before any work
    check_output_dir(out_dir / "logs", "grasp")
    if any(m in ("sdsfn", "optim") for m in cfg["methods"]):
        for name, kind in (("seg.pt", "segmentation"), ("fit.pt", "fitting")):
            load_payload(models_dir / name, kind)
    started = time.perf_counter()
    objects = trial_objects(params, root)
    open_results_dir(out_dir)
    with atomic_dir(out_dir / "logs", "grasp") as logs:
        jobs = trial_jobs(objects, cfg["methods"], cfg["trials_per_object"], params["seed"], logs)
        rows = run_jobs(jobs, params, models_dir, progress)
        final = out_dir / "logs"
        for r in rows:
            r["log"] = str(final / Path(r["log"]).name)
        for stray in logs.glob(".*.mcap.*.tmp"):  # half a log, from a Ray worker lost mid-trial (retried)
            stray.unlink()
    per_object, failures, headline, comparisons = summarise_trials(rows, cfg["methods"])
    with atomic_file(out_dir / "trials.parquet") as tmp:
        pq.write_table(pa.Table.from_pylist(rows), tmp, compression="zstd")
    write_csv(per_object, out_dir / "summary.csv")
    write_csv(failures, out_dir / "failures.csv")
    # No sdsfn among the methods (or nothing beside it): a header line, no comparisons.
    write_csv(comparisons, out_dir / "comparisons.csv", columns=COMPARISON_COLUMNS)
    success_bars(per_object, cfg["methods"], out_dir / "success.png")
    shown = pick_trial(rows)
    if shown is not None:
        trial_figure(read_trial_log(shown["log"]), out_dir / "trial.png",
                     f"{shown['object']} ({shown['method']}), trial {shown['trial_id']}")
    metrics = {
        "sets": headline,
        "comparisons": comparisons,
        "instances": {f"{o.set}/{o.source}": {"object": o.name, "class": o.cls, "set": o.set,
                                               "extents_m": [round(float(v), 4) for v in o.extents],
                                               "mass_kg": None if o.mass is None else round(float(o.mass), 4)}
                      for o in objects},
        "trials": len(rows),
        "seconds": time.perf_counter() - started,
        "workers": cfg["workers"],
        "hardware": describe(),
        "environment": package_versions(),
        "profile": params.get("profile", ""),
    }
    write_json(metrics, out_dir / "metrics.json")
    return metrics
