"""Alternative part hypotheses, chosen by the visibility-consistent objective.

SDSFN regresses one DSQ per part in a single pass. On strongly bent parts (a truncated torus of
more than about a half turn, a mug handle, a padlock shackle) it often returns a fat, barely bent
blob: from one side such a part looks like a flat crescent, and the mean of the shapes that fit
it is straight. Gradient descent from that blob cannot find the bend either, since every small
step towards it first makes the fit worse.

A bent tube has a closed-form start instead. Fit a plane to the part's points, a circle to their
projection onto it (Kåsa's algebraic fit), take the arc that the points cover, and place a DSQ
tube of curvature 1/R along it. The visible points lie on the camera's side of the tube, so
the tube's centre line is moved away from the camera by one tube radius.

:func:`refine_with_hypotheses` refines the network's union and, for every part whose points look
like an arc, the union with that part replaced by its tube, all in one batch
(:func:`dsq.estimate.visibility.refine_runs`; :func:`refine_objects` does so for several objects in one
batch). A part takes the tube only where that run's data terms
(surface, free space, silhouette, and the table where it is known) come out lower than those of the network's run. The prior
is left out of this comparison because each run is anchored to its own start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import (
    REFINE_LR,
    REFINE_STEPS,
    ViewEvidence,
    VisibilityWeights,
    refine_many,
    view_evidence,
)
from dsq.shape.primitive import DSQ

__all__ = ["ArcFit", "fit_arc", "tube_hypothesis", "refine_with_hypotheses", "ObjectView", "refine_objects"]

#: Fewest points for which a circle fit is tried.
MIN_ARC_POINTS = 20
#: Smallest arc (rad) that counts as bent: below a quarter turn, SDSFN's own bending is reliable.
MIN_ARC = np.pi / 2
#: Largest RMS deviation of the points' in-plane radius from the circle, relative to its radius:
#: an annulus passes, the filled disc of a sphere's or a cylinder end's cap (RMS ≈ 0.4 R) does not.
MAX_RADIAL_SPREAD = 0.3
#: Largest tube radius relative to the circle's: a thicker "tube" is a blob, not a ring.
MAX_TUBE_RATIO = 0.6
#: Squareness of the tube's start: flat ends (e1) and a round cross-section (e2), as a truncated
#: torus, a handle or a shackle has.
TUBE_E1, TUBE_E2 = 0.2, 1.0


@dataclass(frozen=True)
class ArcFit:
    """A circle through a part's points: ``centre`` (3,), ``normal`` (3,) unit, ``radius`` R (m),
    the covered ``arc`` (rad), the unit in-plane direction ``middle`` (3,) from the centre to the
    middle of the arc, the tube radius ``tube`` (m), the RMS deviation ``radial_spread`` (m) of
    the points' in-plane radius from R, and whether the points look like an arc (``plausible``)."""

    centre: np.ndarray
    normal: np.ndarray
    radius: float
    arc: float
    middle: np.ndarray
    tube: float
    radial_spread: float

    @property
    def plausible(self) -> bool:
        return bool(self.arc >= MIN_ARC and self.radial_spread <= MAX_RADIAL_SPREAD * self.radius
                    and self.tube <= MAX_TUBE_RATIO * self.radius)


def _half_spread(values: np.ndarray) -> float:
    """Half the 10–90 % range of ``values`` (n,), divided by 0.8 so that uniform samples of
    [−r, r] give r: robust to a few stray points."""
    return float((np.percentile(values, 90) - np.percentile(values, 10)) / 2 / 0.8)


