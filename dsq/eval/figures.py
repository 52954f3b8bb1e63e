"""The evaluation's figures: per-class IoU bars (ours beside the thesis's) and a gallery of
partial cloud / ground truth / each method's estimate."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.eval.samples import EvalSample
from dsq.eval.tables import TABLE_METHODS
from dsq.eval.thesis import thesis_value
from dsq.shape.primitive import DSQ, primitives_from_json
from dsq.shape.surface import sample_surface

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
    table; the thesis's value of a method, where given, as a hatched bar beside ours."""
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
                values = [thesis_value(thesis, table, method, c) for c in classes]
                heights = [np.nan if v is None else v for v in values]
                ax.bar(offset, heights, width, color="white", edgecolor=colour, hatch="//",
                       label=f"{LABELS[method]} (thesis)")
            else:
                ax.bar(offset, [r[f"{method}_iou_mean"] for r in rows], width, color=colour,
                       yerr=[r[f"{method}_iou_std"] for r in rows], capsize=2, label=LABELS[method])
        ax.set_xticks(x, [c.replace("_", "\n") for c in classes], fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_ylabel("voxel IoU")
        ax.set_title(f"{TITLES[table]} ({rows[-1]['count']} samples)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8, ncol=len(bars), loc="upper left")
    save_png(fig, path)


def _surface_of(dsqs: Sequence[DSQ], count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [sample_surface(d, count, rng)[0] for d in dsqs]


def gallery(samples: Sequence[EvalSample], rows: Sequence[dict[str, Any]], table: str, path: Path,
            per_class: int, surface_points: int = 500) -> None:
    """One row per shown sample (the first ``per_class`` samples of each class in the table):
    the partial cloud, the ground-truth parts, then each method's estimate with its IoU, all
    from one viewpoint 60° round from the camera's, so both the seen and the unseen side show."""
    plt = _pyplot()
    methods = TABLE_METHODS[table]
    by_key = {(r["sample_id"], r["method"]): r for r in rows if r["table"] == table}
    chosen: list[EvalSample] = []
    seen: dict[str, int] = {}
    for s in samples:
        if (s.sample_id, methods[0]) in by_key and seen.get(s.cls, 0) < per_class:
            chosen.append(s)
            seen[s.cls] = seen.get(s.cls, 0) + 1
    if not chosen:
        return
    columns = 2 + len(methods)
    fig = plt.figure(figsize=(2.4 * columns, 2.4 * len(chosen)))
    colours = plt.get_cmap("tab10")
    for i, s in enumerate(chosen):
        shown = s.points[np.random.default_rng(0).permutation(len(s.points))[:1500]]
        panels: list[tuple[str, list[np.ndarray] | None]] = [("partial cloud", None),
                                                             ("ground truth", _surface_of(s.parts, surface_points))]
        for m in methods:
            r = by_key[(s.sample_id, m)]
            panels.append((f"{LABELS[m]}\nIoU {r['iou']:.2f}", _surface_of(primitives_from_json(r["primitives"]), surface_points)))
        everything = np.concatenate([shown] + (panels[1][1] or []))
        centre = (everything.min(0) + everything.max(0)) / 2
        half = (everything.max(0) - everything.min(0)).max() / 2 * 1.1
        # Look from the camera's side: azimuth/elevation of the camera direction.
        d = s.camera - centre
        azim = float(np.degrees(np.arctan2(d[1], d[0])))
        elev = float(np.degrees(np.arctan2(d[2], np.hypot(d[0], d[1]))))
        for j, (title, surfaces) in enumerate(panels):
            ax = fig.add_subplot(len(chosen), columns, i * columns + j + 1, projection="3d")
            if surfaces is None:
                ax.scatter(*shown.T, s=0.5, color="black")
            else:
                for k, surface in enumerate(surfaces):
                    ax.scatter(*surface.T, s=1.0, alpha=0.8, color=colours(k % 10))
                ax.scatter(*shown.T, s=0.3, color="black", alpha=0.25)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(centre[2] - half, centre[2] + half)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev + 15.0, azim + 60.0)  # well off the camera axis, so the unseen side shows
            ax.set_axis_off()
            ax.set_title(f"{s.cls}: {title}" if j == 0 else title, fontsize=7)
    save_png(fig, path, dpi=80)
