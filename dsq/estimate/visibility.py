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
(:func:`refine_runs`: several alternative unions in one batch, see :mod:`dsq.estimate.hypotheses`);
:func:`fit_with_visibility` is the optimisation baseline (several starts, one batch) with the
visibility terms added. Everything is deterministic: the samples are drawn by a generator
seeded with 0, and the descent has no randomness.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

from dsq.cloud.frames import apply_transform, canonical_frame, invert_transform
from dsq.cloud.viewpoint import ViewpointError, check_viewpoint
from dsq.estimate.table import TablePlane
from dsq.nets.sdsfn import decode, encode
from dsq.seeding import rng_for
from dsq.shape.deformation import deform, undeform
from dsq.shape.implicit import from_canonical, radial_distance, surface_radius, to_canonical
from dsq.shape.primitive import DSQ

__all__ = [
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
    "refine_union",
    "fit_with_visibility",
]

#: Free-space samples start this far (m) in front of each hit point: three standard deviations
#: of the render's axial depth noise at 0.6 m (1.3 mm, docs/rendering.md), so that noise alone
#: does not put a free-space sample inside the true shape.
FREE_MARGIN = 0.004
#: How far, in pixel spacings (the median distance between neighbouring observed points in the
#: image), a projected surface point may fall from the nearest observed pixel.
SILHOUETTE_TOLERANCE = 2.5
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


@dataclass
class ViewEvidence:
    """What one view says about the object, in the cloud's canonical (PCA) frame.

    ``observed`` (n, 3) points on the surface; ``free`` (m, 3) samples in front of observed
    points; ``camera`` (3,) the viewpoint and ``axes`` (3, 3) the rows of the camera frame
    (z along the view); ``image`` (p, 2) every observed point's image position (x/z, y/z) and
    ``tolerance`` how far from them (same units) a projection may fall; ``frame`` (4, 4)
    canonical-from-input transform; ``scale`` the RMS radius L (m) of the cloud; ``table``
    the support plane n·x + d = 0 as its unit normal n (3,) and offset d (m), or None when it
    is unknown; ``completion`` samples (a, 3) a shape completion says are filled and (b, 3)
    around them it says are empty (:func:`with_completion`), or None. Everything in the
    canonical frame.
    """

    observed: torch.Tensor
    free: torch.Tensor
    camera: torch.Tensor
    axes: torch.Tensor
    image: np.ndarray
    tolerance: float
    frame: np.ndarray
    scale: float
    counts: dict[str, int] = field(default_factory=dict)
    table: tuple[torch.Tensor, float] | None = None
    completion: tuple[torch.Tensor, torch.Tensor] | None = None
    _tree: cKDTree | None = None

    @property
    def tree(self) -> cKDTree:
        """A k-d tree of :attr:`image` (built once)."""
        if self._tree is None:
            self._tree = cKDTree(self.image)
        return self._tree


def _camera_axes(direction: np.ndarray) -> np.ndarray:
    """Rows x, y, z of a camera frame whose z is ``direction`` (3,), unit."""
    z = direction / np.linalg.norm(direction)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def view_evidence(points: np.ndarray, viewpoint: np.ndarray, observed: int = 192, rays: int = 64,
                  depths: int = 5, margin: float = FREE_MARGIN, seed: int = 0,
                  table: TablePlane | None = None) -> ViewEvidence:
    """The evidence of one view of ``points`` (n, 3) seen from ``viewpoint`` (3,), same frame.

    ``observed`` surface points and ``rays`` free-space rays are drawn from the cloud, with
    ``depths`` free-space samples per ray from ``margin`` in front of the hit point over the
    object's size (the cloud's largest extent). The draws come from ``rng_for(seed)``: the
    evidence of a cloud depends on the cloud and the seed alone. ``table``: the plane the
    object rests on, same frame (checked by the caller, :func:`dsq.estimate.table.check_table`);
    it adds the table term. The draws do not depend on it.
    """
    points = np.asarray(points, dtype=np.float64)
    viewpoint = check_viewpoint(points, viewpoint)
    rng = rng_for(seed)
    size = float(np.ptp(points, axis=0).max())
    depth = np.linalg.norm(points - viewpoint, axis=1)
    obs = points[rng.choice(len(points), size=min(observed, len(points)), replace=False)]

    pick = rng.choice(len(points), size=min(rays, len(points)), replace=False)
    unit = (points[pick] - viewpoint) / depth[pick, None]
    offsets = margin + np.linspace(0.0, 1.0, depths) * size
    back = np.clip(depth[pick, None] - offsets[None, :], 0.0, None)  # (r, depths)
    free = viewpoint + unit[:, None, :] * back[..., None]

    frame = canonical_frame(points)
    camera = apply_transform(frame, viewpoint[None])[0]
    axes = _camera_axes(apply_transform(frame, points).mean(axis=0) - camera)
    local = (apply_transform(frame, points) - camera) @ axes.T
    image = local[:, :2] / local[:, 2:3]
    pixel = float(np.median(cKDTree(image).query(image, k=2)[0][:, 1]))

    # float32: the descent is several times faster than in float64, and a micrometre is plenty.
    def tensor(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))

    centred = points - points.mean(axis=0)
    scale = max(float(np.sqrt((centred * centred).sum(-1).mean())), 1e-3)
    evidence = ViewEvidence(tensor(apply_transform(frame, obs)), tensor(apply_transform(frame, free.reshape(-1, 3))),
                            tensor(camera), tensor(axes), image, SILHOUETTE_TOLERANCE * pixel, frame, scale)
    evidence.counts = {"observed": len(obs), "free": len(pick) * depths, "image": len(image)}
    if table is not None:
        normal, offset = canonical_plane(table, frame)
        evidence.table = (tensor(normal), offset)
    return evidence


