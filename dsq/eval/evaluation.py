"""Stage ``evaluate``: every method on the same test samples, scored by voxel IoU against the
ground-truth mesh (the thesis's Tables 4.1 and 4.2, and the out-of-distribution tables).

The methods and their tables come from the registry (:mod:`dsq.methods`), their estimators
from :mod:`dsq.estimate.methods`: Table 4.1 covers the samples of the six primitive classes,
Table 4.2 those of all twelve, the out-of-distribution tables (free pose, tabletop) the meshes
no one here made (:mod:`dsq.eval.external`), with the table plane known to every method on
the tabletop. The visibility methods see the view from its stored camera
position (``EvalSample.camera``). A method's time is its own plus that of what it builds on
(SDSFN under its refinements, the segmentation under DSQNet and ICP, the view's evidence).

Work is spread over ``evaluate.workers`` workers (one torch thread each; spawned processes, or
Ray tasks with ``cluster.backend: ray``, :mod:`dsq.workers`): one job per sample for the
per-sample methods, and one job per chunk of ``evaluate.optim_batch`` primitive samples for
the optimisation baseline, whose starts and samples run as one torch batch (its ``time_ms``
is the chunk's time divided by its size). Timings are wall-clock inside a worker, with the
other workers busy alongside.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from dsq import params_schema
from dsq.config import Field, validate
from dsq.estimate.methods import BATCHED, CloudEstimates, EstimateSettings, estimate_batch
from dsq.estimate.optimisation import fitting_loss_cm2
from dsq.eval.samples import EvalSample
from dsq.methods import METHODS, OOD_TABLES, table_methods
from dsq.metrics.iou import iou_dsqs_mesh, voxel_iou
from dsq.objects.primitives import FAMILIES
from dsq.shape.primitive import DSQ, primitives_to_json
from dsq.workers import Backend, run_in_workers

#: Observed points used for every method's fitting loss (an even subset of the view).
LOSS_POINTS = 1024

FIELDS: list[Field] = params_schema.EVALUATE


@dataclass(frozen=True)
class ExternalSettings:
    """The out-of-distribution tables: ``views_per_mesh`` views of each of the first
    ``meshes`` external meshes (:data:`dsq.eval.external.EXTERNAL_MESHES`) per protocol."""

    views_per_mesh: int
    meshes: int = 40  # optional key: all of them when left out


@dataclass(frozen=True)
class EvaluateSettings:
    """The ``evaluate`` section, the methods' ``estimate`` settings, the synthesised classes
    (the tables' rows) and the seed."""

    views_per_object: int
    iou_resolution: int
    workers: int
    optim_batch: int
    external: ExternalSettings
    estimate: EstimateSettings
    classes: tuple[str, ...]
    seed: int

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "EvaluateSettings":
        """Validate the stage's fields of ``params`` (optional keys filled with their defaults)
        and build its settings."""
        params = params_schema.with_defaults(ExternalSettings, params, "evaluate.external")
        validate(params, FIELDS)
        return params_schema.build_settings(
            cls, params, "evaluate", estimate=EstimateSettings.from_params(params),
            classes=params_schema.build_settings(_Classes, params, "synth").classes, seed=params_schema.seed_of(params))


@dataclass(frozen=True)
class _Classes:
    classes: tuple[str, ...]


@dataclass
class Row:
    """One (sample, method) result; ``primitives`` is the DSQ JSON in the mesh frame."""

    sample_id: str
    object_id: str
    cls: str
    view: int
    method: str
    table: str
    primitives: str
    mesh: str
    iou: float
    time_ms: float
    fit_loss_cm2: float
    parts: int
    mesh_pose: str = ""

    def as_dict(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out["class"] = out.pop("cls")
        return out


def _context(sample: Any, settings: EvaluateSettings) -> CloudEstimates:
    return CloudEstimates(sample.points, sample.camera, settings.estimate, _STATE.get("recogniser"), "evaluate",
                          (sample.sample_id,), completer=_STATE.get("completer"))


def _row(sample: EvalSample, method: str, table: str, dsqs: list[DSQ], seconds: float, settings: EvaluateSettings,
         root: Path, context: CloudEstimates) -> Row:
    iou = iou_dsqs_mesh(dsqs, root / sample.mesh, settings.iou_resolution) if dsqs else 0.0
    return Row(sample.sample_id, sample.object_id, sample.cls, sample.view, method, table,
               primitives_to_json(dsqs), sample.mesh, float(iou), 1000.0 * seconds, _loss(context, dsqs), len(dsqs))


def _loss(context: CloudEstimates, dsqs: list[DSQ]) -> float:
    """The fitting loss (cm²) of ``dsqs`` on an even subset of the view's points."""
    if not dsqs:
        return float("nan")
    return fitting_loss_cm2(context.resampled(context.points, LOSS_POINTS, "loss"), dsqs)


# --------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {}


def _init_worker(models_dir: str, device: str, seed: int, threads: int) -> None:
    from dsq.completion.completer import Completer
    from dsq.estimate.recognition import Recogniser

    torch.set_num_threads(threads)
    _STATE["recogniser"] = Recogniser.load(models_dir, device, seed)
    _STATE["completer"] = Completer.load(Path(models_dir) / "complete.pt")


def iou_completion_mesh(completion: Any, mesh: Any, resolution: int) -> float:
    """Voxel IoU of a :class:`dsq.completion.ShapeCompletion` and a watertight ``mesh``, on the
    :mod:`dsq.metrics.iou` grid over both bounds (the completion's: its occupied cells)."""
    from dsq.metrics.iou import mesh_bounds, mesh_occupancy, voxel_grid

    lo_c, hi_c = completion.bounds()
    lo_m, hi_m = mesh_bounds(mesh)
    centres, _, _ = voxel_grid(np.minimum(lo_c, lo_m), np.maximum(hi_c, hi_m), resolution)
    return voxel_iou(completion.occupancy(centres), mesh_occupancy(mesh, centres))


def _sample_job(job: tuple[EvalSample, EvaluateSettings, str]) -> list[Row]:
    """The per-sample methods of one sample: those of Table 4.1 (primitive classes only) but
    the batched ones, then those of Table 4.2."""
    sample, settings, root = job
    context = _context(sample, settings)
    tables = ("primitives", "objects") if sample.cls in FAMILIES else ("objects",)
    rows = []
    for table in tables:
        for method in table_methods(table):
            if method in BATCHED:
                continue
            dsqs = context.estimate(method)
            rows.append(_row(sample, method, table, dsqs, context.seconds(method), settings, Path(root), context))
    return rows


def _external_job(job: tuple[Any, EvaluateSettings]) -> list[Row]:
    """Every method of the sample's out-of-distribution table on one external sample
    (:mod:`dsq.eval.external`): the estimators, the naive completions and the ceiling, the
    table plane given to all of them where the protocol has one."""
    from dsq.eval.ceiling import ceiling_iou
    from dsq.eval.external import NAIVE_SHAPES
    from dsq.metrics.iou import iou_meshes

    sample, settings = job
    context = CloudEstimates(sample.points, sample.camera, settings.estimate, _STATE.get("recogniser"), "evaluate",
                             (sample.sample_id,), table=sample.table, completer=_STATE.get("completer"))
    res = settings.iou_resolution
    rows: list[Row] = []
    for method in table_methods(sample.protocol):
        dsqs: list[DSQ] = []
        start = time.perf_counter()
        if method == "ceiling":
            iou = ceiling_iou(sample.mesh, sample.camera_pose, sample.intrinsics, sample.pixels, sample.depth, res,
                              sample.table)
            seconds = time.perf_counter() - start
        elif METHODS[method].kind == "occupancy":  # the completion network: an occupancy field
            completion = context.completion()
            seconds = context.seconds("completion")
            iou = iou_completion_mesh(completion, sample.mesh, res)
        elif METHODS[method].kind == "points":  # a naive completion: a mesh, scored as one
            shape = NAIVE_SHAPES[method](sample.points, sample.table)
            seconds = time.perf_counter() - start
            iou = iou_meshes(shape, sample.mesh, res) if shape is not None else 0.0
        else:
            dsqs = context.estimate(method)
            seconds = context.seconds(method)
            iou = iou_dsqs_mesh(dsqs, sample.mesh, res) if dsqs else 0.0
        rows.append(Row(sample.sample_id, sample.name, sample.name, sample.view, method, sample.protocol,
                        primitives_to_json(dsqs), f"pybullet_data/{sample.name}", float(iou), 1000.0 * seconds,
                        _loss(context, dsqs), len(dsqs), json.dumps(np.round(sample.pose, 9).tolist())))
    return rows


def _batch_job(job: tuple[str, list[EvalSample], EvaluateSettings, str]) -> list[Row]:
    """A batched method (the optimisation baseline) on a chunk of primitive samples, as one batch."""
    method, samples, settings, root = job
    contexts = [_context(s, settings) for s in samples]
    start = time.perf_counter()
    fits = estimate_batch(method, contexts)
    per_sample = (time.perf_counter() - start) / len(samples)
    return [_row(s, method, "primitives", dsqs, per_sample, settings, Path(root), c)
            for s, dsqs, c in zip(samples, fits, contexts)]


# --------------------------------------------------------------------------- driver


def _jobs(samples: list[EvalSample], settings: EvaluateSettings, root: Path) -> list[tuple[str, Any]]:
    primitive = [s for s in samples if s.cls in FAMILIES]
    chunk = settings.optim_batch
    batched = [m for m in table_methods("primitives") if m in BATCHED]
    jobs: list[tuple[str, Any]] = [("batch", (m, primitive[i : i + chunk], settings, str(root)))
                                   for m in batched for i in range(0, len(primitive), chunk)]
    jobs += [("sample", (s, settings, str(root))) for s in samples]
    return jobs


def _run(job: tuple[str, Any]) -> list[Row]:
    kind, payload = job
    return {"batch": _batch_job, "external": _external_job, "sample": _sample_job}[kind](payload)


def run_methods(samples: list[EvalSample], settings: EvaluateSettings, backend: Backend, models_dir: Path,
                root: Path, device: str = "cpu", progress: bool = False, external: list[Any] = ()) -> list[Row]:
    """Every method on every sample (and the external table's on every ``external`` sample),
    on ``settings.workers`` workers of ``backend``; rows in sample order, then registry order."""
    jobs = _jobs(samples, settings, root) + [("external", (s, settings)) for s in external]
    results = run_in_workers(_run, jobs, settings.workers, _init_worker, (str(models_dir), device, settings.seed),
                             progress, "evaluate", backend)
    order = {s.sample_id: i for i, s in enumerate([*samples, *external])}
    method_order = {m: i for i, m in enumerate(METHODS)}
    rows = [r for batch in results for r in batch]
    return sorted(rows, key=lambda r: (order[r.sample_id], method_order[r.method]))


def run_evaluate_stage(params: dict[str, Any], objects_dir: Path, views_dir: Path, models_dir: Path, out_dir: Path,
                       root: Path = Path("."), progress: bool = False) -> dict[str, Any]:
    """Run stage ``evaluate``: write ``out_dir``/{predictions.parquet, primitives.csv,
    objects.csv, free_pose.csv, tabletop.csv, metrics.json} and return the metrics (the figures are the
    report stage's)."""
    from dsq.atomic import claim_results_dir, open_results_dir, write_json
    from dsq.environment import run_record
    from dsq.eval import tables
    from dsq.eval.external import EXTERNAL_MESHES, external_samples
    from dsq.eval.samples import test_samples
    from dsq.nets.model_file import COMPLETION_FILE, RECOGNITION_FILES, check_model_files
    from dsq.render.settings import RenderSettings
    from dsq.tables import write_csv

    settings = EvaluateSettings.from_params(params)
    backend = Backend.from_params(params)
    backend.check()  # backend ray without Ray: one line, before any work
    render = RenderSettings.from_params(params)
    claim_results_dir(out_dir)  # a user's folder is refused before any work
    check_model_files(models_dir, (*RECOGNITION_FILES, COMPLETION_FILE))  # a missing or wrong model: before any work
    started = time.perf_counter()
    # The tables are the synthesised classes' (training-only classes have no test split anyway).
    samples = [s for s in test_samples(objects_dir, views_dir, settings.seed, settings.views_per_object)
               if s.cls in settings.classes]
    names = EXTERNAL_MESHES[: settings.external.meshes]
    external = external_samples(settings.seed, settings.external.views_per_mesh, render, names)
    rows = [r.as_dict() for r in run_methods(samples, settings, backend, models_dir, root, "cpu", progress, external)]
    methods_seconds = time.perf_counter() - started

    summaries = {
        "primitives": tables.summarise(rows, "primitives", [c for c in settings.classes if c in FAMILIES]),
        "objects": tables.summarise(rows, "objects", list(settings.classes)),
        **{table: tables.summarise(rows, table, list(names)) for table in OOD_TABLES},
    }
    open_results_dir(out_dir)
    tables.write_predictions(rows, out_dir / "predictions.parquet")
    for name, summary in summaries.items():
        if summary:
            write_csv(summary, out_dir / f"{name}.csv")
    head = tables.headline(summaries)
    for table in OOD_TABLES:
        if table in head:
            head[table]["vs_best_naive"] = tables.naive_comparison(rows, table, settings.seed)
            if "completion" in table_methods(table):
                head[table]["completion_vs_best_naive"] = tables.naive_comparison(rows, table, settings.seed,
                                                                                  method="completion")
    metrics = {
        **head,
        "external_samples": len(external),
        "methods_seconds": methods_seconds,
        "samples": len(samples),
        "test_objects": len({s.object_id for s in samples}),
        "views_per_object": settings.views_per_object,
        "views_rendered": render.views,
        "icp_values": settings.estimate.icp.values,
        "iou_resolution": settings.iou_resolution,
        **run_record(started, settings.workers, params_schema.profile_of(params)),
    }
    write_json(metrics, out_dir / "metrics.json")
    return metrics
