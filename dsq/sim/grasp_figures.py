"""The grasping stage's figure: success rate per object and method with Wilson intervals."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png

LABELS = {"sdsfn": "SDSFN (ours)", "gt": "ground truth (upper bound)", "raw": "raw points", "optim": "optimisation"}


def success_bars(rows: Sequence[dict[str, Any]], methods: Sequence[str], path: Path) -> None:
    """Grouped bars of the success rate of each method per object (and ``all``), with the
    Wilson 95 % interval as error bars; ``rows`` as from
    :func:`dsq.sim.grasp_stage.summarise_trials`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objects = list(dict.fromkeys(r["object"] for r in rows))
    by_key = {(r["object"], r["method"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(min(16.0, max(8.0, 0.25 * len(objects) * max(1, len(methods)))), 4.5))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(objects))
    colours = plt.get_cmap("tab10")
    for j, m in enumerate(methods):
        rates = np.array([by_key[(o, m)]["rate"] if (o, m) in by_key else np.nan for o in objects])
        low = np.array([by_key[(o, m)]["wilson_low"] if (o, m) in by_key else np.nan for o in objects])
        high = np.array([by_key[(o, m)]["wilson_high"] if (o, m) in by_key else np.nan for o in objects])
        ax.bar(x - 0.4 + (j + 0.5) * width, rates, width, color=colours(j), label=LABELS.get(m, m),
               yerr=np.clip(np.stack([rates - low, high - rates]), 0.0, None), capsize=2)  # rounding
    ax.set_xticks(x, [o.replace("_", "\n") for o in objects], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("Simulated pick-and-place: success per object (Wilson 95 % intervals)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=len(methods), loc="lower left")
    save_png(fig, path)
