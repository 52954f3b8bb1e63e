"""A lever measured and not adopted: squareness restarts chosen by the view's data terms.

    python -m benchmarks.squareness [--every 4] [--ood-views 1]

On large boxes (a 10–18 cm cube, a Jenga block) the networks, trained on boxes with a side of
at most 6.5 cm, return rounded shapes (e1, e2 ≈ 0.8–1.0), and the
visibility refinement, anchored to that start, keeps them round. This benchmark tries the
obvious repair: every part is also refined from the two other profiles of {box (0.2, 0.2),
cylinder (0.2, 1), ellipsoid (1, 1)} (sizes cut to the part's points for the squarer ones),
beside the network's union and its tube hypotheses, all in one batch, and each part takes the
alternative with the lowest data terms (surface, free space, silhouette, table), as the tube
hypotheses do (:func:`dsq.estimate.hypotheses.refine_with_hypotheses`).

Prints the mean voxel IoU (64³) of DSQNet + visibility with and without the restarts on the
out-of-distribution samples of both protocols (``--ood-views`` per mesh) and on every
``--every``-th test sample of the twelve classes, the median time per sample, and the
hardware. The figures are in docs/evaluation.md ("Levers").
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from benchmarks.data_pipeline import hardware
from dsq.config import load_params
from dsq.estimate.hypotheses import tube_hypothesis
from dsq.estimate.recognition import Recogniser, part_score
from dsq.estimate.visibility import REFINE_LR, REFINE_STEPS, ViewEvidence, refine_runs, view_evidence
from dsq.metrics.iou import iou_dsqs_mesh
from dsq.shape.primitive import DSQ

#: The three profiles (e1, e2) a part restarts from: box, cylinder, ellipsoid.
CORNERS = np.array([(0.2, 0.2), (0.2, 1.0), (1.0, 1.0)])


def squareness_restarts(dsq: DSQ, points: np.ndarray) -> list[DSQ]:
    """``dsq`` restarted at the two corners of :data:`CORNERS` farthest from its (e1, e2); a
    squarer profile's sizes cut to the extent of ``points`` (n, 3) in the part's frame."""
    params, pose = np.asarray(dsq.params, float), np.asarray(dsq.pose, float)
    reach = np.abs((points - pose[:3, 3]) @ pose[:3, :3]).max(axis=0)
    nearest = int(np.argmin(np.linalg.norm(CORNERS - params[3:5], axis=1)))
    out = []
    for i, corner in enumerate(CORNERS):
        if i == nearest:
            continue
        p = params.copy()
        p[3:5] = corner
        if corner.sum() < params[3:5].sum():
            p[:3] = np.minimum(params[:3], np.maximum(reach, 1e-3))
        out.append(DSQ(p, pose.copy(), label=dsq.label))
    return out


def refine(points: np.ndarray, labels: np.ndarray, dsqs: Sequence[DSQ], viewpoint: np.ndarray,
           evidence: ViewEvidence, restarts: bool) -> list[DSQ]:
    """The tube hypotheses (and with ``restarts`` the squareness restarts) of every part, one
    batch, each part the alternative with the lowest data terms."""
    runs, replaced = [list(dsqs)], []
    for index, part in enumerate(np.unique(labels)):
        mine = points[labels == part]
        alternatives = [tube_hypothesis(mine, viewpoint, dsqs[index].label)]
        if restarts:
            alternatives += squareness_restarts(dsqs[index], mine)
        for alternative in alternatives:
            if alternative is not None:
                runs.append(list(dsqs[:index]) + [alternative] + list(dsqs[index + 1:]))
                replaced.append(index)
    refined, data = refine_runs(runs, evidence, REFINE_STEPS, REFINE_LR)
    chosen, best = list(refined[0]), np.full(len(dsqs), data[0])
    for run, index in enumerate(replaced, start=1):
        if data[run] < best[index]:
            chosen[index], best[index] = refined[run][index], data[run]
    for part, dsq in zip(np.unique(labels), chosen):
        dsq.score = part_score(points[labels == part], dsq)
    return chosen


def _samples(params: dict[str, Any], every: int, ood_views: int) -> list[tuple[str, np.ndarray, np.ndarray, Any, Any]]:
    from dsq.eval.external import external_samples
    from dsq.eval.samples import test_samples
    from dsq.render.settings import RenderSettings

    out = [(s.sample_id, s.points, s.camera, s.table, s.mesh)
           for s in external_samples(params["seed"], ood_views, RenderSettings.from_params(params))]
    tests = test_samples(Path("data/objects"), Path("data/views"), params["seed"], 1)[::every]
    return out + [(f"objects/{s.sample_id}", s.points, s.camera, None, Path(s.mesh)) for s in tests]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=4, help="every k-th test sample of the twelve classes")
    parser.add_argument("--ood-views", type=int, default=1, help="views per out-of-distribution mesh and protocol")
    args = parser.parse_args()
    torch.set_num_threads(1)
    params = load_params("params.yaml")
    recogniser = Recogniser.load("data/models", "cpu", params["seed"])
    scores: dict[str, dict[bool, list[float]]] = {}
    seconds: dict[bool, list[float]] = {False: [], True: []}
    for sample_id, points, camera, table, mesh in _samples(params, args.every, args.ood_views):
        labels = recogniser.segment(points)
        with torch.no_grad():
            parts = recogniser.fit_parts(points, labels)
        evidence = view_evidence(points, camera, seed=params["seed"], table=table)
        group = sample_id.split("/")[0]
        for restarts in (False, True):
            start = time.perf_counter()
            dsqs = refine(points, labels, parts, camera, evidence, restarts)
            seconds[restarts].append(time.perf_counter() - start)
            scores.setdefault(group, {False: [], True: []})[restarts].append(iou_dsqs_mesh(dsqs, mesh, 64))
    print(f"{'samples':12s} {'n':>4s} {'without':>8s} {'with':>8s} {'change':>8s}")
    for group, by in scores.items():
        without, with_ = np.mean(by[False]), np.mean(by[True])
        print(f"{group:12s} {len(by[False]):4d} {without:8.3f} {with_:8.3f} {with_ - without:+8.3f}")
    print(f"refinement median: {1000 * np.median(seconds[False]):.0f} ms without, "
          f"{1000 * np.median(seconds[True]):.0f} ms with; {hardware()}")


if __name__ == "__main__":
    main()
