"""Pictures for people: a partial cloud over its fitted DSQs, from two viewpoints."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface

#: Two views a quarter-turn-and-a-half apart, so the unseen side of the cloud shows in one.
VIEWS: tuple[tuple[float, float], ...] = ((25.0, -60.0), (25.0, 120.0))


def cloud_and_shapes_png(points: np.ndarray, dsqs: Sequence[DSQ], path: str | Path,
                         title: str = "", surface_points: int = 1500) -> None:
    """Write a PNG: ``points`` (n, 3) in black over area-uniform samples of each DSQ's surface
    (one colour per part), same frame, two viewpoints side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    surfaces = [sample_surface(d, surface_points, rng)[0] for d in dsqs]
    everything = np.concatenate([points, *surfaces]) if surfaces else points
    centre = (everything.min(0) + everything.max(0)) / 2
    half = (everything.max(0) - everything.min(0)).max() / 2 * 1.05
    shown = points[rng.permutation(len(points))[:4000]]
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(10, 5))
    for i, (elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        for j, s in enumerate(surfaces):
            ax.scatter(*s.T, s=2, alpha=0.25, color=colours(j % 10), label=dsqs[j].label or f"part {j}")
        ax.scatter(*shown.T, s=1, color="black", label="observed")
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev, azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        if i == 0:
            ax.legend(loc="upper left", fontsize=7, markerscale=4)
    if title:
        fig.suptitle(title)
    save_png(fig, path)
