"""Visibility-consistent refinement of a union of DSQs from one depth view.

A depth view says where the object *is* (the observed points) and also where it is *not*:
the space along every observed ray in front of its hit point, and the rays around the
silhouette that saw only what lies behind the object. SDSFN and the optimisation baseline use
the first kind of evidence only, which leaves the unseen side unbounded; this module adds the
second kind. Four terms, and a fifth where the table the object rests on is known, each
scale-free (distances divided by the cloud's RMS radius L):

- **surface**: pseudo-Huber of the radial distance of every observed point to the nearest part;
- **free space**: samples along the observed rays, from ``margin`` in front of each hit point
  towards the camera, must be outside every part: mean of relu(−d)² with d the union's signed
  radial distance (negative inside), a smooth, one-sided occupancy penalty;
- **silhouette**: points on every part's surface (a fixed grid of the superquadric's angles,
  deformed and posed), projected into the camera, must fall within a few pixels of an observed
  pixel: elsewhere the camera saw past the object. Mean of relu(gap − tolerance)², the gap
  taken in the image and scaled by depth to metres;
- **table** (only with a support plane, :class:`dsq.estimate.table.TablePlane`): the object lies
  above the plane and rests on it. Mean pseudo-Huber of how far the parts' surface points fall
  below the plane, plus pseudo-Huber of the height of the union's lowest surface point;
- **completion** (only with a shape completion, :mod:`dsq.completion`): samples the
  completion says the object fills must be inside the union, and samples around it that it
  says are empty must be outside: mean pseudo-Huber of relu(d) over the first and of
  relu(−d) over the second, d the union's signed radial distance over L;
- **prior**: squared distance, in the network's normalised output space, to the start.

:func:`refine_union` descends on all of them with Adam, all parts of a union at once
(:func:`refine_runs`: several alternative unions in one batch, see :mod:`dsq.estimate.hypotheses`;
:func:`refine_many`: the runs of several views, several objects of a scene, in one batch);
:func:`fit_with_visibility` is the optimisation baseline (several starts, one batch) with the
visibility terms added. Everything is deterministic: the samples are drawn by a generator
seeded with 0, and the descent has no randomness.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from dsq.cloud.frames import invert_transform
from dsq.cloud.viewpoint import ViewpointError
from dsq.estimate.evidence import (
    FREE_MARGIN,
    SILHOUETTE_TOLERANCE,
    RunEvidence,
    ViewEvidence,
    canonical_plane,
    view_evidence,
    with_completion,
)
from dsq.nets.sdsfn import A_MIN, decode, encode
from dsq.shape.deformation import deform, undeform
from dsq.shape.implicit import from_canonical, surface_radius, to_canonical
from dsq.shape.primitive import DSQ

__all__ = [
    "FREE_MARGIN",
    "SILHOUETTE_TOLERANCE",
    "ViewpointError",
    "VisibilityWeights",
    "ViewEvidence",
    "view_evidence",
    "union_signed_distance",
    "surface_grid",
    "silhouette_gap",
    "visibility_terms",
    "table_term",
    "canonical_plane",
    "with_completion",
    "REFINE_STEPS",
    "REFINE_LR",
    "refine_runs",
    "refine_many",
    "refine_union",
    "fit_with_visibility",
]

#: Signed distance of points that are past a taper's tip (outside by construction).
_OUTSIDE = 1.0
#: Adam steps and learning rate of the refinement. 14 steps at 0.014 score 0.827 on the
#: validation ablation against 0.831 for 20 at 0.01, in 95 ms instead of 131 ms per sample
#: (docs/recognition.md): the 150 ms recognition budget decides.
REFINE_STEPS, REFINE_LR = 14, 0.014
#: Pseudo-Huber scale of the surface term, relative to the cloud's RMS radius.
_HUBER = 0.02


@dataclass(frozen=True)
class VisibilityWeights:
    """Weights of the terms (0 switches a term off; ``table`` counts only where the evidence
    has a table)."""

    surface: float = 1.0
    free: float = 1.0
    silhouette: float = 1.0
    prior: float = 0.3
    table: float = 1.0
    completion: float = 1.0


#: The superquadric angles of the silhouette term's surface points: 12 latitudes × 24 longitudes.
_ETA, _OMEGA = (g.reshape(-1) for g in np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 12),
                                                    np.linspace(-np.pi, np.pi, 24, endpoint=False), indexing="ij"))


@functools.lru_cache(maxsize=4)
def _grid_factors(dtype: torch.dtype) -> tuple[tuple[torch.Tensor, torch.Tensor], ...]:
    """The constant halves of :func:`surface_grid`'s signed powers sign(t) |t|^e: for t = cos η,
    cos ω, sin ω and sin η at the grid, (sign(t), max(|t|, 1e-6)), each (1, M), in ``dtype``.
    Made once: the descent's cost is its count of ops, and these are 22 of them per step."""
    eta, omega = torch.as_tensor(_ETA, dtype=dtype), torch.as_tensor(_OMEGA, dtype=dtype)
    return tuple((torch.sign(t[None]), t[None].abs().clamp_min(1e-6))
                 for t in (torch.cos(eta), torch.cos(omega), torch.sin(omega), torch.sin(eta)))


