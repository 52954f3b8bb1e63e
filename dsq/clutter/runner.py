"""Scenes × methods over workers: which objects each scene gets, its layout, the loop of every
method on the same settled scene, one MCAP log per (scene, method).

**Settings.** :class:`BenchmarkSettings`, built from the params' ``clear_table`` section and
the top-level ``seed`` (:meth:`BenchmarkSettings.from_params`; stage ``clear_table`` and
``benchmarks/clear_table.py`` both build it there).

**Objects.** Scene ``index`` of a layout draws :attr:`BenchmarkSettings.objects` distinct
objects from the pool of its ``sets`` (:func:`pool`): the Table 4.3 objects
(:data:`dsq.trials.trial_objects.THESIS_OBJECTS`, each as one of ``instances`` YCB-sized
instances, :func:`dsq.trials.trial_objects.thesis_instance`) and the household set
(:data:`dsq.trials.household.HOUSEHOLD_MESHES`), with ``rng_for(seed, "clutter-objects",
layout, index)``. Objects are built in the driver, once each (:func:`pool_object`), and sent
with the jobs.

**Jobs.** One job per scene: the worker builds the scene, lays it out with
``rng_for(scene seed, "clutter-layout")``, saves its state, and for each method restores that
state exactly (:meth:`dsq.clutter.scene.ClutterScene.restore`) and clears the table
(:func:`dsq.clutter.rounds.clear_table`), so the methods' scenes are identical up to their
first grasp and the outcomes are paired. The workers (:func:`dsq.workers.run_in_workers`:
spawned processes, or this process for one worker; one torch thread each, so the records
do not depend on the worker count) load the recogniser once, on first use, and build each
object's collision geometry once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from dsq import params_schema
from dsq.atomic import path_inside
from dsq.config import ParamError, validate
from dsq.params_schema import from_key
from dsq.seeding import rng_for

__all__ = [
    "FIELDS",
    "POOL_SETS",
    "BenchmarkSettings",
    "SceneJob",
    "clutter_object",
    "log_name",
    "pool",
    "pool_object",
    "run_benchmark",
    "round_settings",
    "run_scene_job",
    "scene_draws",
    "scene_jobs",
]


#: The params fields of the benchmark (stage ``clear_table``).
FIELDS = params_schema.CLEAR_TABLE
#: The object sets of the pool, in pool order: the Table 4.3 objects, the household meshes.
POOL_SETS: tuple[str, ...] = ("thesis", "household")


@dataclass(frozen=True)
class BenchmarkSettings:
    """What the benchmark runs (the params' ``clear_table`` section, docs/clear_table.md):
    ``scenes`` per layout of ``layouts``, ``methods``, ``objects`` per scene drawn from the
    pool of ``sets`` (:func:`pool`), ``instances`` per Table 4.3 object, on ``workers``, from
    ``seed``; the trials' ``grasp_samples`` and ``max_attempts``; ``max_rounds`` and
    ``max_failures`` of the loop; the planners' ``ranking``. Not params: ``models_dir``, the networks' folder, and
    ``log_dir``, the MCAP folder (None: no logs)."""

    scenes: int
    layouts: tuple[str, ...]
    methods: tuple[str, ...]
    objects: int
    sets: tuple[str, ...]
    instances: int
    workers: int
    grasp_samples: int
    max_attempts: int
    max_rounds: int
    max_failures: int
    seed: int = from_key("seed")
    #: The planners' ranking (:data:`dsq.grasp.planner.RANKINGS`), the optional key
    #: ``clear_table.ranking``; absent, the library's default.
    ranking: str = params_schema.DEFAULT_PLANNER_RANKING
    models_dir: str = "dsq/weights"
    log_dir: str | None = None

    @classmethod
    def from_params(cls, params: Mapping[str, Any], models_dir: str | Path = "dsq/weights",
                    log_dir: str | Path | None = None) -> "BenchmarkSettings":
        """Validate the ``clear_table`` fields and the seed of ``params`` (:class:`ParamError`,
        one line) and build the settings; ``objects`` may not exceed the pool of ``sets``."""
        validate(dict(params), FIELDS)
        settings = params_schema.build_settings(cls, params, "clear_table", models_dir=str(models_dir),
                                                log_dir=None if log_dir is None else str(log_dir))
        available = len(pool(settings.sets))
        if settings.objects > available:
            raise ParamError(f"params: 'clear_table.objects' = {settings.objects} is more than the {available} "
                             f"objects of clear_table.sets {list(settings.sets)}")
        return settings

    def record(self) -> dict[str, Any]:
        """The params' part of the settings as plain values (the logs' metadata, the metrics):
        no paths, so a log's bytes do not depend on where it was written."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
                if k not in ("models_dir", "log_dir")}


