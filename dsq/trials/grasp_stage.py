"""Stage ``grasp``: simulated pick-and-place trials of every trial object with every method
(the thesis's Table 4.3), one MCAP log per trial.

The Table 4.3 objects are drawn at trial time at their YCB sizes and masses
(:func:`dsq.trials.trial_objects.thesis_instances`, ``grasp.instances_per_object`` each);
trial k of an object uses instance k mod n, so each instance meets several placements.
Every (set, object, trial index) gets one placement seed, shared by all methods, so the
methods meet the same placements and their outcomes are paired (McNemar's exact test,
:mod:`dsq.trials.trial_stats`). ``grasp.mesh_sets`` adds sets of meshes no one here made: the
``household`` set shipped with installed packages (:mod:`dsq.trials.household`) or a folder.
Trials are spread over ``grasp.workers`` workers (one torch thread each; spawned processes, or
Ray tasks with ``cluster.backend: ray``, :mod:`dsq.workers`); each worker process loads the
models once and builds each instance's collision geometry once.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from dsq import params_schema
from dsq.atomic import path_inside
from dsq.config import Field, validate
from dsq.estimate.methods import ESTIMATORS, CloudEstimates, EstimateSettings
from dsq.estimate.table import TablePlane
from dsq.grasp.planner import DEFAULT_RANKING
from dsq.methods import HEADLINE, METHODS, table_methods
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for
from dsq.trials.engine_agreement import mujoco_verdict, replay_trial, summarise_agreement
from dsq.trials.sensitivity import (
    SENSITIVITY_COLUMNS,
    SensitivitySettings,
    sensitivity_jobs,
    summarise_sensitivity,
)
from dsq.trials.trial import FAILURE_STAGES, TrialSettings, trial_scene_config
from dsq.trials.trial_stats import PairedComparison, paired_comparison, wilson_interval
from dsq.workers import Backend, run_in_workers

FIELDS: list[Field] = params_schema.GRASP


@dataclass(frozen=True)
class GraspSettings:
    """The ``grasp`` section, the methods' ``estimate`` settings, the cameras' ``render``
    settings and the seed (``mesh_sets``: the checked entries, :func:`params_schema.check_mesh_sets`;
    ``sensitivity``: the optional physics sweep, :mod:`dsq.trials.sensitivity`)."""

    objects: tuple[str, ...]
    trials_per_object: int
    instances_per_object: int
    methods: tuple[str, ...]
    camera: str
    workers: int
    grasp_samples: int
    max_attempts: int
    density: float
    log_rate: float
    estimate: EstimateSettings
    render: RenderSettings
    seed: int
    mesh_sets: tuple[Any, ...] = ()
    sensitivity: SensitivitySettings = SensitivitySettings()
    ranking: str = DEFAULT_RANKING
    standoff_mm: float = 0.0
    observed_points: bool = False

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "GraspSettings":
        """Validate the stage's fields of ``params`` and build its settings."""
        validate(dict(params), FIELDS)
        sets = tuple(params_schema.check_mesh_sets(params))
        settings = params_schema.build_settings(cls, params, "grasp", estimate=EstimateSettings.from_params(params),
                                                render=RenderSettings.from_params(params),
                                                seed=params_schema.seed_of(params), mesh_sets=sets,
                                                sensitivity=SensitivitySettings())
        params_schema.check_grasp_methods(settings.methods, table_methods("trials"))
        return dataclasses.replace(settings, sensitivity=SensitivitySettings.from_params(params, settings.methods))

    def trial(self, mass: float | None, physics: Any = None) -> TrialSettings:
        """The settings of one trial of an object of ``mass`` (kg; None: by density)."""
        return TrialSettings(camera=self.camera, grasp_samples=self.grasp_samples, max_attempts=self.max_attempts,
                             log_rate=self.log_rate, scene=trial_scene_config(self.density, mass, physics),
                             ranking=self.ranking, standoff=self.standoff_mm / 1000.0,
                             observed_points=self.observed_points)

    def record(self) -> dict[str, Any]:
        """The settings as plain values, for the trial logs' metadata."""
        out = dataclasses.asdict(self)
        out["render"]["intrinsics"] = dataclasses.asdict(self.render.intrinsics)
        return out