def fit_arc(points: np.ndarray, viewpoint: np.ndarray) -> ArcFit | None:
    """The circle of a part's ``points`` (n, 3) seen from ``viewpoint`` (3,), same frame; None
    when there are too few points or they lie on a line."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < MIN_ARC_POINTS:
        return None
    mean = points.mean(axis=0)
    centred = points - mean
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    e1, e2, normal = axes
    x, y, height = centred @ e1, centred @ e2, centred @ normal
    # Kåsa: x² + y² = 2 cx x + 2 cy y + c, linear in (cx, cy, c); R² = c + cx² + cy².
    design = np.stack([2 * x, 2 * y, np.ones_like(x)], axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(design, x * x + y * y, rcond=None)
    radius_sq = c + cx * cx + cy * cy
    if not np.isfinite(radius_sq) or radius_sq <= 0:
        return None
    radius = float(np.sqrt(radius_sq))
    rho = np.hypot(x - cx, y - cy)
    angles = np.sort(np.arctan2(y - cy, x - cx))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi]))
    widest = int(np.argmax(gaps))
    arc = float(2 * np.pi - gaps[widest])
    middle_angle = angles[(widest + 1) % len(angles)] + arc / 2  # the arc begins after the widest gap
    middle = np.cos(middle_angle) * e1 + np.sin(middle_angle) * e2
    # The points cover the tube's width in the plane (seen from above) or across it (from the side).
    tube = max(_half_spread(rho - radius), _half_spread(height))
    view = mean - np.asarray(viewpoint, dtype=np.float64)
    view /= max(np.linalg.norm(view), 1e-12)
    centre = mean + cx * e1 + cy * e2 + tube * view  # the centre line lies behind the seen surface
    return ArcFit(centre, normal, radius, arc, middle, tube, float(np.sqrt(np.mean((rho - radius) ** 2))))


def tube_hypothesis(points: np.ndarray, viewpoint: np.ndarray, label: str | None = None) -> DSQ | None:
    """A bent DSQ tube (params (8,), pose (4, 4)) along the arc that ``points`` (n, 3) cover,
    or None when they do not look like an arc (:attr:`ArcFit.plausible`).

    The DSQ's z axis is the arc's tangent at its middle and its x axis points to the circle's
    centre, the direction a DSQ bends in at alpha = 0; b = 1/R, a3 = R·arc/2 (half the arc's
    length, capped so that the bend stays under ±0.95π), a1 = a2 = the tube radius.
    """
    arc = fit_arc(points, viewpoint)
    if arc is None or not arc.plausible:
        return None
    x_axis = -arc.middle
    z_axis = np.cross(arc.normal, arc.middle)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)
    pose[:3, 3] = arc.centre + arc.radius * arc.middle
    half_length = min(arc.radius * arc.arc / 2, 0.94 * np.pi * arc.radius, 0.3)
    tube = float(np.clip(arc.tube, 0.005, 0.3))
    params = np.array([tube, tube, half_length, TUBE_E1, TUBE_E2, 0.0, 1.0 / arc.radius, 0.0])
    return DSQ(params, pose, label=label)


def refine_with_hypotheses(points: np.ndarray, labels: np.ndarray, dsqs: Sequence[DSQ], viewpoint: np.ndarray,
                           steps: int = REFINE_STEPS, lr: float = REFINE_LR,
                           weights: VisibilityWeights = VisibilityWeights(),
                           tubes: bool = True, evidence: ViewEvidence | None = None,
                           table: TablePlane | None = None) -> list[DSQ]:
    """Refine ``dsqs`` (one per label of ``labels`` (n,), in sorted label order, in the frame of
    ``points`` (n, 3)) against the view from ``viewpoint`` (3,), with a tube hypothesis tried for
    every part whose points cover an arc (``tubes=False``: the network's union alone, as
    :func:`dsq.estimate.visibility.refine_union`). ``evidence``: the view's
    :func:`~dsq.estimate.visibility.view_evidence`, when the caller already has it; else it is
    built here, with the support plane ``table`` (same frame, None: unknown). Labels and scores
    are kept."""
    dsqs = list(dsqs)
    if not dsqs:
        return []
    evidence = view_evidence(points, viewpoint, table=table) if evidence is None else evidence
    return refine_objects([ObjectView(points, labels, dsqs, viewpoint, evidence)], steps, lr, weights, tubes)[0]


@dataclass(frozen=True)
class ObjectView:
    """One object to refine: its ``points`` (n, 3) and their part ``labels`` (n,), its start
    ``dsqs`` (one per label, sorted label order), the ``viewpoint`` (3,) and the view's
    ``evidence`` (:func:`~dsq.estimate.visibility.view_evidence`), all in the cloud's frame."""

    points: np.ndarray
    labels: np.ndarray
    dsqs: Sequence[DSQ]
    viewpoint: np.ndarray
    evidence: ViewEvidence


def _alternatives(view: ObjectView, tubes: bool) -> tuple[list[list[DSQ]], list[int]]:
    """The unions to refine for ``view``: the network's first, then one per part whose points
    cover an arc with that part replaced by its tube; and the index of each replaced part."""
    dsqs = list(view.dsqs)
    runs, replaced = [dsqs], []
    if tubes:
        for index, part in enumerate(np.unique(view.labels)):
            tube = tube_hypothesis(view.points[view.labels == part], view.viewpoint, dsqs[index].label)
            if tube is not None:
                runs.append(dsqs[:index] + [tube] + dsqs[index + 1:])
                replaced.append(index)
    return runs, replaced


def refine_objects(views: Sequence[ObjectView], steps: int = REFINE_STEPS, lr: float = REFINE_LR,
                   weights: VisibilityWeights = VisibilityWeights(), tubes: bool = True) -> list[list[DSQ]]:
    """:func:`refine_with_hypotheses` of several objects (:class:`ObjectView`, e.g. the objects
    of one scene) in one batch (:func:`dsq.estimate.visibility.refine_many`): each object's
    refined DSQs, as it gets them alone (to float32 rounding). Labels and scores are kept."""
    alternatives = [_alternatives(view, tubes) for view in views]
    results = refine_many([(runs, view.evidence) for view, (runs, _) in zip(views, alternatives)], steps, lr, weights)
    chosen_all = []
    for view, (_, replaced), (refined, data) in zip(views, alternatives, results):
        chosen = list(refined[0])
        for run, index in enumerate(replaced, start=1):
            if data[run] < data[0]:
                chosen[index] = refined[run][index]
        for original, dsq in zip(view.dsqs, chosen):
            dsq.label, dsq.score = original.label, original.score
        chosen_all.append(chosen)
    return chosen_all
