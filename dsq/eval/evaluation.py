"""Stage ``evaluate``: every method on the same test samples, scored by voxel IoU against the
ground-truth mesh (the thesis's Tables 4.1 and 4.2).

Methods, each giving a union of DSQs in the object's mesh frame:

==============  =======  ==================================================================
method          table    what it does with the partial cloud of one view
==============  =======  ==================================================================
sdsfn           4.1      the whole cloud as one primitive → SDSFN (no segmentation)
optim           4.1      the whole cloud → gradient-descent fit of the visible points
sdsfn_refined   4.1      SDSFN's estimate → a few robust gradient steps on the visible points
sdsfn_vis       4.1      SDSFN's estimate → visibility-consistent refinement (dsq.estimate.visibility),
                         with a bent-tube alternative where the points cover an arc
                         (dsq.estimate.hypotheses)
optim_vis       4.1      gradient-descent fit with the free-space and silhouette terms added
dsqnet          4.2      segmentation network → SDSFN per part (the recognition pipeline)
dsqnet_vis      4.2      DSQNet's union → the same refinement and alternatives, all parts at once
icp             4.2      the same segmentation → multi-start ICP per part against a library
==============  =======  ==================================================================

Table 4.1 covers the samples of the six primitive classes, Table 4.2 those of all twelve.
The visibility methods see the view from its stored camera position (``EvalSample.camera``).

Work is spread over ``evaluate.workers`` workers (one torch thread each; spawned processes, or
Ray tasks with ``cluster.backend: ray``, :mod:`dsq.workers`): one job
per sample for the per-sample methods, and one job per chunk of ``evaluate.optim.batch``
primitive samples for the optimisation baseline, whose starts and samples run as one torch
batch (its ``time_ms`` is the chunk's time divided by its size). Timings are wall-clock
inside a worker, with the other workers busy alongside.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dsq import params_schema
from dsq.config import Field, validate
from dsq.data.resample import resample
from dsq.estimate.hypotheses import refine_with_hypotheses
from dsq.estimate.icp import icp_fit
from dsq.estimate.optimisation import fit_by_optimisation, fitting_loss_cm2, refine
from dsq.estimate.visibility import fit_with_visibility, view_evidence
from dsq.eval.iou import iou_dsqs_mesh
from dsq.eval.samples import EvalSample
from dsq.objects.primitives import FAMILIES
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ, primitives_to_json
from dsq.workers import Backend, run_in_workers

#: Method → the thesis table it belongs to.
METHODS: dict[str, str] = {
    "sdsfn": "primitives",
    "optim": "primitives",
    "sdsfn_refined": "primitives",
    "sdsfn_vis": "primitives",
    "optim_vis": "primitives",
    "dsqnet": "objects",
    "dsqnet_vis": "objects",
    "icp": "objects",
}
#: Observed points used for every method's fitting loss (an even subset of the view).
LOSS_POINTS = 1024

FIELDS: list[Field] = params_schema.EVALUATE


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


def _row(sample: EvalSample, method: str, dsqs: list[DSQ], seconds: float, cfg: dict[str, Any], root: Path,
         loss_points: np.ndarray) -> Row:
    iou = iou_dsqs_mesh(dsqs, root / sample.mesh, cfg["iou_resolution"]) if dsqs else 0.0
    loss = fitting_loss_cm2(loss_points, dsqs) if dsqs else float("nan")
    return Row(sample.sample_id, sample.object_id, sample.cls, sample.view, method, METHODS[method],
               primitives_to_json(dsqs), sample.mesh, float(iou), 1000.0 * seconds, loss, len(dsqs))


def _even_subset(sample: EvalSample, count: int, tag: str, seed: int) -> np.ndarray:
    """``count`` evenly spread points (count, 3) of the sample (voxel resampling, seeded)."""
    pts, _ = resample(sample.points, count, rng_for(seed, tag, sample.sample_id), 0.0005)
    return pts.astype(np.float64)


# --------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {}


def _init_worker(models_dir: str, device: str, threads: int) -> None:
    from dsq.estimate.recognition import Recogniser

    torch.set_num_threads(threads)
    _STATE["recogniser"] = Recogniser.load(models_dir, device)


def _sample_job(job: tuple[EvalSample, bool, dict[str, Any], int, str]) -> list[Row]:
    """The per-sample methods of one sample: sdsfn and sdsfn_refined (primitive classes
    only), dsqnet and icp."""
    sample, primitive, cfg, seed, root = job
    recogniser = _STATE["recogniser"]
    root_path = Path(root)
    loss_points = _even_subset(sample, LOSS_POINTS, "evaluate-loss", seed)
    # One view's evidence serves all three visibility methods; each is charged its build time.
    start = time.perf_counter()
    evidence = view_evidence(sample.points, sample.camera)
    evidence_seconds = time.perf_counter() - start
    vis = cfg["visibility"]
    rows = []
    with torch.no_grad():
        if primitive:
            start = time.perf_counter()
            whole = recogniser.fit_parts(sample.points, np.zeros(len(sample.points), dtype=np.int64))
            rows.append(_row(sample, "sdsfn", whole, time.perf_counter() - start, cfg, root_path, loss_points))
    if primitive:
        start = time.perf_counter()
        pts = _even_subset(sample, cfg["optim"]["points"], "evaluate-optim", seed)
        refined = refine([pts], whole, cfg["refine"]["steps"], cfg["refine"]["lr"])[0].dsq
        seconds = time.perf_counter() - start
        rows.append(_row(sample, "sdsfn_refined", [refined], seconds + rows[0].time_ms / 1000.0, cfg, root_path,
                         loss_points))
        start = time.perf_counter()
        whole_labels = np.zeros(len(sample.points), dtype=np.int64)
        visible = refine_with_hypotheses(sample.points, whole_labels, whole, sample.camera, vis["steps"], vis["lr"],
                                         evidence=evidence)
        seconds = time.perf_counter() - start + evidence_seconds
        rows.append(_row(sample, "sdsfn_vis", visible, seconds + rows[0].time_ms / 1000.0, cfg, root_path,
                         loss_points))
        start = time.perf_counter()
        fitted = fit_with_visibility(evidence, cfg["optim"]["starts"], vis["optim_iterations"], cfg["optim"]["lr"])
        rows.append(_row(sample, "optim_vis", [fitted], time.perf_counter() - start + evidence_seconds, cfg, root_path,
                         loss_points))
    with torch.no_grad():
        start = time.perf_counter()
        labels = recogniser.segment(sample.points)
        seg_seconds = time.perf_counter() - start
        start = time.perf_counter()
        parts = recogniser.fit_parts(sample.points, labels)
        dsqnet_seconds = seg_seconds + time.perf_counter() - start
        rows.append(_row(sample, "dsqnet", parts, dsqnet_seconds, cfg, root_path, loss_points))
    start = time.perf_counter()
    refined_parts = refine_with_hypotheses(sample.points, labels, parts, sample.camera, vis["steps"], vis["lr"],
                                           evidence=evidence)
    rows.append(_row(sample, "dsqnet_vis", refined_parts,
                     dsqnet_seconds + time.perf_counter() - start + evidence_seconds, cfg, root_path, loss_points))
    start = time.perf_counter()
    icp_cfg = cfg["icp"]
    view = sample.points.mean(axis=0) - sample.camera
    fitted = []
    for part in np.unique(labels):
        segment = sample.points[labels == part]
        pts, _ = resample(segment, icp_cfg["points"], rng_for(seed, "evaluate-icp", sample.sample_id, int(part)), 0.0005)
        result = icp_fit(pts.astype(np.float64), view, icp_cfg["values"], icp_cfg["refine_top"],
                         icp_cfg["template_points"], icp_cfg["max_distance"], icp_cfg["fitness_distance"],
                         icp_cfg["iterations"], seed)
        fitted.append(result.dsq)
    rows.append(_row(sample, "icp", fitted, seg_seconds + time.perf_counter() - start, cfg, root_path, loss_points))
    return rows


def _external_job(job: tuple[Any, dict[str, Any], int]) -> list[Row]:
    """Every method of the external table on one external sample (:mod:`dsq.eval.external`)."""
    import json

    from dsq.eval.external import visible_box, visible_hull
    from dsq.eval.iou import iou_meshes

    sample, cfg, seed = job
    recogniser = _STATE["recogniser"]
    res = cfg["iou_resolution"]
    loss_points = resample(sample.points, LOSS_POINTS, rng_for(seed, "evaluate-loss", sample.sample_id), 0.0005)[0]
    rows: list[Row] = []

    def add(method: str, dsqs: list[DSQ] | None, seconds: float, iou: float | None = None) -> None:
        if iou is None:
            iou = iou_dsqs_mesh(dsqs, sample.mesh, res) if dsqs else 0.0
        loss = fitting_loss_cm2(loss_points.astype(np.float64), dsqs) if dsqs else float("nan")
        rows.append(Row(sample.sample_id, sample.name, sample.name, sample.view, method, "external",
                        primitives_to_json(dsqs or []), f"pybullet_data/{sample.name}", float(iou), 1000.0 * seconds,
                        loss, len(dsqs or []), json.dumps(np.round(sample.pose, 9).tolist())))

    start = time.perf_counter()
    with torch.no_grad():
        labels = recogniser.segment(sample.points)
        parts = recogniser.fit_parts(sample.points, labels)
    dsqnet_seconds = time.perf_counter() - start
    add("dsqnet", parts, dsqnet_seconds)
    start = time.perf_counter()
    add("dsqnet_vis", refine_with_hypotheses(sample.points, labels, parts, sample.camera, cfg["visibility"]["steps"],
                                          cfg["visibility"]["lr"]),
        dsqnet_seconds + time.perf_counter() - start)
    start = time.perf_counter()
    with torch.no_grad():
        whole = recogniser.fit_parts(sample.points, np.zeros(len(sample.points), dtype=np.int64))
    add("sdsfn", whole, time.perf_counter() - start)
    start = time.perf_counter()
    pts = resample(sample.points, cfg["optim"]["points"], rng_for(seed, "evaluate-optim", sample.sample_id), 0.0005)[0]
    fit = fit_by_optimisation([pts.astype(np.float64)], cfg["optim"]["starts"], cfg["optim"]["iterations"],
                              cfg["optim"]["lr"])[0]
    add("optim", [fit.dsq], time.perf_counter() - start)
    for method, naive in (("hull", visible_hull), ("box", visible_box)):
        start = time.perf_counter()
        shape = naive(sample.points)
        add(method, None, time.perf_counter() - start, iou_meshes(shape, sample.mesh, res))
    return rows


def _optim_job(job: tuple[list[EvalSample], dict[str, Any], int, str]) -> list[Row]:
    """The optimisation baseline on a chunk of primitive samples, as one batch."""
    samples, cfg, seed, root = job
    o = cfg["optim"]
    start = time.perf_counter()
    clouds = [_even_subset(s, o["points"], "evaluate-optim", seed) for s in samples]
    fits = fit_by_optimisation(clouds, o["starts"], o["iterations"], o["lr"])
    per_sample = (time.perf_counter() - start) / len(samples)
    return [_row(s, "optim", [f.dsq], per_sample, cfg, Path(root), _even_subset(s, LOSS_POINTS, "evaluate-loss", seed))
            for s, f in zip(samples, fits)]


# --------------------------------------------------------------------------- driver


def _jobs(samples: list[EvalSample], cfg: dict[str, Any], seed: int, root: Path) -> list[tuple[str, Any]]:
    primitive = [s for s in samples if s.cls in FAMILIES]
    chunk = cfg["optim"]["batch"]
    jobs: list[tuple[str, Any]] = [
        ("optim", (primitive[i : i + chunk], cfg, seed, str(root))) for i in range(0, len(primitive), chunk)
    ]
    jobs += [("sample", (s, s.cls in FAMILIES, cfg, seed, str(root))) for s in samples]
    return jobs


def _run(job: tuple[str, Any]) -> list[Row]:
    kind, payload = job
    return {"optim": _optim_job, "external": _external_job, "sample": _sample_job}[kind](payload)


def run_methods(samples: list[EvalSample], params: dict[str, Any], models_dir: Path, root: Path,
                device: str = "cpu", progress: bool = False, external: list[Any] = ()) -> list[Row]:
    """Every method on every sample (and the external table's on every ``external`` sample);
    rows in sample order, then method order."""
    validate(params, FIELDS)
    cfg, seed = params["evaluate"], params["seed"]
    jobs = _jobs(samples, cfg, seed, root) + [("external", (s, cfg, seed)) for s in external]
    results = run_in_workers(_run, jobs, cfg["workers"], _init_worker, (str(models_dir), device), progress,
                             "evaluate", Backend.from_params(params))
    order = {s.sample_id: i for i, s in enumerate([*samples, *external])}
    method_order = {m: i for i, m in enumerate([*METHODS, "hull", "box"])}
    rows = [r for batch in results for r in batch]
    return sorted(rows, key=lambda r: (order[r.sample_id], method_order[r.method]))


def run_evaluate_stage(params: dict[str, Any], objects_dir: Path, views_dir: Path, models_dir: Path, out_dir: Path,
                       thesis_path: Path, root: Path = Path("."), progress: bool = False) -> dict[str, Any]:
    """Run stage ``evaluate``: write ``out_dir``/{predictions.parquet, primitives.csv,
    objects.csv, metrics.json, figures/} and return the metrics."""
    from dsq.atomic import atomic_dir, check_output_dir, claim_results_dir, open_results_dir, write_json
    from dsq.environment import package_versions
    from dsq.eval import figures, tables
    from dsq.eval.samples import test_samples
    from dsq.eval.thesis import load_thesis
    from dsq.hardware import describe
    from dsq.nets.model_file import load_payload

    validate(params, FIELDS)
    Backend.from_params(params).check()  # backend ray without Ray: one line, before any work
    cfg = params["evaluate"]
    claim_results_dir(out_dir)  # a user's folder is refused before any work
    check_output_dir(out_dir / "figures", "evaluate")
    thesis = load_thesis(thesis_path)
    for name, kind in (("seg.pt", "segmentation"), ("fit.pt", "fitting")):
        load_payload(models_dir / name, kind)  # a missing or wrong model fails here, before any work
    started = time.perf_counter()
    samples = test_samples(objects_dir, views_dir, params["seed"], cfg["views_per_object"])
    from dsq.eval.external import external_samples
    from dsq.render.settings import RenderSettings

    external = external_samples(params["seed"], cfg["external"]["views_per_mesh"], RenderSettings.from_params(params))
    rows = [r.as_dict() for r in run_methods(samples, params, models_dir, root, "cpu", progress, external)]
    methods_seconds = time.perf_counter() - started

    classes = list(params["synth"]["classes"])
    summaries = {
        "primitives": tables.summarise(rows, "primitives", [c for c in classes if c in FAMILIES]),
        "objects": tables.summarise(rows, "objects", classes),
    }
    open_results_dir(out_dir)
    tables.write_predictions(rows, out_dir / "predictions.parquet")
    external_summary = tables.summarise(rows, "external", sorted({s.name for s in external}))
    for name, summary in {**summaries, "external": external_summary}.items():
        if summary:
            tables.write_csv(summary, out_dir / f"{name}.csv")
    with atomic_dir(out_dir / "figures", "evaluate") as tmp:
        figures.iou_bars(summaries, thesis, tmp / "iou_bars.png")
        for name in summaries:
            figures.gallery(samples, rows, name, tmp / f"gallery_{name}.png", cfg["gallery_per_class"], root)
    metrics = {
        **tables.headline({**summaries, "external": external_summary}),
        "external_samples": len(external),
        "methods_seconds": methods_seconds,
        "samples": len(samples),
        "test_objects": len({s.object_id for s in samples}),
        "views_per_object": cfg["views_per_object"],
        "views_rendered": params["render"]["views"],
        "icp_values": cfg["icp"]["values"],
        "iou_resolution": cfg["iou_resolution"],
        "seconds": time.perf_counter() - started,  # the whole stage, figures included
        "workers": cfg["workers"],
        "hardware": describe(),
        "environment": package_versions(),
        "profile": params.get("profile", ""),
    }
    write_json(metrics, out_dir / "metrics.json")
    return metrics
