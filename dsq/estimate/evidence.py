"""What one depth view says about an object, and several views' evidence stacked per run.

A depth view says where the object *is* (the observed points) and also where it is *not*: the
space along every observed ray in front of its hit point, and the image around the silhouette
(:mod:`dsq.estimate.visibility` turns both into the refinement's terms). :func:`view_evidence`
draws that evidence from one cloud and its viewpoint, in the cloud's canonical (PCA) frame.

:class:`RunEvidence` stacks the evidence of several views, one per run of a batched refinement
(:func:`dsq.estimate.visibility.refine_many`), so that the unions of all the objects of a scene
descend in one batch: the refinement's cost is in the number of tensor operations, not their
size, so one batch of five objects costs little more than one object.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

from dsq.cloud.frames import apply_transform, canonical_frame
from dsq.cloud.viewpoint import check_viewpoint
from dsq.estimate.table import TablePlane
from dsq.seeding import rng_for

__all__ = ["FREE_MARGIN", "SILHOUETTE_TOLERANCE", "ViewEvidence", "view_evidence", "with_completion",
           "canonical_plane", "RunEvidence"]

#: Free-space samples start this far (m) in front of each hit point: three standard deviations
#: of the render's axial depth noise at 0.6 m (1.3 mm, docs/rendering.md), so that noise alone
#: does not put a free-space sample inside the true shape.
FREE_MARGIN = 0.004
#: How far, in pixel spacings (the median distance between neighbouring observed points in the
#: image), a projected surface point may fall from the nearest observed pixel.
SILHOUETTE_TOLERANCE = 2.5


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

    @property
    def part_mask(self) -> None:
        """Which parts of each run are real: all of them (one view's runs are not padded; a
        :class:`dsq.estimate.batched.RunEvidence` pads the unions of several views)."""
        return None

    def nearest_pixels(self, uv: torch.Tensor) -> torch.Tensor:
        """The observed image position nearest each of ``uv`` (..., 2): (..., 2), same dtype."""
        _, index = self.tree.query(uv.detach().reshape(-1, 2).numpy())
        return torch.from_numpy(self.image[index].astype(np.float32)).reshape(uv.shape).to(uv.dtype)

    def part_scales(self, runs: int, parts: int, dtype: torch.dtype) -> torch.Tensor:
        """The RMS radius L of every part of ``runs`` unions of ``parts`` parts: (runs · parts,)."""
        return torch.full((runs * parts,), self.scale, dtype=dtype)

    def plane_heights(self, points: torch.Tensor) -> torch.Tensor:
        """n·x + d (m) of ``points`` (R, M, 3) on the table: (R, M). Only with a table."""
        normal, offset = self.table
        return points @ normal.to(points.dtype) + offset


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


@dataclass
class RunEvidence:
    """The evidence of several views, one per run of a batch: the :class:`ViewEvidence` fields
    that the refinement reads, stacked by run (R runs, each of K parts).

    ``observed`` (R, n, 3), ``free`` (R, m, 3), ``camera`` (R, 1, 3), ``axes`` (R, 3, 3),
    ``tolerance`` (R, 1), ``scale`` L (R, 1) and, with tables, ``table`` as normals (R, 3) and
    offsets (R,): each run's view's, in that view's canonical frame. ``views`` the views
    themselves and ``run_view`` (R,) which one each run is of; ``part_mask`` (R, K) the parts
    that are real (the unions of the views are padded to one part count). Build it with
    :meth:`stack`.
    """

    observed: torch.Tensor
    free: torch.Tensor
    camera: torch.Tensor
    axes: torch.Tensor
    tolerance: torch.Tensor
    scale: torch.Tensor
    table: tuple[torch.Tensor, torch.Tensor] | None
    views: Sequence[ViewEvidence]
    run_view: np.ndarray
    part_mask: torch.Tensor
    #: Never a completion term: a view with one is refined on its own.
    completion: None = None

    @classmethod
    def stack(cls, views: Sequence[ViewEvidence], run_view: np.ndarray, part_mask: torch.Tensor) -> "RunEvidence":
        """The evidence of ``views`` for runs of which run r is of view ``run_view[r]`` (R,),
        with the real parts ``part_mask`` (R, K). The views must have the same numbers of
        observed points and free-space samples, all or none a table, and no completion."""
        if len({(len(v.observed), len(v.free), v.table is None, v.completion is None) for v in views}) != 1:
            raise ValueError("RunEvidence.stack: the views differ in sample counts, table or completion")
        if views[0].completion is not None:
            raise ValueError("RunEvidence.stack: a view with a completion term is refined on its own")
        run_view = np.asarray(run_view, dtype=np.int64)
        index = torch.from_numpy(run_view)

        def gather(values: Sequence[torch.Tensor]) -> torch.Tensor:
            return torch.stack(list(values))[index]

        def column(values: Sequence[float]) -> torch.Tensor:
            return torch.tensor(values, dtype=torch.float32)[index][:, None]

        table = None
        if views[0].table is not None:
            table = (gather([v.table[0] for v in views]), column([v.table[1] for v in views])[:, 0])
        return cls(gather([v.observed for v in views]), gather([v.free for v in views]),
                   gather([v.camera for v in views])[:, None], gather([v.axes for v in views]),
                   column([v.tolerance for v in views]), column([v.scale for v in views]), table, list(views),
                   run_view, part_mask)

    def nearest_pixels(self, uv: torch.Tensor) -> torch.Tensor:
        """Per run, the observed image position of its view nearest each of ``uv`` (R, M, 2):
        (R, M, 2), same dtype."""
        flat = uv.detach().numpy()
        nearest = flat.copy()  # a padded part's points are their own nearest: no term sees them
        real = self.part_mask.numpy().repeat(uv.shape[1] // self.part_mask.shape[1], axis=1)  # (R, M)
        for view_index, view in enumerate(self.views):
            wanted = real & (self.run_view == view_index)[:, None]
            if wanted.any():
                _, index = view.tree.query(flat[wanted])
                nearest[wanted] = view.image[index]
        return torch.from_numpy(nearest.astype(np.float32)).to(uv.dtype)

    def part_scales(self, runs: int, parts: int, dtype: torch.dtype) -> torch.Tensor:
        """Each run's L, for every one of its ``parts`` parts: (runs · parts,)."""
        return self.scale[:, 0].to(dtype).repeat_interleave(parts)

    def plane_heights(self, points: torch.Tensor) -> torch.Tensor:
        """n·x + d (m) of ``points`` (R, M, 3) on each run's table: (R, M). Only with tables."""
        normal, offset = self.table
        return (points @ normal.to(points.dtype)[:, :, None])[..., 0] + offset[:, None]