def with_completion(evidence: ViewEvidence, completion: Any, samples: int = 256,
                    seed: int = 0) -> ViewEvidence:
    """``evidence`` with the completion term's samples, for ``completion`` a
    :class:`dsq.completion.completer.ShapeCompletion` (anything with its ``bounds()`` and
    ``occupancy(points)``): ``samples`` points drawn uniformly in the completion's bounds (``rng_for(seed, "completion-term")``), split by its occupancy into
    filled and empty ones (the evidence itself is not changed; a new one shares its tensors)."""
    from dataclasses import replace

    lo, hi = completion.bounds()
    points = rng_for(seed, "completion-term").uniform(lo, hi, size=(samples, 3))
    filled = completion.occupancy(points)

    def tensor(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(apply_transform(evidence.frame, x), dtype=np.float32))

    out = replace(evidence, completion=(tensor(points[filled]), tensor(points[~filled])))
    out.counts = {**evidence.counts, "completion_filled": int(filled.sum()), "completion_empty": int((~filled).sum())}
    return out


def canonical_plane(table: TablePlane, frame: np.ndarray) -> tuple[np.ndarray, float]:
    """The unit normal (3,) and offset of ``table`` in the frame x' = R x + t of ``frame`` (4, 4):
    n' = R n and d' = d − n'·t, so that n'·x' + d' = n·x + d (a rotation keeps n unit)."""
    normal = frame[:3, :3] @ table.normal
    return normal, float(table.offset - normal @ frame[:3, 3])


#: The superquadric angles of the silhouette term's surface points: 12 latitudes × 24 longitudes.
_ETA, _OMEGA = (g.reshape(-1) for g in np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 12),
                                                    np.linspace(-np.pi, np.pi, 24, endpoint=False), indexing="ij"))