def surface_grid(params: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Points (B, M, 3) on the posed, deformed surfaces of DSQs params (B, 8), poses (B, 4, 4),
    at a fixed grid of the superquadric angles (M = 288); differentiable in both."""
    (sign_ce, abs_ce), (sign_co, abs_co), (sign_so, abs_so), (sign_se, abs_se) = _grid_factors(params.dtype)
    e1, e2 = params[:, 3:4], params[:, 4:5]
    ce = sign_ce * abs_ce.pow(e1)
    u = torch.stack([params[:, 0:1] * ce * (sign_co * abs_co.pow(e2)),
                     params[:, 1:2] * ce * (sign_so * abs_so.pow(e2)),
                     params[:, 2:3] * (sign_se * abs_se.pow(e1))], dim=-1)
    return from_canonical(deform(u, params), pose)


def silhouette_gap(points: torch.Tensor, evidence: ViewEvidence) -> torch.Tensor:
    """How far (m, at each point's depth) points (..., 3) project outside the observed pixels
    plus the tolerance: (...,), 0 on or near the silhouette's inside."""
    local = (points - evidence.camera) @ evidence.axes.transpose(-1, -2)
    depth = local[..., 2].clamp_min(1e-3)
    uv = local[..., :2] / depth[..., None]
    nearest = evidence.nearest_pixels(uv)
    gap = torch.sqrt((uv - nearest).pow(2).sum(-1) + 1e-12)
    return torch.relu(gap - evidence.tolerance) * depth


def _per_part(points: torch.Tensor, runs: int, parts: int) -> torch.Tensor:
    """``points`` shared by every run (m, 3), or one set per run (R, m, 3), as one set per part
    of every run: (R · K, m, 3), runs major."""
    if points.dim() == 2:
        return points.expand(runs * parts, -1, -1)
    return points[:, None].expand(-1, parts, -1, -1).reshape(runs * parts, -1, 3)


def _mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean over the last axis of ``values`` (R, M), over the entries ``mask`` (R, M) keeps."""
    if mask is None:
        return values.mean(-1)
    return torch.where(mask, values, torch.zeros_like(values)).sum(-1) / mask.sum(-1)


def _outline_mask(part_mask: torch.Tensor | None, points: int) -> torch.Tensor | None:
    """The real parts ``part_mask`` (R, K) of every run as a mask (R, ``points``) of the runs'
    surface points, K blocks of ``points`` / K each (:func:`surface_grid`'s order); None: all."""
    if part_mask is None:
        return None
    return part_mask.repeat_interleave(points // part_mask.shape[1], dim=1)


def _radial_gaps(points: torch.Tensor, params: torch.Tensor, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """‖u‖ − r(u) (R · K, m) of ``points`` (m, 3), or (R, m, 3) one set per union, to every
    part of R unions of K DSQs, params (R, K, 8) and poses (R, K, 4, 4), on the undeformed
    points u, and ``valid`` (R · K, m), False past a taper's tip. One chain of tensor ops for
    every point set a caller concatenates: the descent's cost is the ops' count, not their size."""
    runs, parts = params.shape[:2]
    flat_params, flat_pose = params.reshape(runs * parts, 8), pose.reshape(runs * parts, 4, 4)
    u, valid = undeform(to_canonical(_per_part(points, runs, parts), flat_pose), flat_params)
    norm = torch.sqrt((u * u).sum(-1) + 1e-24)
    return norm - surface_radius(u, flat_params), valid


def _union_min(values: torch.Tensor, runs: int, parts: int) -> torch.Tensor:
    """The minimum over the K parts of per-part ``values`` (R · K, m): (R, m)."""
    return values.reshape(runs, parts, -1).min(dim=1).values


def _signed(gaps: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Signed radial distances: ``gaps`` where ``valid``, :data:`_OUTSIDE` past a taper's tip."""
    return torch.where(valid, gaps, torch.full_like(gaps, _OUTSIDE))


def union_signed_distance(points: torch.Tensor, params: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Signed radial distance (R, m) of ``points`` (m, 3), or (R, m, 3) one set per union, to
    unions of K DSQs, params (R, K, 8) and poses (R, K, 4, 4): the minimum over parts of
    ‖u‖ − r(u) on the undeformed point u, negative inside; points past a taper's tip count as
    outside."""
    gaps, valid = _radial_gaps(points, params, pose)
    return _union_min(_signed(gaps, valid), *params.shape[:2])


def _pseudo_huber(x: torch.Tensor) -> torch.Tensor:
    """c² (sqrt(1 + (x/c)²) − 1), c = :data:`_HUBER`: quadratic near 0, linear beyond c, so a
    term far from satisfied does not swamp the others (every data term uses it, on the same scale)."""
    return _HUBER**2 * (torch.sqrt(1.0 + (x / _HUBER).pow(2)) - 1.0)


def visibility_terms(params: torch.Tensor, pose: torch.Tensor, evidence: ViewEvidence
                     ) -> dict[str, torch.Tensor]:
    """The surface, free-space, silhouette, table and completion terms (each (R,)) of unions
    params (R, K, 8), poses (R, K, 4, 4) given in the evidence's canonical frame; the table and
    completion terms are 0 where the evidence has none. ``evidence``: one view's
    :class:`ViewEvidence`, shared by every run, or a :class:`dsq.estimate.batched.RunEvidence`
    (one view per run, its padded parts left out of every term)."""
    L = evidence.scale
    runs, parts = params.shape[:2]
    # The observed, free-space and completion samples through one chain of ops (_radial_gaps).
    sets = [evidence.observed, evidence.free]
    if evidence.completion is not None:
        sets += list(evidence.completion)
    gaps, valid = _radial_gaps(torch.cat(sets, dim=-2), params, pose)
    bounds = np.cumsum([0] + [s.shape[-2] for s in sets])
    gap, ok = ([g[:, lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:])] for g in (gaps, valid))
    # The surface term takes |‖u‖ − r(u)| wherever u lies, past a taper's tip too.
    surface = _pseudo_huber(_union_min(gap[0].abs(), runs, parts) / L).mean(-1)
    free = _pseudo_huber(torch.relu(-_union_min(_signed(gap[1], ok[1]), runs, parts) / L)).mean(-1)
    outline = surface_grid(params.reshape(-1, 8), pose.reshape(-1, 4, 4)).reshape(runs, -1, 3)
    mask = _outline_mask(evidence.part_mask, outline.shape[1])
    silhouette = _mean(_pseudo_huber(silhouette_gap(outline, evidence) / L), mask)
    table = torch.zeros_like(surface) if evidence.table is None else table_term(outline, evidence)
    completion = torch.zeros_like(surface)
    if evidence.completion is not None:
        filled, empty = (_union_min(_signed(g, v), runs, parts) / L for g, v in zip(gap[2:], ok[2:]))
        if filled.shape[-1]:
            completion = completion + _pseudo_huber(torch.relu(filled)).mean(-1)
        if empty.shape[-1]:
            completion = completion + _pseudo_huber(torch.relu(-empty)).mean(-1)
    return {"surface": surface, "free": free, "silhouette": silhouette, "table": table, "completion": completion}


def table_term(outline: torch.Tensor, evidence: ViewEvidence) -> torch.Tensor:
    """The table term (R,) of the surface points ``outline`` (R, M, 3) of R unions (every
    part's :func:`surface_grid`, canonical frame) on the evidence's table: the mean
    pseudo-Huber of how far they lie below the plane (the object is above it) plus the
    pseudo-Huber of the lowest one's height (it rests on it). The exact minimum: its gradient
    reaches only the lowest point, which is the one that should touch."""
    if evidence.table is None:
        raise ValueError("table_term: the evidence has no table")
    height = evidence.plane_heights(outline) / evidence.scale  # (R, M)
    mask = _outline_mask(evidence.part_mask, outline.shape[1])
    above = _mean(_pseudo_huber(torch.relu(-height)), mask)
    if mask is not None:
        height = torch.where(mask, height, torch.full_like(height, float("inf")))
    resting = _pseudo_huber(height.min(dim=-1).values)
    return above + resting


@torch.enable_grad()  # callers may run inference under no_grad
def _descend(raw0: torch.Tensor, evidence: ViewEvidence, weights: VisibilityWeights, steps: int, lr: float,
             bending: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam on raw outputs (R, K, 17); returns params (R, K, 8), poses (R, K, 4, 4), the final
    weighted loss (R,) and its data part (R,), the loss without the prior."""
    runs, parts = raw0.shape[:2]
    scale = evidence.part_scales(runs, parts, raw0.dtype)
    mask = evidence.part_mask

    def loss_of(r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        params, pose = decode(r.reshape(-1, 17), scale, bending)
        params, pose = params.reshape(runs, parts, 8), pose.reshape(runs, parts, 4, 4)
        terms = visibility_terms(params, pose, evidence)
        if mask is None:
            prior = (r - raw0).pow(2).mean(dim=(1, 2))
        else:  # over the real parts: a padded part never moves from its start
            prior = (r - raw0).pow(2).sum(-1).sum(-1) / (mask.sum(-1) * r.shape[-1])
        data = (weights.surface * terms["surface"] + weights.free * terms["free"]
                + weights.silhouette * terms["silhouette"])
        if evidence.table is not None:  # without one the sum is the three terms', bit for bit
            data = data + weights.table * terms["table"]
        if evidence.completion is not None:
            data = data + weights.completion * terms["completion"]
        return data + weights.prior * prior, data, params, pose

    # Adam (Kingma & Ba 2015, torch's defaults) written out on the one tensor: constructing
    # torch.optim.Adam imports torch._dynamo, a second of start-up for every command-line call.
    beta1, beta2, eps = 0.9, 0.999, 1e-8
    raw = raw0.clone()
    first, second = torch.zeros_like(raw), torch.zeros_like(raw)
    for step in range(1, steps + 1):
        raw.requires_grad_(True)
        total, _, _, _ = loss_of(raw)
        (grad,) = torch.autograd.grad(total.sum(), raw)  # runs are independent: the sum optimises each one
        with torch.no_grad():
            first.mul_(beta1).add_(grad, alpha=1 - beta1)
            second.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            denominator = (second / (1 - beta2**step)).sqrt() + eps
            raw = (raw - lr * (first / (1 - beta1**step)) / denominator).detach()
    with torch.no_grad():
        total, data, params, pose = loss_of(raw)
    return params, pose, total, data


def _to_input(params: torch.Tensor, pose: torch.Tensor, frame: np.ndarray, labels: Sequence[str | None],
              scores: Sequence[float | None]) -> list[DSQ]:
    back = invert_transform(frame)
    return [DSQ(params[i].double().numpy(), back @ pose[i].double().numpy(), label=labels[i], score=scores[i])
            for i in range(len(labels))]


def refine_runs(unions: Sequence[Sequence[DSQ]], evidence: ViewEvidence, steps: int = REFINE_STEPS,
                lr: float = REFINE_LR,
                weights: VisibilityWeights = VisibilityWeights()) -> tuple[list[list[DSQ]], np.ndarray]:
    """Refine R alternative unions of the same K parts (in the input frame of the cloud behind
    ``evidence``) in one batch, each anchored by the prior to its own start. Returns the refined
    unions and their final data terms (R,): the weighted surface, free-space, silhouette and
    (with a table) table terms without the prior, comparable across runs."""
    if not unions or not unions[0]:
        return [[] for _ in unions], np.zeros(len(unions))
    parts = len(unions[0])
    if any(len(u) != parts for u in unions):
        raise ValueError("refine_runs: every union needs the same number of parts")
    flat = [d for union in unions for d in union]
    params0 = torch.from_numpy(np.stack([np.asarray(d.params, dtype=np.float64) for d in flat]))
    poses0 = torch.from_numpy(np.stack([evidence.frame @ d.pose for d in flat]))
    scale = torch.full((len(flat),), evidence.scale, dtype=torch.float64)
    raw0 = encode(params0, poses0, scale).reshape(len(unions), parts, -1).float()
    params, pose, _, data = _descend(raw0, evidence, weights, steps, lr, bending=True)
    refined = [_to_input(params[r], pose[r], evidence.frame, [d.label for d in union], [d.score for d in union])
               for r, union in enumerate(unions)]
    return refined, data.double().numpy()


#: Where a padded part sits (m, in every direction of the canonical frame): farther than any
#: observed or free-space point and than :data:`_OUTSIDE`, so it is never a union's nearest part.
_PADDING_DISTANCE = 10.0


def _padding_raw(scale: float) -> torch.Tensor:
    """The raw outputs (17,) of a padded part: the smallest sphere, :data:`_PADDING_DISTANCE`
    away, for a view of RMS radius ``scale``."""
    params = torch.tensor([[A_MIN, A_MIN, A_MIN, 1.0, 1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64)[None].clone()
    pose[0, :3, 3] = _PADDING_DISTANCE
    return encode(params, pose, torch.tensor([scale], dtype=torch.float64))[0].float()


def refine_many(problems: Sequence[tuple[Sequence[Sequence[DSQ]], ViewEvidence]], steps: int = REFINE_STEPS,
                lr: float = REFINE_LR, weights: VisibilityWeights = VisibilityWeights()
                ) -> list[tuple[list[list[DSQ]], np.ndarray]]:
    """:func:`refine_runs` of several views at once: ``problems`` are (unions, evidence) pairs,
    each its own alternative unions of the same parts and its view's evidence; returns each
    problem's (refined unions, data terms (R,)), as :func:`refine_runs` would.

    Views with the same sample counts and the same kind of evidence (table or none) descend in
    one batch, their unions padded to one part count with a far-away part that no term sees
    (:class:`~dsq.estimate.evidence.RunEvidence`); the descent is per run, so the result of each
    problem is the one it has alone, to float32 rounding. A problem alone in its group, or with
    a completion term, takes :func:`refine_runs` itself."""
    results: list[tuple[list[list[DSQ]], np.ndarray] | None] = [None] * len(problems)
    groups: dict[tuple, list[int]] = {}
    for index, (unions, evidence) in enumerate(problems):
        if not unions or not unions[0] or evidence.completion is not None:
            results[index] = refine_runs(unions, evidence, steps, lr, weights)
            continue
        key = (len(evidence.observed), len(evidence.free), evidence.table is None)
        groups.setdefault(key, []).append(index)
    for members in groups.values():
        if len(members) == 1:
            unions, evidence = problems[members[0]]
            results[members[0]] = refine_runs(unions, evidence, steps, lr, weights)
            continue
        for index, result in zip(members, _refine_stacked([problems[i] for i in members], steps, lr, weights)):
            results[index] = result
    return results  # type: ignore[return-value]


def _refine_stacked(problems: Sequence[tuple[Sequence[Sequence[DSQ]], ViewEvidence]], steps: int, lr: float,
                    weights: VisibilityWeights) -> list[tuple[list[list[DSQ]], np.ndarray]]:
    """The unions of several views' problems in one descent (:func:`refine_many`)."""
    parts = max(len(unions[0]) for unions, _ in problems)
    raws, masks, run_view = [], [], []
    for view, (unions, evidence) in enumerate(problems):
        if any(len(u) != len(unions[0]) for u in unions):
            raise ValueError("refine_many: every union of a problem needs the same number of parts")
        flat = [d for union in unions for d in union]
        own = len(unions[0])
        params0 = torch.from_numpy(np.stack([np.asarray(d.params, dtype=np.float64) for d in flat]))
        poses0 = torch.from_numpy(np.stack([evidence.frame @ d.pose for d in flat]))
        scale = torch.full((len(flat),), evidence.scale, dtype=torch.float64)
        raw = encode(params0, poses0, scale).reshape(len(unions), own, -1).float()
        padding = _padding_raw(evidence.scale).expand(len(unions), parts - own, -1)
        raws.append(torch.cat([raw, padding], dim=1))
        masks.append(torch.arange(parts)[None].expand(len(unions), -1) < own)
        run_view += [view] * len(unions)
    stacked = RunEvidence.stack([evidence for _, evidence in problems], np.array(run_view), torch.cat(masks))
    params, pose, _, data = _descend(torch.cat(raws), stacked, weights, steps, lr, bending=True)
    results, first = [], 0
    for unions, evidence in problems:
        own, count = len(unions[0]), len(unions)
        refined = [_to_input(params[first + r, :own], pose[first + r, :own], evidence.frame,
                             [d.label for d in union], [d.score for d in union]) for r, union in enumerate(unions)]
        results.append((refined, data[first:first + count].double().numpy()))
        first += count
    return results


def refine_union(dsqs: Sequence[DSQ], evidence: ViewEvidence, steps: int = REFINE_STEPS,
                 lr: float = REFINE_LR,
                 weights: VisibilityWeights = VisibilityWeights()) -> list[DSQ]:
    """``dsqs`` (in the input frame of the cloud behind ``evidence``) after ``steps`` Adam steps
    on the visibility-consistent terms, all parts together; labels and scores are kept."""
    if not dsqs:
        return []
    return refine_runs([dsqs], evidence, steps, lr, weights)[0][0]


def fit_with_visibility(evidence: ViewEvidence, starts: int = 6, iterations: int = 250, lr: float = 0.02,
                        weights: VisibilityWeights = VisibilityWeights(prior=0.0), label: str = "optim_vis"
                        ) -> DSQ:
    """The optimisation baseline with the visibility terms: one DSQ fitted from ``starts``
    initial guesses (:func:`dsq.estimate.optimisation.start_guesses`, one batch), the best final
    loss kept; returned in the input frame."""
    from dsq.estimate.optimisation import start_guesses

    params0, poses0 = start_guesses(evidence.observed.double().numpy(), starts)
    scale = torch.full((starts,), evidence.scale, dtype=torch.float64)
    raw0 = encode(torch.from_numpy(params0), torch.from_numpy(poses0), scale)[:, None].float()
    params, pose, loss, _ = _descend(raw0, evidence, weights, iterations, lr, bending=True)
    best = int(loss.argmin())
    return _to_input(params[best], pose[best], evidence.frame, [label], [None])[0]
