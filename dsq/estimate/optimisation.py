"""The gradient-descent baseline (thesis §4.2): fit one DSQ to the *observed* points alone.

Minimises the mean squared radial distance of the visible points, soft-capped as in training
(:func:`dsq.nets.fit_loss.surface_radial_distance`), over all eight shape parameters and the
pose, with Adam, from several starts at once (one batch in torch), and keeps the start with
the lowest final loss. There is no z-axis term and no term for the unseen side: this is the
thesis's point — the visible points are fitted well, often better than the network fits them,
while the hidden half of the shape is left to chance.

The search runs in the cloud's canonical (PCA) frame through the network's own bounded
parameterisation (:func:`dsq.nets.sdsfn.decode`), so every iterate is a valid DSQ. Starts:
the DSQ z axis on each of the three PCA axes, each with a round (e = 1) and a boxy
(e = 0.3) section, sized by the cloud's half extents (the unseen depth taken as at least a
quarter of the largest), centred on the centroid.

:func:`refine` is the optional variant: a few robust (pseudo-Huber) steps from another
estimate, here SDSFN's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from dsq.cloud.frames import apply_transform, canonical_frame, invert_transform
from dsq.nets.fit_loss import surface_radial_distance
from dsq.nets.sdsfn import A_MAX, A_MIN, decode, encode
from dsq.shape.primitive import DSQ

#: DSQ axes (columns) in the PCA frame for the three start orientations: z on PCA z, x, y.
START_ROTATIONS = np.array([
    np.eye(3),
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],  # DSQ (x, y, z) = PCA (y, z, x)
    [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],  # DSQ (x, y, z) = PCA (z, x, y)
])
#: Shape exponents of the starts: round, then boxy sections.
START_EXPONENTS = (1.0, 0.3)
MAX_STARTS = len(START_ROTATIONS) * len(START_EXPONENTS)
#: Pseudo-Huber scale (m) of :func:`refine`'s robust loss.
ROBUST_SCALE = 0.002


@dataclass
class Fit:
    """A fitted DSQ in the input frame and its final loss: the mean squared radial distance
    (cm², soft-capped) of the points it was fitted to."""

    dsq: DSQ
    loss_cm2: float


def start_guesses(points: np.ndarray, starts: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial DSQs for ``points`` (n, 3) given in their PCA frame: params (S, 8), poses
    (S, 4, 4), S = ``starts`` <= :data:`MAX_STARTS`, in the order rotations × exponents."""
    if not 1 <= starts <= MAX_STARTS:
        raise ValueError(f"starts must be in [1, {MAX_STARTS}], got {starts}")
    half = 0.5 * np.ptp(points, axis=0)
    params, poses = [], []
    for e in START_EXPONENTS:
        for rotation in START_ROTATIONS:
            a = np.abs(rotation.T) @ half  # half extents along the DSQ's own axes
            a = np.clip(np.maximum(a, 0.25 * half.max()), A_MIN * 1.5, A_MAX * 0.9)
            params.append([a[0], a[1], a[2], e, e, 0.0, 0.0, 0.0])
            pose = np.eye(4)
            pose[:3, :3] = rotation
            pose[:3, 3] = points.mean(axis=0)
            poses.append(pose)
    return np.asarray(params)[:starts], np.asarray(poses)[:starts]


def _canonical(points: np.ndarray) -> tuple[torch.Tensor, np.ndarray, torch.Tensor]:
    """Points in their PCA frame (n, 3) float64, the frame (4, 4), and the RMS radius ()."""
    frame = canonical_frame(points)
    local = torch.from_numpy(apply_transform(frame, np.asarray(points, dtype=np.float64)))
    return local, frame, local.pow(2).sum(-1).mean().sqrt().clamp_min(1e-3)