@dataclass
class TrialJob:
    """One trial to run: its id, object (a :class:`dsq.trials.trial_objects.TrialObject`),
    method, placement seed, where its log goes, and its ``physics``
    (:class:`dsq.sim.physics.TrialPhysics`; None: the sourced defaults, which the main table
    always uses; the sensitivity sweep and the physics benchmark set it); ``replay``: whether
    the executed grasp is replayed in Bullet (:mod:`dsq.trials.engine_agreement`);
    ``timestep``: MuJoCo's step (s), None: the scene's own (``benchmarks.trial_step`` sets it
    to see how far outcomes hang on the step)."""

    trial_id: str
    obj: Any
    method: str
    seed: int
    log_path: str
    physics: Any = None
    replay: bool = True
    timestep: float | None = None


# --------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {}


def _init_worker(models_dir: str, seed: int, threads: int) -> None:
    import torch

    torch.set_num_threads(threads)
    _STATE.update(models_dir=models_dir, seed=seed, geometry={}, recogniser=None)


def _recogniser() -> Any:
    if _STATE["recogniser"] is None:
        from dsq.estimate.recognition import Recogniser

        _STATE["recogniser"] = Recogniser.load(_STATE["models_dir"], "cpu", _STATE["seed"])
    return _STATE["recogniser"]


def object_geometry(obj: Any) -> Any:
    """The collision geometry (:class:`dsq.sim.collision.ObjectGeometry`, object frame) the
    trials give ``obj`` (a :class:`dsq.trials.trial_objects.TrialObject`): its true parts'
    primitives, or its mesh's convex pieces."""
    from dsq.sim.collision import geometry_from_mesh, geometry_from_parts

    return geometry_from_parts(obj.parts) if obj.parts else geometry_from_mesh(obj.mesh, obj.pieces)


def _geometry(obj: Any) -> Any:
    cache, key = _STATE["geometry"], (obj.set, obj.source)  # one geometry per instance
    if key not in cache:
        cache[key] = object_geometry(obj)
    return cache[key]


def _estimator(method: str, settings: EstimateSettings) -> Any:
    """The trial's estimator of an ``estimate`` method (None for the others): the method's
    estimator of :mod:`dsq.estimate.methods` on the observed cloud, world frame."""
    if method not in ESTIMATORS:
        return None
    needs_networks = "networks" in METHODS[method].needs

    def estimate(points: np.ndarray, table_point: np.ndarray, table_normal: np.ndarray,
                 viewpoint: np.ndarray) -> list:
        recogniser = _recogniser() if needs_networks else None
        normal = np.asarray(table_normal, dtype=np.float64)
        table = TablePlane(normal, -float(normal @ np.asarray(table_point, dtype=np.float64)))
        return CloudEstimates(points, viewpoint, settings, recogniser, "grasp", table=table).estimate(method)

    return estimate


def _perceive(settings: RenderSettings) -> Any:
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


