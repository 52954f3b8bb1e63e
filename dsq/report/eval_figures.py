"""The evaluation's figures, drawn by stage ``report`` from the evaluation's files: per-class IoU
bars (ours beside the thesis's, from the summary CSVs) and a gallery of shaded estimates over
the ground truth with the observed points on top (from ``predictions.parquet``, the rendered
views and the meshes)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.methods import TABLE_TITLES, label, table_methods
from dsq.report.thesis import thesis_mean, thesis_value
from dsq.seeding import rng_for
from dsq.shape.primitive import primitives_from_json
from dsq.visualise import dsqs_mesh, frame_axes, shade_mesh, view_direction


@dataclass
class ShownSample:
    """One evaluated sample as a gallery shows it: ``points`` (n, 3) the partial cloud and
    ``camera`` (3,) the optical centre, both in the mesh frame; ``mesh`` the ground truth's path."""

    sample_id: str
    cls: str
    points: np.ndarray
    camera: np.ndarray
    mesh: Path


def shown_samples(rows: Sequence[dict[str, Any]], table: str, per_class: int, views_dir: Path, objects_dir: Path
                  ) -> list[ShownSample]:
    """The first ``per_class`` samples of each class of ``table`` in prediction order (rows of
    ``predictions.parquet``), read back from the rendered views (``views_dir``) and meshes."""
    from dsq.render.store import read_views

    chosen: dict[str, dict[str, Any]] = {}
    seen: dict[str, int] = {}
    for r in rows:
        if r["table"] != table or r["sample_id"] in chosen or seen.get(r["class"], 0) >= per_class:
            continue
        chosen[r["sample_id"]] = r
        seen[r["class"]] = seen.get(r["class"], 0) + 1
    out = []
    for r in chosen.values():
        view = {v.view: v for v in read_views(views_dir / f"{r['object_id']}.parquet")}[int(r["view"])]
        out.append(ShownSample(r["sample_id"], r["class"], view.points.astype(np.float64), view.camera_centre.copy(),
                               objects_dir / "meshes" / Path(r["mesh"]).name))
    return out


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def iou_bars(summaries: dict[str, list[dict[str, Any]]], thesis: dict[str, Any], path: Path) -> None:
    """Grouped bars of mean IoU (± one standard deviation) per class and method, one panel per
    table; the thesis's value of a method, where given, as a hatched bar beside ours, labelled
    with the difference (ours − thesis)."""
    plt = _pyplot()
    tables = [t for t in ("primitives", "objects") if summaries.get(t)]
    fig, axes = plt.subplots(len(tables), 1, figsize=(13, 4.2 * len(tables)), squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, table in zip(axes[:, 0], tables):
        rows = summaries[table]
        classes = [r["class"] for r in rows]
        methods = table_methods(table)
        bars = [(m, False) for m in methods]
        bars += [(m, True) for m in methods if any(thesis_value(thesis, table, m, c) is not None for c in classes)]
        width = 0.8 / len(bars)
        x = np.arange(len(classes))
        for j, (method, theirs) in enumerate(bars):
            colour = colours(list(methods).index(method))
            offset = x - 0.4 + (j + 0.5) * width
            if theirs:
                values = [thesis_mean(thesis, table, method) if c == "all" else thesis_value(thesis, table, method, c)
                          for c in classes]
                heights = [np.nan if v is None else v for v in values]
                ax.bar(offset, heights, width, color="white", edgecolor=colour, hatch="//",
                       label=f"{label(method)} (thesis)")
                for xi, r, v in zip(offset, rows, values):
                    if v is not None:
                        ax.text(xi, v + 0.015, f"{r[f'{method}_iou_mean'] - v:+.2f}", ha="center",
                                va="bottom", fontsize=6, rotation=90, color=colour)
            else:
                ax.bar(offset, [r[f"{method}_iou_mean"] for r in rows], width, color=colour,
                       yerr=[r[f"{method}_iou_std"] for r in rows], capsize=2, label=label(method))
        ax.set_xticks(x, [c.replace("_", "\n") for c in classes], fontsize=8)
        ax.set_ylim(0, 1.3)  # room above the bars for the differences and the legend
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_ylabel("voxel IoU")
        ax.set_title(f"{TABLE_TITLES[table]} ({rows[-1]['count']} samples)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8, ncol=len(bars), loc="upper left")
    save_png(fig, path)


#: The methods a gallery shows, best first (the refinement-only row adds little to look at).
GALLERY_METHODS = {"primitives": ("sdsfn_vis", "sdsfn", "optim_vis", "optim"),
                   "objects": ("dsqnet_vis", "dsqnet", "icp")}


def gallery(samples: Sequence[ShownSample], rows: Sequence[dict[str, Any]], table: str, path: Path) -> None:
    """A grid of shaded renders: one column per sample of ``samples`` (:func:`shown_samples`),
    one row per method of :data:`GALLERY_METHODS`. Each panel shows the estimate (coloured)
    over the ground-truth mesh (translucent grey) and the observed points (black), from a
    viewpoint 60° round from the camera's so that the unseen side shows, with the sample's IoU
    in the corner."""
    from dsq.objects.mesh_io import load_labelled_mesh

    plt = _pyplot()
    methods = [m for m in GALLERY_METHODS.get(table, table_methods(table))]
    by_key = {(r["sample_id"], r["method"]): r for r in rows if r["table"] == table}
    chosen = list(samples)
    if not chosen:
        return
    size = 1.9
    fig = plt.figure(figsize=(size * len(chosen) + 0.8, size * len(methods) + 0.5))
    grid = fig.add_gridspec(len(methods), len(chosen), left=0.8 / (size * len(chosen) + 0.8), right=0.995,
                            top=1 - 0.45 / (size * len(methods) + 0.5), bottom=0.005, wspace=0.02, hspace=0.04)
    colours = plt.get_cmap("tab10")
    for j, s in enumerate(chosen):
        truth = load_labelled_mesh(s.mesh)
        shown = s.points[rng_for(0).permutation(len(s.points))[:600]]
        lo, hi = truth.vertices.min(0), truth.vertices.max(0)
        centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2 * 1.15
        d = s.camera - centre
        azim = float(np.degrees(np.arctan2(d[1], d[0]))) + 60.0
        elev = float(np.degrees(np.arctan2(d[2], np.hypot(d[0], d[1])))) + 15.0
        view = view_direction(elev, azim)
        for i, m in enumerate(methods):
            ax = fig.add_subplot(grid[i, j], projection="3d")
            r = by_key.get((s.sample_id, m))
            shade_mesh(ax, truth.vertices, truth.faces, np.array([0.6, 0.6, 0.6]), 0.18, view)
            if r is not None:
                estimate = primitives_from_json(r["primitives"])
                if estimate:
                    vertices, faces = dsqs_mesh(estimate)
                    shade_mesh(ax, vertices, faces, np.asarray(colours(list(methods).index(m))), 0.75, view)
                ax.text2D(0.03, 0.04, f"IoU {r['iou']:.2f}", transform=ax.transAxes, fontsize=10,
                          fontweight="bold")
            ax.scatter(*shown.T, s=0.6, color="black", alpha=0.6, depthshade=False)
            frame_axes(ax, centre, half, elev, azim)
            if i == 0:
                ax.set_title(s.cls.replace("_", " "), fontsize=11)
            if j == 0:
                fig.text(0.004, 1 - (i + 0.5) / len(methods) * (1 - 0.45 / (size * len(methods) + 0.5)),
                         label(m).replace(" + ", "\n+ "), fontsize=10, va="center", rotation=90)
    save_png(fig, path, dpi=72, tight=False)