def pool(sets: Sequence[str] = POOL_SETS) -> list[tuple[str, str]]:
    """The objects a scene draws from: (``"thesis"``, name) for each Table 4.3 object, then
    (``"household"``, name) for each household mesh, of the ``sets`` among them (always in
    this order, whatever the order of ``sets``)."""
    from dsq.trials.household import HOUSEHOLD_MESHES
    from dsq.trials.trial_objects import THESIS_OBJECTS

    every = [("thesis", n) for n in THESIS_OBJECTS] + [("household", e.name) for e in HOUSEHOLD_MESHES]
    return [entry for entry in every if entry[0] in sets]


def log_name(layout: str, index: int, method: str) -> str:
    """The MCAP file name of one scene and method: ``<layout>-<index:03d>-<method>.mcap``."""
    return f"{layout}-{index:03d}-{method}.mcap"


_POOL_CACHE: dict[tuple[str, str, int, int], Any] = {}


def pool_object(set_name: str, name: str, instance: int, seed: int) -> Any:
    """The :class:`dsq.trials.trial_objects.TrialObject` of a pool entry (instance
    ``instance`` of a Table 4.3 object, or the household mesh), built once per process."""
    key = (set_name, name, int(instance) if set_name == "thesis" else 0, int(seed) if set_name == "thesis" else 0)
    if key not in _POOL_CACHE:
        if set_name == "thesis":
            from dsq.trials.trial_objects import thesis_instance

            _POOL_CACHE[key] = thesis_instance(name, int(instance), int(seed))
        else:
            from dsq.trials.household import household_set

            (_POOL_CACHE[key],) = household_set("household", names=[name])
    return _POOL_CACHE[key]


@dataclass
class SceneJob:
    """One scene: its ``layout``, ``index``, scene ``seed``, the ``methods`` to run on it, its
    ``objects`` (:class:`~dsq.trials.trial_objects.TrialObject`) and the benchmark's
    ``settings``."""

    layout: str
    index: int
    seed: int
    methods: tuple[str, ...]
    objects: list[Any]
    settings: BenchmarkSettings


def scene_draws(settings: BenchmarkSettings) -> list[tuple[str, int, int, list[tuple[str, str, int]]]]:
    """Every scene's ``(layout, index, scene seed, objects)``, the objects as (set, name,
    instance) pool entries (module docstring); layouts in order, scenes by index."""
    entries = pool(settings.sets)
    draws = []
    for layout in settings.layouts:
        for index in range(settings.scenes):
            rng = rng_for(settings.seed, "clutter-objects", layout, index)
            picks = rng.choice(len(entries), size=min(settings.objects, len(entries)), replace=False)
            instances = rng.integers(settings.instances, size=len(picks))
            objects = [(*entries[int(p)], int(k) if entries[int(p)][0] == "thesis" else 0)
                       for p, k in zip(picks, instances)]
            seed = int(rng_for(settings.seed, "clutter-scene", layout, index).integers(2**31))
            draws.append((layout, index, seed, objects))
    return draws


def scene_jobs(settings: BenchmarkSettings) -> list[SceneJob]:
    """Every scene's job (:func:`scene_draws`, the objects built by :func:`pool_object`)."""
    return [SceneJob(layout, index, seed, tuple(settings.methods),
                     [pool_object(set_name, name, k, settings.seed) for set_name, name, k in objects], settings)
            for layout, index, seed, objects in scene_draws(settings)]


# --------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {"geometry": {}, "recogniser": None, "models_dir": "dsq/weights", "seed": 0}


def _init_worker(models_dir: str, seed: int, threads: int) -> None:
    """One torch thread whatever ``threads`` says: a worker alone in this process would get
    every core, and torch's reductions differ with the thread count, so one worker would not
    give the records two give (and two threads made the recognition far slower on a busy
    machine, docs/scene.md)."""
    import torch

    del threads
    torch.set_num_threads(1)
    _STATE.update(models_dir=models_dir, seed=seed, recogniser=None)


def _recogniser() -> Any:
    if _STATE["recogniser"] is None:
        from dsq.estimate.recognition import Recogniser

        _STATE["recogniser"] = Recogniser.load(_STATE["models_dir"], "cpu", _STATE["seed"])
    return _STATE["recogniser"]