def _run_job(job: TrialJob, settings: GraspSettings, perceive: Any = None) -> dict[str, Any]:
    from dsq.trial_log import TrialLogger
    from dsq.trials.trial import run_trial

    obj = job.obj
    metadata = {"trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "source": obj.source,
                "method": job.method, "seed": job.seed, "params": settings.record()}
    trial = settings.trial(obj.mass, job.physics)
    if job.timestep is not None:
        trial = dataclasses.replace(trial, scene=dataclasses.replace(trial.scene, timestep=job.timestep))
    with TrialLogger(Path(job.log_path), metadata) as log:
        result = run_trial(_geometry(obj), np.asarray(obj.mesh.vertices), obj.parts, job.method,
                           rng_for(job.seed), trial, perceive or _perceive(settings.render),
                           _estimator(job.method, settings.estimate), log)
    verdict = mujoco_verdict(result.success, result.failure_stage)
    bullet = None
    if job.replay and verdict is not None and result.chosen is not None:
        bullet = replay_trial(_geometry(obj), trial, result.settled_pose, result.chosen)
    return {
        "trial_id": job.trial_id, "object": obj.name, "class": obj.cls, "set": obj.set, "seed": job.seed,
        "method": job.method, "success": result.success, "failure_stage": result.failure_stage,
        "plan_ms": result.plan_ms, "log": job.log_path, "estimate_ms": result.estimate_ms, "wall_s": result.wall_s,
        "candidates": result.candidates, "observed_points": result.observed_points, "source": obj.source,
        "mujoco_verdict": verdict, "bullet_verdict": bullet,
        # Where the object came to rest (world, row-major 4 × 4): a replay needs no re-settling.
        "settled_pose": np.asarray(result.settled_pose, dtype=np.float64).reshape(16).tolist(),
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
                if METHODS[method].kind == "truth" and not obj.parts:
                    continue  # a mesh has no true parts to plan on
                trial_id = f"{set_name}-{name}-{method}-{k:03d}"
                log = path_inside(log_dir, f"{trial_id}.mcap", "trial log")  # never outside logs/
                jobs.append(TrialJob(trial_id, obj, method, placement_seed, str(log)))
    return jobs


def _placement_key(job: TrialJob) -> tuple:
    """Jobs with one key meet the same scene up to the moment of perception."""
    return (job.obj.set, job.obj.source, job.seed, job.physics, job.timestep)


def _run_group(group: tuple[list[TrialJob], GraspSettings]) -> list[dict[str, Any]]:
    """The jobs of one placement, one after the other, perceiving the scene once: the scene,
    the camera and the perception's own random stream are the same for every method up to
    then, so the shared cloud is the one each would have rendered."""
    jobs, settings = group
    perceive, seen = _perceive(settings.render), []

    def shared(scene: Any, camera: np.ndarray, rng: np.random.Generator) -> Any:
        if not seen:
            seen.append(perceive(scene, camera, rng))
        return seen[0]

    return [_run_job(job, settings, shared) for job in jobs]


def run_jobs(jobs: list[TrialJob], settings: GraspSettings, backend: Backend, models_dir: Path,
             progress: bool = False) -> list[dict]:
    """Run every job (on ``settings.workers`` workers of ``backend``), the jobs of one
    placement together in one worker (:func:`_run_group`); rows in job order."""
    groups: dict[tuple, list[int]] = {}
    for i, job in enumerate(jobs):
        groups.setdefault(_placement_key(job), []).append(i)
    ordered = list(groups.values())
    results = run_in_workers(_run_group, [([jobs[i] for i in idx], settings) for idx in ordered],
                             settings.workers, _init_worker, (str(models_dir), settings.seed), progress, "grasp",
                             backend)
    rows: list[dict] = [{}] * len(jobs)
    for idx, group_rows in zip(ordered, results):
        for i, row in zip(idx, group_rows):
            rows[i] = row
    return rows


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
    McNemar's exact test of the headline method (:data:`dsq.methods.HEADLINE`) against every
    other method per set."""
    best = HEADLINE["trials"]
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
                "diagnostic": METHODS[m].diagnostic,
                "plan_ms_median": float(np.median([r["plan_ms"] for r in sel])),
                "trial_wall_s_median": float(np.median([r["wall_s"] for r in sel])),
            }
        if best in headline[set_name]:
            for m in methods:
                if m != best and m in headline[set_name]:
                    comparisons.append({"set": set_name, **paired_comparison(in_set, best, m).to_json()})
    return per_object, failures, headline, comparisons


def trial_objects(settings: GraspSettings, root: Path = Path(".")) -> list[Any]:
    """Every trial object: ``instances_per_object`` instances of each of ``objects``, then
    the ``mesh_sets`` (in order)."""
    from dsq.trials.household import household_set
    from dsq.trials.trial_objects import load_mesh_set, thesis_instances

    objects = list(thesis_instances(list(settings.objects), settings.seed, settings.instances_per_object))
    for entry in settings.mesh_sets:
        if "builtin" in entry:
            objects += household_set(entry["builtin"])
        else:
            objects += load_mesh_set(root / entry["folder"], float(entry.get("scale", 1.0)), entry.get("name"))
    return objects


#: How far (m) below the table top a dropped object's origin may end before it counts as fallen off.
_FELL_BELOW = 0.02


def check_mesh_objects(objects: Sequence[Any], settings: GraspSettings) -> None:
    """Refuse, before any trial, a mesh-set object (one without true parts) that a trial cannot
    use, with :class:`~dsq.trials.trial_objects.TrialObjectError` (one line naming its file): a
    mesh with no positive volume (its mass, ``grasp.density`` × volume, would not be positive:
    inverted faces) or one that, dropped as a trial drops it, does not come to rest on the table
    within 8 s (it rolls or slides off, or keeps moving)."""
    from dsq.sim.collision import geometry_from_mesh
    from dsq.sim.scene import build_scene, set_object_pose, settle
    from dsq.trials.trial import placement
    from dsq.trials.trial_objects import TrialObjectError

    for obj in objects:
        if obj.parts:
            continue  # a procedural instance: a solid by construction, settled in every test
        where = f"mesh set '{obj.set}', {obj.source}"
        if not obj.mesh.is_volume or obj.mesh.volume <= 0:
            raise TrialObjectError(f"{where}: the mesh encloses no positive volume (faces inverted?), so its mass "
                                   f"would not be positive")
        trial = settings.trial(obj.mass)
        drop = placement(rng_for(settings.seed, "settle-check", obj.set, obj.source), trial, np.asarray(obj.mesh.vertices))
        scene = build_scene(geometry_from_mesh(obj.mesh, obj.pieces), trial.scene, drop)
        set_object_pose(scene, drop)
        rest = settle(scene, max_time=8.0)
        half = np.asarray(trial.scene.table_half)
        on_table = (rest.pose[2, 3] > trial.scene.table_top - _FELL_BELOW
                    and np.all(np.abs(rest.pose[:2, 3] - np.asarray(trial.scene.table_center)) <= half))
        if not (rest.settled and on_table):
            raise TrialObjectError(f"{where}: dropped on the table, it does not come to rest there within 8 s "
                                   f"({'it falls off' if not on_table else 'it keeps moving'}); check its scale and shape")


def run_grasp_stage(params: dict[str, Any], models_dir: Path, out_dir: Path, root: Path = Path("."),
                    progress: bool = False) -> dict[str, Any]:
    """Run stage ``grasp``: write ``out_dir``/{trials.parquet, summary.csv, failures.csv,
    comparisons.csv, sensitivity.csv, metrics.json, logs/} and return the metrics (the
    figures are the report stage's). The physics sweep's trials (``grasp.sensitivity``) run
    beside the main table's and appear only in ``sensitivity.csv`` and the metrics."""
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
    from dsq.environment import run_record
    from dsq.nets.model_file import check_model_files
    from dsq.tables import write_csv

    settings = GraspSettings.from_params(params)
    backend = Backend.from_params(params)
    backend.check()  # backend ray without Ray: one line, before any work
    claim_results_dir(out_dir)  # a user's folder is refused before any work
    check_output_dir(out_dir / "logs", "grasp")
    if any("networks" in METHODS[m].needs for m in settings.methods):
        check_model_files(models_dir)
    started = time.perf_counter()
    objects = trial_objects(settings, root)
    check_mesh_objects(objects, settings)  # a mesh that cannot rest on the table: one line, nothing written
    open_results_dir(out_dir)
    with atomic_dir(out_dir / "logs", "grasp") as logs:
        jobs = trial_jobs(objects, settings.methods, settings.trials_per_object, settings.seed, logs)
        sweep = sensitivity_jobs(jobs, settings.sensitivity, logs) if settings.sensitivity.active else []
        every = run_jobs(jobs + sweep, settings, backend, models_dir, progress)
        rows, sweep_rows = every[: len(jobs)], every[len(jobs):]
        final = out_dir / "logs"
        for r in every:
            r["log"] = str(final / Path(r["log"]).name)
        for stray in logs.glob(".*.mcap.*.tmp"):  # half a log, from a Ray worker lost mid-trial (retried)
            stray.unlink()
    per_object, failures, headline, comparisons = summarise_trials(rows, settings.methods)
    with atomic_file(out_dir / "trials.parquet") as tmp:
        pq.write_table(pa.Table.from_pylist(rows), tmp, compression="zstd")
    write_csv(per_object, out_dir / "summary.csv")
    write_csv(failures, out_dir / "failures.csv")
    # No headline method among the methods (or nothing beside it): a header line, no comparisons.
    write_csv(comparisons, out_dir / "comparisons.csv", columns=COMPARISON_COLUMNS)
    sensitivity = summarise_sensitivity(rows, sweep_rows, settings.sensitivity) if sweep_rows else []
    write_csv(sensitivity, out_dir / "sensitivity.csv", columns=SENSITIVITY_COLUMNS)
    metrics = {
        "sets": headline,
        "comparisons": comparisons,
        "headline_method": HEADLINE["trials"],
        "instances": {f"{o.set}/{o.source}": {"object": o.name, "class": o.cls, "set": o.set,
                                               "extents_m": [round(float(v), 4) for v in o.extents],
                                               "mass_kg": None if o.mass is None else round(float(o.mass), 4)}
                      for o in objects},
        "trials": len(rows),
        "engine_agreement": summarise_agreement(rows),
        "sensitivity": sensitivity,
        "sensitivity_trials": len(sweep_rows),
        **run_record(started, settings.workers, params_schema.profile_of(params)),
    }
    write_json(metrics, out_dir / "metrics.json")
    return metrics
