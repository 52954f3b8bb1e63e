"""From a raw partial point cloud to a union of posed DSQs (thesis §3.1).

canonical frame of the whole cloud → segmentation → per-part resampling and canonical frame
→ SDSFN → poses mapped back into the cloud's frame. Parts seen with too few points are merged
into the part of their nearest well-seen neighbours; every DSQ carries a fitting score, the
mean radial distance (m) of its observed points.

Given the viewpoint the cloud was seen from, the union is then refined by
:func:`dsq.estimate.hypotheses.refine_with_hypotheses`: the observed points on the surface, and the space
in front of them and around the silhouette left empty (``refine_steps`` Adam steps; 0 switches
it off), with a bent-tube alternative tried for every part whose points cover an arc; given the
table the object rests on, the union is also held above it and brought down onto it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

from dsq.cloud.frames import apply_transform, invert_transform
from dsq.data.samples import canonicalise
from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import REFINE_LR, REFINE_STEPS
from dsq.nets.device import select_device
from dsq.nets.fit_loss import surface_radial_distance
from dsq.nets.model_file import ModelError, build_checked, load_payload
from dsq.nets.sdsfn import SDSFN, build_sdsfn
from dsq.nets.segmentation import SegmentationNet, build_segmentation_net
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ


@dataclass
class Recogniser:
    """The two trained networks and the point counts they were trained with."""

    seg: SegmentationNet
    seg_points: int
    fit: dict[str, SDSFN]
    fit_points: int
    upsample_noise: float
    device: torch.device
    #: Parts with fewer observed points than this are merged into their neighbours.
    min_part_points: int = 30
    #: Adam steps of the visibility-consistent refinement when a viewpoint is given (0: none).
    refine_steps: int = REFINE_STEPS
    #: Its Adam learning rate (in the network's normalised output space).
    refine_lr: float = REFINE_LR
    #: Try a bent-tube hypothesis for parts whose points cover an arc (:mod:`dsq.estimate.hypotheses`).
    tube_hypotheses: bool = True
    #: The params seed its random draws (resampling, the view's evidence) come from.
    seed: int = 0

    @classmethod
    def load(cls, models_dir: str | Path = "data/models", device: str = "auto", seed: int = 0) -> "Recogniser":
        """Load ``seg.pt`` and ``fit.pt`` from ``models_dir``; ``seed``: :attr:`seed`."""
        models_dir = Path(models_dir)
        dev = select_device(device)
        seg_path, fit_path = models_dir / "seg.pt", models_dir / "fit.pt"
        seg_payload = load_payload(seg_path, "segmentation")
        fit_payload = load_payload(fit_path, "fitting")
        try:
            seg_config, fit_config = seg_payload["config"], fit_payload["config"]
            seg_points = int(seg_config["input_points"])
            specs = {name: spec["bending"] for name, spec in fit_config["members"].items()}
            fit_points, noise = int(fit_config["input_points"]), float(fit_config["upsample_noise"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ModelError(f"{models_dir}: model config is incomplete or malformed ({type(exc).__name__}: {exc})") from None
        seg = build_checked(lambda: build_segmentation_net(seg_config), seg_payload["states"].get("net", {}), seg_path)
        members = {}
        for name, bending in specs.items():
            if name not in fit_payload["states"]:
                raise ModelError(f"{fit_path}: no weights for member {name!r}")
            members[name] = build_checked(lambda b=bending: build_sdsfn(fit_config, b), fit_payload["states"][name],
                                          fit_path)
        fit = {name: net.to(dev).eval() for name, net in members.items()}
        return cls(seg.to(dev).eval(), seg_points, fit, fit_points, noise, dev, seed=seed)

    def segment(self, points: np.ndarray) -> np.ndarray:
        """Part label (n,) int64 of every point of ``points`` (n, 3), small parts merged."""
        return self.segment_many([points])[0]

    @torch.no_grad()
    def segment_many(self, clouds: Sequence[np.ndarray]) -> list[np.ndarray]:
        """:meth:`segment` of every cloud (n_i, 3) of ``clouds``, in one batch of the network."""
        batch, sources = [], []
        for points in clouds:
            rng = rng_for(self.seed, "recognise-seg", len(points))
            canonical, source, _ = canonicalise(points, self.seg_points, rng, self.upsample_noise)
            batch.append(canonical)
            sources.append(source)
        logits = self.seg(torch.from_numpy(np.stack(batch)).to(self.device))
        sampled = logits.argmax(-1).cpu().numpy()
        labels = []
        for points, source, sampled_labels in zip(clouds, sources, sampled):
            # Every input point takes the label of its nearest resampled point.
            _, nearest = cKDTree(points[source]).query(points)
            labels.append(merge_small_parts(points, sampled_labels[nearest], self.min_part_points))
        return labels

    def fit_parts(self, points: np.ndarray, labels: np.ndarray) -> list[DSQ]:
        """One DSQ per label of ``labels`` (n,), in the frame of ``points`` (n, 3)."""
        return self.fit_parts_many([points], [labels])[0]

    @torch.no_grad()
    def fit_parts_many(self, clouds: Sequence[np.ndarray], labels: Sequence[np.ndarray]) -> list[list[DSQ]]:
        """:meth:`fit_parts` of every cloud (n_i, 3) of ``clouds`` with its labels (n_i,), all
        parts of all clouds in one batch of the network."""
        batch, transforms, observed, owners, names = [], [], [], [], []
        for cloud, (points, part_labels) in enumerate(zip(clouds, labels)):
            for part in np.unique(part_labels):
                visible = points[part_labels == part]
                rng = rng_for(self.seed, "recognise-fit", int(part), len(visible))
                canonical, _, transform = canonicalise(visible, self.fit_points, rng, self.upsample_noise)
                batch.append(canonical)
                transforms.append(transform)
                observed.append(apply_transform(transform, visible))
                owners.append(cloud)
                names.append(f"part{int(part)}")
        pts = torch.from_numpy(np.stack(batch)).to(self.device)
        outs = [net(pts) for net in self.fit.values()]
        scores = torch.stack([surface_radial_distance(pts, p, q).mean(-1) for p, q in outs])
        pick = scores.argmin(0).cpu().numpy()
        dsqs: list[list[DSQ]] = [[] for _ in clouds]
        for i, owner in enumerate(owners):
            params, pose = (t[i].double().cpu().numpy() for t in outs[pick[i]])
            canonical_dsq = DSQ(params, pose, label=names[i])
            obs = torch.from_numpy(observed[i])[None]
            score = float(surface_radial_distance(obs, torch.from_numpy(params)[None], torch.from_numpy(pose)[None]).mean())
            dsq = canonical_dsq.transformed(invert_transform(transforms[i]))
            dsq.score = score
            dsqs[owner].append(dsq)
        return dsqs

    def refine(self, points: np.ndarray, labels: np.ndarray, dsqs: list[DSQ], viewpoint: np.ndarray,
               steps: int | None = None, lr: float | None = None, evidence: Any = None,
               table: TablePlane | None = None) -> list[DSQ]:
        """``dsqs`` (one per label of ``labels`` (n,), sorted) refined against the view of
        ``points`` (n, 3) from ``viewpoint`` (3,); scores recomputed on each part's points.
        ``steps``, ``lr``: the refinement's (None: :attr:`refine_steps`, :attr:`refine_lr`);
        ``evidence``: the view's :func:`~dsq.estimate.visibility.view_evidence` when the caller
        has it (None: built here from :attr:`seed` and ``table``, the
        :class:`~dsq.estimate.table.TablePlane` the object rests on, same frame; None: unknown)."""
        from dsq.estimate.visibility import view_evidence

        if evidence is None:
            evidence = view_evidence(points, viewpoint, seed=self.seed, table=table)
        return self._refine_views([(points, labels, dsqs, viewpoint, evidence)], steps, lr)[0]

    def _refine_views(self, views: Sequence[tuple[np.ndarray, np.ndarray, list[DSQ], np.ndarray, Any]],
                      steps: int | None = None, lr: float | None = None) -> list[list[DSQ]]:
        """:meth:`refine` of several (points, labels, dsqs, viewpoint, evidence) in one batch."""
        from dsq.estimate.hypotheses import ObjectView, refine_objects

        refined = refine_objects([ObjectView(*view) for view in views],
                                 self.refine_steps if steps is None else steps,
                                 self.refine_lr if lr is None else lr, tubes=self.tube_hypotheses)
        for (points, labels, _, _, _), dsqs in zip(views, refined):
            for part, dsq in zip(np.unique(labels), dsqs):
                dsq.score = part_score(points[labels == part], dsq)
        return refined

    def recognise(self, points: np.ndarray, viewpoint: np.ndarray | None = None,
                  table: TablePlane | None = None) -> list[DSQ]:
        """The full-shape estimate of the object seen as ``points`` (n, 3), same frame; with
        ``viewpoint`` (3,), where the sensor was in that frame, refined to agree with the view,
        and with ``table`` (a :class:`~dsq.estimate.table.TablePlane`, same frame) also to rest on
        that plane. Without a viewpoint the table is not used (there is no refinement)."""
        return self.recognise_many([points], [viewpoint], [table])[0]

    def recognise_many(self, clouds: Sequence[np.ndarray], viewpoints: Sequence[np.ndarray | None] | None = None,
                       tables: Sequence[TablePlane | None] | None = None) -> list[list[DSQ]]:
        """:meth:`recognise` of several objects (e.g. the objects of one scene), each cloud
        (n_i, 3) with its viewpoint (3,) and table (or None), in one batch per step: the
        networks see every cloud at once and the refinements descend together
        (:func:`dsq.estimate.hypotheses.refine_objects`), which costs little more than one
        object. Each object's estimate is the one :meth:`recognise` gives it alone, to float32
        rounding."""
        from dsq.estimate.visibility import view_evidence

        clouds = [np.asarray(points, dtype=np.float64) for points in clouds]
        if not clouds:
            return []
        viewpoints = [None] * len(clouds) if viewpoints is None else list(viewpoints)
        tables = [None] * len(clouds) if tables is None else list(tables)
        if not len(viewpoints) == len(tables) == len(clouds):
            raise ValueError("recognise_many: one viewpoint and one table (or None) per cloud")
        labels = self.segment_many(clouds)
        dsqs = self.fit_parts_many(clouds, labels)
        if self.refine_steps == 0:
            return dsqs
        seen = [i for i, viewpoint in enumerate(viewpoints) if viewpoint is not None]
        views = [(clouds[i], labels[i], dsqs[i], viewpoints[i],
                  view_evidence(clouds[i], viewpoints[i], seed=self.seed, table=tables[i])) for i in seen]
        for i, refined in zip(seen, self._refine_views(views)):
            dsqs[i] = refined
        return dsqs


def part_score(points: np.ndarray, dsq: DSQ) -> float:
    """Mean radial distance (m) of ``points`` (n, 3) to ``dsq``, same frame (soft-capped)."""
    pts = torch.from_numpy(np.asarray(points, dtype=np.float64))[None]
    params, pose = torch.from_numpy(dsq.params)[None], torch.from_numpy(dsq.pose)[None]
    return float(surface_radial_distance(pts, params, pose).mean())


def merge_small_parts(points: np.ndarray, labels: np.ndarray, min_points: int) -> np.ndarray:
    """Relabel the points of parts with fewer than ``min_points`` points (n,) with the label of
    their nearest point in a large part; the largest part is always kept."""
    values, counts = np.unique(labels, return_counts=True)
    large = values[(counts >= min_points) | (counts == counts.max())]
    keep = np.isin(labels, large)
    if keep.all():
        return labels
    _, nearest = cKDTree(points[keep]).query(points[~keep])
    merged = labels.copy()
    merged[~keep] = labels[keep][nearest]
    return merged
