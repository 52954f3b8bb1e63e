"""Stage ``report``: ``reports/REPORT.md``, ``reports/metrics.json`` and ``reports/figures/``
from the files the other stages wrote (nothing is recomputed here, so the report always
matches the files). It reads results files only, never the stages' code: method names,
labels and tables come from the registry (:mod:`dsq.methods`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dsq import params_schema
from dsq.atomic import (
    atomic_dir,
    atomic_file,
    check_output_dir,
    claim_results_dir,
    open_results_dir,
    write_json,
)
from dsq.config import validate
from dsq.errors import DsqError
from dsq.methods import OOD_TABLES, TABLE_TITLES, table_methods
from dsq.methods import label as _label
from dsq.report.clear_table_report import clear_table_section
from dsq.report.grasp_report import grasp_section
from dsq.report.ood import ood_section, ood_summary
from dsq.report.thesis import load_thesis, thesis_mean, thesis_value
from dsq.tables import read_csv, read_rows


class ReportInputError(DsqError):
    """A missing or malformed artifact (one-line message)."""


def _exists(path: Path) -> Path:
    """``path``, or a :class:`ReportInputError` naming it when the file is missing."""
    if not path.is_file():
        raise ReportInputError(f"artifact not found: {path} (run `dvc repro` for the stage that writes it)")
    return path


def _json(path: Path) -> dict[str, Any]:
    _exists(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ReportInputError(f"{path}: not valid JSON ({exc.msg})") from None


def _csv(path: Path) -> list[dict[str, Any]]:
    _exists(path)
    return read_csv(path)


def _iou(row: dict[str, Any], method: str) -> str:
    return f"{row[f'{method}_iou_mean']:.3f} ± {row[f'{method}_iou_std']:.3f}"


def _theirs(thesis: dict[str, Any], table: str, method: str, cls: str) -> str:
    value = thesis_mean(thesis, table, method) if cls == "all" else thesis_value(thesis, table, method, cls)
    return "n/a" if value is None else f"{value:.3f}"


def _given(thesis: dict[str, Any], table: str, methods: tuple[str, ...]) -> tuple[str, ...]:
    """The methods for which the reference file gives at least one value."""
    return tuple(m for m in methods if any(v is not None for v in thesis.get(table, {}).get(m, {}).values()))


def _thesis_note(thesis: dict[str, Any], table: str, methods: tuple[str, ...]) -> str:
    missing = [_label(m) for m in methods if m not in _given(thesis, table, methods)]
    if not missing:
        return "Thesis values marked n/a are not given in `references/thesis.yaml`."
    return (f"The thesis's values for {', '.join(missing)} are not transcribed in `references/thesis.yaml` "
            "(null there), so no thesis column is shown for them; filled in, they appear here and in the bar chart.")


def _table(rows: list[dict[str, Any]], table: str, thesis: dict[str, Any], compare: tuple[str, ...]) -> str:
    methods = table_methods(table)
    compare = _given(thesis, table, compare)
    head = ["class", "samples"]
    for m in methods:
        head.append(f"{_label(m)} (ours)")
        if m in compare:
            head.append(f"{_label(m)} (thesis)")
    head.append("fitting loss (cm²): " + " / ".join(_label(m) for m in methods))
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cls = r["class"]
        cells = [f"**{cls}**" if cls == "all" else cls.replace("_", " "), str(r["count"])]
        for m in methods:
            cells.append(_iou(r, m))
            if m in compare:
                cells.append(_theirs(thesis, table, m, cls))
        cells.append(" / ".join("—" if r[f"{m}_fit_loss_cm2"] != r[f"{m}_fit_loss_cm2"] else f"{r[f'{m}_fit_loss_cm2']:.4f}"
                                for m in methods))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _timing(summaries: dict[str, list[dict[str, Any]]], hardware: str, workers: int) -> str:
    lines = ["| method | table | median time per sample (ms) |", "|---|---|---|"]
    for table, rows in summaries.items():
        overall = rows[-1]
        for m in table_methods(table):
            lines.append(f"| {_label(m)} | {TABLE_TITLES[table].split(' — ')[0]} | {overall[f'{m}_time_ms_median']:.1f} |")
    lines.append("")
    lines.append(f"Measured on {hardware}, {workers} worker process(es) with one torch thread each, all running "
                 "at once; the optimisation's time is its batch's time divided by the batch size.")
    return "\n".join(lines)


#: Differences of mean IoU smaller than this are reported as level (a tenth of a typical
#: per-class standard deviation over 18 samples).
LEVEL = 0.005


def _compare(ours: float, theirs: float) -> str:
    """"above" / "below" / "level with", from the difference of two IoUs."""
    return "above" if ours - theirs > LEVEL else "below" if ours - theirs < -LEVEL else "level with"


def _thesis_point_sentence(loss_optim: float, loss_sdsfn: float, iou_optim: float, iou_sdsfn: float) -> str:
    """What the optimisation's fitting loss and IoU say together about the thesis's explanation
    (a close fit of the visible points with a wrong unseen side)."""
    closer = loss_optim < loss_sdsfn
    fit = (f"The optimisation fits the visible points {'more' if closer else 'less'} closely (mean squared "
           f"radial distance {loss_optim:.4f} cm² against SDSFN's {loss_sdsfn:.4f} cm²)")
    if closer and iou_optim < iou_sdsfn - LEVEL:
        return (fit + f", yet its full shape is worse (IoU {iou_optim:.3f} against {iou_sdsfn:.3f}): a low fitting "
                "loss on a partial view does not mean the unseen side is right, as the thesis says.")
    if closer:
        return (fit + f" and its full shape is {'better' if iou_optim > iou_sdsfn + LEVEL else 'as good'} (IoU "
                f"{iou_optim:.3f} against {iou_sdsfn:.3f}): here the thesis's explanation is not borne out.")
    return (fit + f"; its IoU is {iou_optim:.3f} against {iou_sdsfn:.3f}, so its shortfall is not explained by an "
            "unbounded unseen side alone.")


def _beside_thesis(ours: dict[str, float], thesis: dict[str, Any], table: str, pairs: tuple[tuple[str, str], ...]
                   ) -> str:
    """One clause per (our method, thesis method) pair: both means and the difference; empty
    when the file gives no complete row for any pair."""
    out = []
    for mine, theirs in pairs:
        reference = thesis_mean(thesis, table, theirs)
        if reference is None or mine not in ours:
            continue
        out.append(f"{_label(mine)} {ours[mine]:.3f} is {_compare(ours[mine], reference)} the thesis's "
                   f"{_label(theirs)} {reference:.3f} ({ours[mine] - reference:+.3f})")
    return "; ".join(out) + "." if out else ""


def _difference_table(rows: list[dict[str, Any]], table: str, thesis: dict[str, Any],
                      pairs: tuple[tuple[str, str], ...]) -> str:
    """Per class: the thesis's value, ours and the difference, for each (ours, thesis) pair; a
    class is marked ✓ where ours is at least the thesis's value − 0.03."""
    pairs = tuple((m, t) for m, t in pairs if any(v is not None for v in thesis.get(table, {}).get(t, {}).values()))
    if not pairs:
        return ""
    head = ["class"]
    for mine, theirs in pairs:
        head += [f"{_label(theirs)} (thesis)", f"{_label(mine)} (ours)", "Δ"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cls = r["class"]
        cells = [f"**{cls}**" if cls == "all" else cls.replace("_", " ")]
        for mine, theirs in pairs:
            reference = thesis_mean(thesis, table, theirs) if cls == "all" else thesis_value(thesis, table, theirs, cls)
            value = r[f"{mine}_iou_mean"]
            if reference is None:
                cells += ["n/a", f"{value:.3f}", ""]
            else:
                mark = " ✓" if value >= reference - 0.03 else ""
                cells += [f"{reference:.3f}", f"{value:.3f}", f"{value - reference:+.3f}{mark}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _effect(delta: float) -> str:
    return "helps" if delta > 0.005 else "hurts" if delta < -0.005 else "makes no real change"


def _visibility_sentence(vis: dict[str, tuple[float, float]]) -> str:
    """One clause per method: its IoU with and without the visibility terms, and what that says."""
    return "; ".join(f"on {name} it {_effect(with_ - without)} ({without:.3f} → {with_:.3f}, {with_ - without:+.3f})"
                     for name, (with_, without) in vis.items()) + "."


def _environment_section(ev: dict[str, Any], grasp: dict[str, Any]) -> str:
    """The package versions the evaluation and the grasp trials (``grasp``: their metrics,
    {} when they did not run) ran with."""
    versions = ev.get("environment", {})
    trials = grasp.get("environment", {})
    names = sorted(set(versions) | set(trials), key=lambda n: (n not in ("python", "dsq"), n))
    if not names:
        return ""
    lines = ["## Environment", "",
             "The versions of the packages that shape the numbers (all of them are pinned in "
             "`requirements-dev.lock`; `docs/environment.md`).", "",
             "| package | evaluate | grasp |", "|---|---|---|"]
    for name in names:
        ours, theirs = versions.get(name, "–"), trials.get(name, "–")
        lines.append(f"| {name} | {ours} | {theirs if trials else '–'} |")
    return "\n".join(lines) + "\n"


def build_report(reports: Path, thesis_path: Path, params: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The Markdown text of ``REPORT.md`` and the merged metrics, from the files under
    ``reports`` (``train/*_metrics.json``, ``eval/{metrics.json, primitives.csv,
    objects.csv, free_pose.csv, tabletop.csv}``, ``grasp/{metrics.json, *.csv}``,
    ``clear_table/metrics.json``) and the thesis's figures."""
    validate(params, params_schema.REPORT)
    thesis = load_thesis(thesis_path)
    seg = _json(reports / "train" / "seg_metrics.json")
    fit = _json(reports / "train" / "fit_metrics.json")
    complete = _json(reports / "train" / "complete_metrics.json")
    ev = _json(reports / "eval" / "metrics.json")
    summaries = {t: _csv(reports / "eval" / f"{t}.csv") for t in ("primitives", "objects")}
    ood = {t: _csv(reports / "eval" / f"{t}.csv") for t in OOD_TABLES if (reports / "eval" / f"{t}.csv").is_file()}
    prim, obj = ev["primitives"], ev["objects"]
    p_iou, o_iou = prim["iou_mean"], obj["iou_mean"]
    refine_delta = p_iou["sdsfn_refined"] - p_iou["sdsfn"]
    vis = {"SDSFN": (p_iou["sdsfn_vis"], p_iou["sdsfn"]), "the optimisation": (p_iou["optim_vis"], p_iou["optim"]),
           "DSQNet": (o_iou["dsqnet_vis"], o_iou["dsqnet"])}
    profile = params_schema.profile_of(params) or "?"

    text = f"""# dsq — evaluation report

Profile **{profile}** (seed {params_schema.seed_of(params)}), generated by `dvc repro report` from the
artifacts under `reports/`. Every number below is in a machine-readable file beside it:
`reports/eval/predictions.parquet` holds each method's shapes for every test sample, so any
IoU here can be recomputed. Hardware: {ev['hardware']}.

## Summary

- **Single primitives (thesis Table 4.1).** SDSFN reaches a mean voxel IoU of
  **{p_iou['sdsfn']:.3f}** against **{p_iou['optim']:.3f}** for gradient-descent optimisation of
  the visible points, a margin of {prim['sdsfn_minus_optim']:+.3f}, on {prim['count']} samples.
- **The thesis's point, measured.** {_thesis_point_sentence(prim['fit_loss_cm2']['optim'],
  prim['fit_loss_cm2']['sdsfn'], p_iou['optim'], p_iou['sdsfn'])}
- **Refinement.** A few robust gradient steps on SDSFN's estimate change its IoU by
  {refine_delta:+.3f} ({'it helps' if refine_delta > 0.005 else 'it does not help' if refine_delta < -0.005 else 'no real change'}).
- **Visibility-consistent refinement** (the free space in front of the observed points and
  around the silhouette kept empty, and a bent-tube alternative tried for every part whose
  points cover an arc): {_visibility_sentence(vis)}
- **All twelve classes (thesis Table 4.2).** Segmentation + SDSFN (DSQNet) reaches
  **{o_iou['dsqnet']:.3f}** against **{o_iou['icp']:.3f}** for multi-start ICP against a
  primitive library on the same segments, a margin of {obj['dsqnet_minus_icp']:+.3f}, on
  {obj['count']} samples.
{ood_summary(ev)}- **Beside the thesis.** Table 4.1: {_beside_thesis(p_iou, thesis, 'primitives', (('sdsfn', 'sdsfn'),
  ('sdsfn_vis', 'sdsfn'), ('optim', 'optim')))} Table 4.2: {_beside_thesis(o_iou, thesis, 'objects',
  (('dsqnet', 'dsqnet'), ('dsqnet_vis', 'dsqnet'), ('icp', 'icp')))}

## How it was measured

- **Samples.** Every test-split object ({ev['test_objects']} objects; splits are by object), seen
  from {ev['views_per_object']} of its {ev['views_rendered']} rendered views chosen at random from the seed: the raw
  partial cloud of one depth image with sensor noise, in the object's mesh frame. All methods
  see exactly the same samples.
- **Metric.** Voxel IoU between the estimate (a union of DSQs) and the ground-truth mesh, on one
  grid of cubic voxels over the union of both bounds, {ev['iou_resolution']} voxels along the
  longest side, occupancy sampled at voxel centres (mesh by ray parity in open3d, DSQs
  analytically). Concentric spheres give (r1/r2)³ within 0.01 and a DSQ against its own mesh
  at least 0.97 (tests).
- **Methods.** *SDSFN*: the whole cloud as one primitive into the fitting network.
  *Optimisation*: Adam on the mean squared radial distance of the visible points over all
  eight shape parameters and the pose, several starts, best final loss kept, no z-axis term.
  *SDSFN + refinement*: SDSFN's estimate after a few robust (pseudo-Huber) gradient steps on
  the visible points. *… + visibility*: the estimate refined (or, for the optimisation, fitted) with two more
  terms, free space along the observed rays and outside the silhouette, from the stored camera
  position (`dsq/estimate/visibility.py`); for SDSFN and DSQNet, every part whose points cover an
  arc is also refined from a bent tube fitted to them, kept where the view's data terms are lower
  (`dsq/estimate/hypotheses.py`). *DSQNet*: the segmentation network, then SDSFN per part. *Multi-start
  ICP*: the same segments, each matched against a library of exact primitive shapes ({ev['icp_values']} values
  per shape parameter per family, sized relative to the segment) by open3d point-to-plane ICP
  from several orientations; the highest fitness wins.
- **Fitting loss.** Mean squared radial distance (cm², soft-capped at 5 cm) of the visible
  points to the nearest estimated part, the same function for every method.

## Table 4.1 — single primitives: SDSFN vs optimisation

Mean voxel IoU ± standard deviation over the samples of each class.

{_table(summaries['primitives'], 'primitives', thesis, ('sdsfn', 'optim'))}

{_thesis_note(thesis, 'primitives', ('sdsfn', 'optim'))}

Beside the thesis (Δ = ours − thesis; ✓ where ours is at least the thesis's value − 0.03):

{_difference_table(summaries['primitives'], 'primitives', thesis, (('sdsfn', 'sdsfn'), ('sdsfn_vis', 'sdsfn'),
                                                                    ('optim', 'optim')))}

## Table 4.2 — twelve classes: DSQNet vs multi-start ICP

{_table(summaries['objects'], 'objects', thesis, ('dsqnet', 'icp'))}

{_thesis_note(thesis, 'objects', ('dsqnet', 'icp'))}

Beside the thesis (Δ = ours − thesis; ✓ where ours is at least the thesis's value − 0.03):

{_difference_table(summaries['objects'], 'objects', thesis, (('dsqnet', 'dsqnet'), ('dsqnet_vis', 'dsqnet'),
                                                              ('icp', 'icp')))}

{ood_section(ood, ev)}

## Timing

{_timing(summaries, ev['hardware'], ev['workers'])}

The whole `evaluate` stage took {ev['seconds']:.0f} s.

## Figures

Per-class IoU (bars: ours; hatched, where given: the thesis's, each labelled with ours − thesis for the same method):

![IoU per class](figures/iou_bars.png)

Partial cloud, ground truth and each method's estimate (Table 4.1 samples):

![gallery of single primitives](figures/gallery_primitives.png)

The same for the twelve classes (Table 4.2 samples):

![gallery of all classes](figures/gallery_objects.png)

## Training (test split of the shards)

| network | metric | value | training time |
|---|---|---|---|
| segmentation (DGCNN) | matched point accuracy | {seg.get('test_accuracy', float('nan')):.3f} | {seg.get('train_seconds', float('nan')):.0f} s |
| SDSFN | mean voxel IoU against the mesh, over primitives | {fit.get('test_iou_mesh_mean_over_primitives') or float('nan'):.3f} | {fit.get('train_seconds', float('nan')):.0f} s |
| completion network | occupancy IoU at the queries of held-out meshes (validation) | {complete.get('val_iou', float('nan')):.3f} | {complete.get('train_seconds', float('nan')):.0f} s |

Training ran on {fit.get('device', '?')} ({ev['hardware']}).
"""
    metrics = {"train_seg": seg, "train_fit": fit, "train_complete": complete, "evaluate": ev,
               "environment": ev.get("environment", {})}
    if (reports / "grasp" / "metrics.json").is_file():
        grasp = _json(reports / "grasp" / "metrics.json")
        text += "\n" + grasp_section(grasp, _csv(reports / "grasp" / "summary.csv"),
                                     _csv(reports / "grasp" / "failures.csv"),
                                     _csv(reports / "grasp" / "comparisons.csv"), thesis,
                                     _csv(reports / "grasp" / "sensitivity.csv"))
        metrics["grasp"] = grasp
    if (reports / "clear_table" / "metrics.json").is_file():
        clear = _json(reports / "clear_table" / "metrics.json")
        text += "\n" + clear_table_section(clear)
        metrics["clear_table"] = clear
    text += "\n" + _environment_section(ev, metrics.get("grasp", {}))
    return text, metrics


@dataclass(frozen=True)
class ReportSettings:
    """The ``report`` section: samples per class in the evaluation's galleries."""

    gallery_per_class: int

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "ReportSettings":
        """Validate the stage's fields of ``params`` and build its settings."""
        validate(params, params_schema.REPORT)
        return params_schema.build_settings(cls, params, "report")


def draw_figures(reports: Path, thesis_path: Path, objects_dir: Path, views_dir: Path, out: Path,
                 settings: ReportSettings) -> list[str]:
    """The figures of the report into ``out``, from the files under ``reports`` (those whose
    stage did not run are left out); returns the names written."""
    from dsq.report import eval_figures, grasp_figures
    from dsq.trial_log import read_trial_log

    written = []
    ev = reports / "eval"
    summaries = {t: _csv(ev / f"{t}.csv") for t in ("primitives", "objects")}
    eval_figures.iou_bars(summaries, load_thesis(thesis_path), out / "iou_bars.png")
    written.append("iou_bars.png")
    rows = read_rows(_exists(ev / "predictions.parquet"))
    for table in summaries:
        samples = eval_figures.shown_samples(rows, table, settings.gallery_per_class, views_dir, objects_dir)
        eval_figures.gallery(samples, rows, table, out / f"gallery_{table}.png")
        written.append(f"gallery_{table}.png")
    grasp = reports / "grasp"
    if (grasp / "summary.csv").is_file():
        per_object = _csv(grasp / "summary.csv")
        methods = list(dict.fromkeys(r["method"] for r in per_object))
        grasp_figures.success_bars(per_object, methods, out / "success.png")
        written.append("success.png")
        trials = read_rows(_exists(grasp / "trials.parquet"), ("trial_id", "object", "method", "success", "log"))
        shown = grasp_figures.pick_trial(trials)
        if shown is not None:
            grasp_figures.trial_figure(read_trial_log(grasp / "logs" / Path(shown["log"]).name), out / "trial.png",
                                       f"{shown['object']} ({shown['method']}), trial {shown['trial_id']}")
            written.append("trial.png")
    return written


def run_report_stage(params: dict[str, Any], reports: Path, thesis_path: Path, objects_dir: Path,
                     views_dir: Path) -> dict[str, Any]:
    """Run stage ``report``: write ``reports/REPORT.md``, ``reports/metrics.json`` and
    ``reports/figures/`` (drawn from ``objects_dir``'s meshes and ``views_dir``'s views too);
    returns the metrics."""
    settings = ReportSettings.from_params(params)
    claim_results_dir(reports)  # a user's folder is refused before any work
    check_output_dir(reports / "figures", "report")
    text, metrics = build_report(reports, thesis_path, params)
    open_results_dir(reports)
    with atomic_dir(reports / "figures", "report") as tmp:
        draw_figures(reports, thesis_path, objects_dir, views_dir, tmp, settings)
    with atomic_file(reports / "REPORT.md") as tmp:
        tmp.write_text(text)
    write_json(metrics, reports / "metrics.json")
    return metrics