def _descend(local: torch.Tensor, raw: torch.Tensor, scale: torch.Tensor, iterations: int, lr: float,
             robust: bool) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam on ``raw`` (R, 17) for clouds ``local`` (R, n, 3) of scales (R,); returns the final
    params (R, 8), poses (R, 4, 4) and losses (R,) in cm²."""
    raw = raw.clone().requires_grad_(True)
    optimiser = torch.optim.Adam([raw], lr=lr)
    for _ in range(iterations):
        params, pose = decode(raw, scale)
        delta = surface_radial_distance(local, params, pose)
        if robust:
            per_run = (ROBUST_SCALE**2 * (torch.sqrt(1.0 + (delta / ROBUST_SCALE).pow(2)) - 1.0)).mean(-1)
        else:
            per_run = (100.0 * delta).pow(2).mean(-1)
        optimiser.zero_grad(set_to_none=True)
        per_run.sum().backward()  # the runs are independent: the sum optimises each one
        optimiser.step()
    with torch.no_grad():
        params, pose = decode(raw, scale)
        loss = (100.0 * surface_radial_distance(local, params, pose)).pow(2).mean(-1)
    return params.detach(), pose.detach(), loss


def _to_input_frame(params: torch.Tensor, pose: torch.Tensor, frame: np.ndarray, label: str) -> DSQ:
    return DSQ(params.numpy().astype(np.float64), invert_transform(frame) @ pose.numpy(), label=label)


def fit_by_optimisation(clouds: Sequence[np.ndarray], starts: int = MAX_STARTS, iterations: int = 300,
                        lr: float = 0.02, label: str = "optim") -> list[Fit]:
    """The baseline's DSQ for each cloud of ``clouds`` (B clouds of (n, 3), one point count),
    each in its own frame: the best of ``starts`` gradient-descent runs of ``iterations`` Adam
    steps (learning rate ``lr`` on the scale-normalised parameters). All B × starts runs are
    one batch."""
    canon = [_canonical(c) for c in clouds]
    guesses = [start_guesses(local.numpy(), starts) for local, _, _ in canon]
    params0 = torch.from_numpy(np.concatenate([g[0] for g in guesses]))
    poses0 = torch.from_numpy(np.concatenate([g[1] for g in guesses]))
    scale = torch.stack([s for _, _, s in canon]).repeat_interleave(starts)
    local = torch.stack([c for c, _, _ in canon]).repeat_interleave(starts, dim=0)
    raw = encode(params0, poses0, scale)
    params, pose, loss = _descend(local, raw, scale, iterations, lr, robust=False)
    best = loss.view(len(clouds), starts).argmin(-1) + starts * torch.arange(len(clouds))
    return [Fit(_to_input_frame(params[i], pose[i], canon[j][1], label), float(loss[i]))
            for j, i in enumerate(best.tolist())]


def refine(clouds: Sequence[np.ndarray], dsqs: Sequence[DSQ], steps: int = 30, lr: float = 0.005) -> list[Fit]:
    """Each DSQ of ``dsqs`` (same frame as its cloud of ``clouds``, (n, 3), one point count)
    after ``steps`` Adam steps on a pseudo-Huber loss of the cloud's radial distances: the
    fitting score of the visible points drops; the question is whether the unseen side
    survives."""
    canon = [_canonical(c) for c in clouds]
    local = torch.stack([c for c, _, _ in canon])
    scale = torch.stack([s for _, _, s in canon])
    params0 = torch.from_numpy(np.stack([np.asarray(d.params, dtype=np.float64) for d in dsqs]))
    poses0 = torch.from_numpy(np.stack([frame @ d.pose for (_, frame, _), d in zip(canon, dsqs)]))
    params, pose, loss = _descend(local, encode(params0, poses0, scale), scale, steps, lr, robust=True)
    return [Fit(_to_input_frame(params[i], pose[i], canon[i][1], d.label), float(loss[i]))
            for i, d in enumerate(dsqs)]


def fitting_loss_cm2(points: np.ndarray, dsqs: list[DSQ]) -> float:
    """Mean over ``points`` (n, 3) of the squared radial distance (cm², soft-capped) to the
    nearest DSQ of a union: the score every method is compared on."""
    pts = torch.from_numpy(np.asarray(points, dtype=np.float64))[None]
    deltas = [surface_radial_distance(pts, torch.from_numpy(np.asarray(d.params, float))[None],
                                      torch.from_numpy(np.asarray(d.pose, float))[None])[0] for d in dsqs]
    return float((100.0 * torch.stack(deltas).min(0).values).pow(2).mean())
