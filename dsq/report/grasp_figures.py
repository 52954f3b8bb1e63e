"""The grasping stage's figures: success rate per object and method with Wilson intervals
(one panel per trial set), and one trial at the moment of the grasp."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.methods import HEADLINE, METHODS
from dsq.seeding import rng_for


def success_bars(rows: Sequence[dict[str, Any]], methods: Sequence[str], path: Path) -> None:
    """Grouped bars of the success rate of each method per object (and ``all``), with the
    Wilson 95 % interval as error bars, one panel per trial set; ``rows`` as from
    :func:`dsq.trials.grasp_stage.summarise_trials`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(dict.fromkeys(r["set"] for r in rows))
    widest = max(len({r["object"] for r in rows if r["set"] == s}) for s in sets)
    fig, axes = plt.subplots(len(sets), 1, squeeze=False,
                             figsize=(min(18.0, max(8.0, 0.22 * widest * max(1, len(methods)))), 3.6 * len(sets)))
    width = 0.8 / max(1, len(methods))
    colours = plt.get_cmap("tab10")
    for ax, set_name in zip(axes[:, 0], sets):
        in_set = [r for r in rows if r["set"] == set_name]
        objects = list(dict.fromkeys(r["object"] for r in in_set))
        by_key = {(r["object"], r["method"]): r for r in in_set}
        x = np.arange(len(objects))
        for j, m in enumerate(methods):
            rates = np.array([by_key[(o, m)]["rate"] if (o, m) in by_key else np.nan for o in objects])
            low = np.array([by_key[(o, m)]["wilson_low"] if (o, m) in by_key else np.nan for o in objects])
            high = np.array([by_key[(o, m)]["wilson_high"] if (o, m) in by_key else np.nan for o in objects])
            ax.bar(x - 0.4 + (j + 0.5) * width, rates, width, color=colours(j), label=METHODS[m].label if m in METHODS else m,
                   yerr=np.clip(np.stack([rates - low, high - rates]), 0.0, None), capsize=1.5)  # rounding
        ax.set_xticks(x, [o.replace("_", "\n") for o in objects], fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        ax.set_title(f"{set_name}: success per object (Wilson 95 % intervals)", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=min(len(methods), 6), loc="lower left")
    save_png(fig, path)


def pick_trial(rows: Sequence[dict[str, Any]], method: str = HEADLINE["trials"],
               prefer: Sequence[str] = ("mug", "hammer", "padlock")) -> dict[str, Any] | None:
    """The trial row to draw: the first successful ``method`` trial of the first object in
    ``prefer`` that has one, else of any object; None when ``method`` never succeeded."""
    wins = [r for r in rows if r["method"] == method and r["success"]]
    for name in prefer:
        for r in wins:
            if r["object"] == name:
                return r
    return wins[0] if wins else None


def trial_figure(log: Any, path: Path, title: str) -> None:
    """One trial at the moment of the grasp: the observed cloud (black), the estimated DSQs
    (blue) and the Panda hand at the chosen grasp, opened to its planned width (orange), from
    two viewpoints. ``log`` is a :class:`dsq.trial_log.TrialLog`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.spatial import ConvexHull

    from dsq.grasp.hand import grasp_openings, load_panda_hand
    from dsq.visualise import dsqs_mesh, frame_axes, shade_mesh, view_direction

    chosen = log.grasps.get("chosen")
    if chosen is None:
        raise ValueError("trial_figure needs a trial with a chosen grasp")
    hand = load_panda_hand()
    pose = np.asarray(chosen["pose"], dtype=np.float64)
    links = hand.link_vertices(pose[None], grasp_openings(np.array([chosen["width"]]), hand))
    hulls = [(v[0], ConvexHull(v[0]).simplices) for v in links]
    estimate = dsqs_mesh(log.primitives) if log.primitives else None
    cloud = np.asarray(log.cloud, dtype=np.float64)
    shown = cloud[rng_for(0).permutation(len(cloud))[:2500]]
    everything = np.concatenate([shown, *(v for v, _ in hulls)])
    centre = (everything.min(0) + everything.max(0)) / 2
    half = float((everything.max(0) - everything.min(0)).max()) / 2 * 1.05
    fig = plt.figure(figsize=(10, 5))
    for k, (elev, azim) in enumerate(((30.0, -50.0), (15.0, 40.0))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        view = view_direction(elev, azim)
        if estimate is not None:
            shade_mesh(ax, *estimate, np.array([0.25, 0.45, 0.8]), 0.7, view)
        for vertices, faces in hulls:
            shade_mesh(ax, vertices, faces, np.array([0.95, 0.55, 0.15]), 0.9, view)
        ax.scatter(*shown.T, s=0.8, color="black", alpha=0.7, depthshade=False)
        frame_axes(ax, centre, half, elev, azim)
    fig.suptitle(title + "\nblack: observed cloud · blue: estimated DSQs · orange: Panda hand at the chosen grasp",
                 fontsize=10)
    save_png(fig, path, dpi=80)
