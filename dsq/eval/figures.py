"""The evaluation's figures: per-class IoU bars (ours beside the thesis's) and a gallery of
shaded estimates over the ground truth, with the observed points on top."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.eval.samples import EvalSample
from dsq.eval.tables import TABLE_METHODS
from dsq.eval.thesis import thesis_mean, thesis_value
from dsq.shape.primitive import primitives_from_json
from dsq.visualise import dsqs_mesh, frame_axes, shade_mesh, view_direction

#: Display names of the methods.
LABELS = {"sdsfn": "SDSFN", "optim": "optimisation", "sdsfn_refined": "SDSFN + refinement",
          "sdsfn_vis": "SDSFN + visibility", "optim_vis": "optimisation + visibility",
          "dsqnet": "DSQNet (seg. + SDSFN)", "icp": "multi-start ICP", "dsqnet_vis": "DSQNet + visibility",
          "hull": "visible points' convex hull", "box": "visible points' oriented box"}
TITLES = {"primitives": "Table 4.1 — single primitives", "objects": "Table 4.2 — all twelve classes"}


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
        methods = TABLE_METHODS[table]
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
                       label=f"{LABELS[method]} (thesis)")
                for xi, r, v in zip(offset, rows, values):
                    if v is not None:
                        ax.text(xi, v + 0.015, f"{r[f'{method}_iou_mean'] - v:+.2f}", ha="center",
                                va="bottom", fontsize=6, rotation=90, color=colour)
            else:
                ax.bar(offset, [r[f"{method}_iou_mean"] for r in rows], width, color=colour,
                       yerr=[r[f"{method}_iou_std"] for r in rows], capsize=2, label=LABELS[method])
        ax.set_xticks(x, [c.replace("_", "\n") for c in classes], fontsize=8)
        ax.set_ylim(0, 1.3)  # room above the bars for the differences and the legend
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_ylabel("voxel IoU")
        ax.set_title(f"{TITLES[table]} ({rows[-1]['count']} samples)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8, ncol=len(bars), loc="upper left")
    save_png(fig, path)


#: The methods a gallery shows, best first (the refinement-only row adds little to look at).
GALLERY_METHODS = {"primitives": ("sdsfn_vis", "sdsfn", "optim_vis", "optim"),
                   "objects": ("dsqnet_vis", "dsqnet", "icp")}


def gallery(samples: Sequence[EvalSample], rows: Sequence[dict[str, Any]], table: str, path: Path,
            per_class: int, root: Path = Path(".")) -> None:
    """A grid of shaded renders: one column per shown sample (the first ``per_class`` of each
    class in the table), one row per method of :data:`GALLERY_METHODS`. Each panel shows the
    estimate (coloured) over the ground-truth mesh (translucent grey) and the observed points
    (black), from a viewpoint 60° round from the camera's so that the unseen side shows, with
    the sample's IoU in the corner."""
    from dsq.objects.mesh_io import load_labelled_mesh

    plt = _pyplot()
    methods = [m for m in GALLERY_METHODS.get(table, TABLE_METHODS[table])]
    by_key = {(r["sample_id"], r["method"]): r for r in rows if r["table"] == table}
    chosen: list[EvalSample] = []
    seen: dict[str, int] = {}
    for s in samples:
        if (s.sample_id, methods[0]) in by_key and seen.get(s.cls, 0) < per_class:
            chosen.append(s)
            seen[s.cls] = seen.get(s.cls, 0) + 1
    if not chosen:
        return
    size = 1.9
    fig = plt.figure(figsize=(size * len(chosen) + 0.8, size * len(methods) + 0.5))
    grid = fig.add_gridspec(len(methods), len(chosen), left=0.8 / (size * len(chosen) + 0.8), right=0.995,
                            top=1 - 0.45 / (size * len(methods) + 0.5), bottom=0.005, wspace=0.02, hspace=0.04)
    colours = plt.get_cmap("tab10")
    for j, s in enumerate(chosen):
        truth = load_labelled_mesh(Path(root) / s.mesh)
        shown = s.points[np.random.default_rng(0).permutation(len(s.points))[:600]]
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
                         LABELS[m].replace(" + ", "\n+ "), fontsize=10, va="center", rotation=90)
    save_png(fig, path, dpi=72, tight=False)