def clutter_object(obj: Any) -> Any:
    """The :class:`dsq.clutter.scene.ClutterObject` of a trial object (its collision geometry
    built once per process, per shape: the instances of one Table 4.3 object differ from seed
    to seed under one name)."""
    import hashlib

    from dsq.clutter.scene import ClutterObject
    from dsq.sim.collision import geometry_from_mesh, geometry_from_parts

    vertices = np.ascontiguousarray(obj.mesh.vertices, dtype=np.float64)
    key = (obj.set, obj.source, float(obj.mass), hashlib.blake2b(vertices.tobytes(), digest_size=16).hexdigest())
    cache = _STATE["geometry"]
    if key not in cache:
        geometry = geometry_from_parts(obj.parts) if obj.parts else geometry_from_mesh(obj.mesh, obj.pieces)
        cache[key] = ClutterObject(obj.name, obj.set, obj.source, geometry, np.asarray(obj.mesh.vertices, dtype=np.float64),
                                   np.asarray(obj.mesh.faces, dtype=np.int64), list(obj.parts), obj.mass)
    return cache[key]


def round_settings(settings: BenchmarkSettings) -> Any:
    """The loop's :class:`dsq.clutter.rounds.RoundSettings` of the benchmark's settings."""
    from dsq.clutter.rounds import RoundSettings
    from dsq.sim.perception import DEFAULT_SETTINGS
    from dsq.trials.trial import TrialSettings, trial_scene_config

    trial = TrialSettings(camera="fixed", grasp_samples=settings.grasp_samples, max_attempts=settings.max_attempts,
                          log_rate=25.0, scene=trial_scene_config())
    return RoundSettings(trial, DEFAULT_SETTINGS, max_rounds=settings.max_rounds, max_failures=settings.max_failures)


def laid_out_scene(job: SceneJob) -> tuple[Any, Any]:
    """``job``'s scene with its objects laid out (packed, or piled and the box taken away), and
    the loop's :class:`dsq.clutter.rounds.RoundSettings` (:func:`round_settings`)."""
    from dsq.clutter.layouts import lay_out
    from dsq.clutter.scene import build_clutter_scene

    rounds = round_settings(job.settings)
    objects = [clutter_object(o) for o in job.objects]
    walls = rounds.layout.wall_box() if job.layout == "pile" else None
    scene = build_clutter_scene(objects, rounds.trial.scene, walls)
    lay_out(scene, job.layout, rng_for(job.seed, "clutter-layout"), rounds.layout)
    return scene, rounds


def run_scene_job(job: SceneJob) -> list[dict[str, Any]]:
    """Lay out ``job``'s scene and clear it with each of its methods (module docstring); the
    records (:meth:`dsq.clutter.rounds.SceneRecord.to_json`), in method order."""
    from dsq.clutter.planning import method_planner
    from dsq.clutter.rounds import clear_table

    scene, rounds = laid_out_scene(job)
    objects = list(scene.objects)
    saved = scene.snapshot()
    out = []
    for method in job.methods:
        scene.restore(saved)
        planner = method_planner(method, _recogniser, job.settings.grasp_samples, job.settings.ranking)
        log_dir = job.settings.log_dir
        if log_dir is None:
            record = clear_table(scene, planner, method, rounds, job.seed, job.layout, job.index)
        else:
            from dsq.trial_log import TrialLogger

            name = log_name(job.layout, job.index, method)
            metadata = {"trial_id": name.removesuffix(".mcap"), "object": "+".join(o.label for o in objects),
                        "class": "clutter", "set": job.layout, "method": method, "seed": job.seed,
                        "params": {"benchmark": "clear_table", **job.settings.record()}}
            with TrialLogger(path_inside(log_dir, name, "clear-table log"), metadata) as log:
                record = clear_table(scene, planner, method, rounds, job.seed, job.layout, job.index, log)
        out.append(record.to_json())
    return out


def run_benchmark(settings: BenchmarkSettings, progress: bool = False) -> list[dict[str, Any]]:
    """Every scene of ``settings`` with every method; the records in (layout, scene, method)
    order."""
    from dsq.workers import run_in_workers

    if settings.log_dir is not None:
        Path(settings.log_dir).mkdir(parents=True, exist_ok=True)
    jobs = scene_jobs(settings)
    results: Sequence[list[dict[str, Any]]] = run_in_workers(
        run_scene_job, jobs, settings.workers, _init_worker, (settings.models_dir, settings.seed), progress,
        "clear-table")
    return [record for group in results for record in group]