def surface_grid(params: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Points (B, M, 3) on the posed, deformed surfaces of DSQs params (B, 8), poses (B, 4, 4),
    at a fixed grid of the superquadric angles (M = 288); differentiable in both."""
    eta = torch.as_tensor(_ETA, dtype=params.dtype)
    omega = torch.as_tensor(_OMEGA, dtype=params.dtype)

    def spow(t: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return torch.sign(t) * t.abs().clamp_min(1e-6).pow(e)

    e1, e2 = params[:, 3:4], params[:, 4:5]
    ce = spow(torch.cos(eta)[None], e1)
    u = torch.stack([params[:, 0:1] * ce * spow(torch.cos(omega)[None], e2),
                     params[:, 1:2] * ce * spow(torch.sin(omega)[None], e2),
                     params[:, 2:3] * spow(torch.sin(eta)[None], e1)], dim=-1)
    return from_canonical(deform(u, params), pose)


def silhouette_gap(points: torch.Tensor, evidence: ViewEvidence) -> torch.Tensor:
    """How far (m, at each point's depth) points (..., 3) project outside the observed pixels
    plus the tolerance: (...,), 0 on or near the silhouette's inside."""
    local = (points - evidence.camera) @ evidence.axes.T
    depth = local[..., 2].clamp_min(1e-3)
    uv = local[..., :2] / depth[..., None]
    _, index = evidence.tree.query(uv.detach().reshape(-1, 2).numpy())
    nearest = torch.from_numpy(evidence.image[index].astype(np.float32)).reshape(uv.shape).to(uv.dtype)
    gap = torch.sqrt((uv - nearest).pow(2).sum(-1) + 1e-12)
    return torch.relu(gap - evidence.tolerance) * depth


def union_signed_distance(points: torch.Tensor, params: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Signed radial distance (R, m) of ``points`` (m, 3) to unions of K DSQs, params (R, K, 8)
    and poses (R, K, 4, 4): the minimum over parts of ‖u‖ − r(u) on the undeformed point u,
    negative inside; points past a taper's tip count as outside."""
    runs, parts = params.shape[:2]
    flat_params, flat_pose = params.reshape(runs * parts, 8), pose.reshape(runs * parts, 4, 4)
    u, valid = undeform(to_canonical(points.expand(runs * parts, -1, -1), flat_pose), flat_params)
    norm = torch.sqrt((u * u).sum(-1) + 1e-24)
    signed = torch.where(valid, norm - surface_radius(u, flat_params), torch.full_like(norm, _OUTSIDE))
    return signed.reshape(runs, parts, -1).min(dim=1).values


def _pseudo_huber(x: torch.Tensor) -> torch.Tensor:
    """c² (sqrt(1 + (x/c)²) − 1), c = :data:`_HUBER`: quadratic near 0, linear beyond c, so a
    term far from satisfied does not swamp the others (every data term uses it, on the same scale)."""
    return _HUBER**2 * (torch.sqrt(1.0 + (x / _HUBER).pow(2)) - 1.0)


def visibility_terms(params: torch.Tensor, pose: torch.Tensor, evidence: ViewEvidence
                     ) -> dict[str, torch.Tensor]:
    """The surface, free-space, silhouette, table and completion terms (each (R,)) of unions
    params (R, K, 8), poses (R, K, 4, 4) given in the evidence's canonical frame; the table and
    completion terms are 0 where the evidence has none."""
    L = evidence.scale
    runs, parts = params.shape[:2]
    u, _ = undeform(to_canonical(evidence.observed.expand(runs * parts, -1, -1), pose.reshape(-1, 4, 4)),
                    params.reshape(-1, 8))
    delta = radial_distance(u, params.reshape(-1, 8)).reshape(runs, parts, -1).min(dim=1).values / L
    surface = _pseudo_huber(delta).mean(-1)
    free = _pseudo_huber(torch.relu(-union_signed_distance(evidence.free, params, pose) / L)).mean(-1)
    outline = surface_grid(params.reshape(-1, 8), pose.reshape(-1, 4, 4)).reshape(runs, -1, 3)
    silhouette = _pseudo_huber(silhouette_gap(outline, evidence) / L).mean(-1)
    table = torch.zeros_like(surface) if evidence.table is None else table_term(outline, evidence)
    completion = torch.zeros_like(surface)
    if evidence.completion is not None:
        filled, empty = evidence.completion
        if len(filled):
            completion = completion + _pseudo_huber(torch.relu(union_signed_distance(filled, params, pose) / L)).mean(-1)
        if len(empty):
            completion = completion + _pseudo_huber(torch.relu(-union_signed_distance(empty, params, pose) / L)).mean(-1)
    return {"surface": surface, "free": free, "silhouette": silhouette, "table": table, "completion": completion}


def table_term(outline: torch.Tensor, evidence: ViewEvidence) -> torch.Tensor:
    """The table term (R,) of the surface points ``outline`` (R, M, 3) of R unions (every
    part's :func:`surface_grid`, canonical frame) on the evidence's table: the mean
    pseudo-Huber of how far they lie below the plane (the object is above it) plus the
    pseudo-Huber of the lowest one's height (it rests on it). The exact minimum: its gradient
    reaches only the lowest point, which is the one that should touch."""
    if evidence.table is None:
        raise ValueError("table_term: the evidence has no table")
    normal, offset = evidence.table
    height = (outline @ normal.to(outline.dtype) + offset) / evidence.scale  # (R, M)
    above = _pseudo_huber(torch.relu(-height)).mean(-1)
    resting = _pseudo_huber(height.min(dim=-1).values)
    return above + resting


@torch.enable_grad()  # callers may run inference under no_grad
def _descend(raw0: torch.Tensor, evidence: ViewEvidence, weights: VisibilityWeights, steps: int, lr: float,
             bending: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam on raw outputs (R, K, 17); returns params (R, K, 8), poses (R, K, 4, 4), the final
    weighted loss (R,) and its data part (R,), the loss without the prior."""
    runs, parts = raw0.shape[:2]
    scale = torch.full((runs * parts,), evidence.scale, dtype=raw0.dtype)

    def loss_of(r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        params, pose = decode(r.reshape(-1, 17), scale, bending)
        params, pose = params.reshape(runs, parts, 8), pose.reshape(runs, parts, 4, 4)
        terms = visibility_terms(params, pose, evidence)
        prior = (r - raw0).pow(2).mean(dim=(1, 2))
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
