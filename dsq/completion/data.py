"""The completion network's training set: views of training meshes, with labelled queries.

Each mesh (:mod:`dsq.completion.meshes`) is seen ``views`` times, alternately under the two
protocols of :mod:`dsq.view_protocols` (free pose, and at rest on the table with the table
known), each view its own pose, scale and noise. A view becomes:

- ``points`` (n, 3): ``n`` of its points, drawn at random, in the view frame
  (:mod:`dsq.completion.frame`), and ``table`` (5,) the table's code;
- ``queries`` (q, 3) in the same frame, half uniform over the frame's :data:`DOMAIN` and half
  near the surface (area-uniform surface samples plus Gaussian noise of
  :data:`SURFACE_NOISE` frame units), with ``inside`` (q,) their occupancy of the posed mesh
  (ray parity, :func:`dsq.metrics.iou.mesh_occupancy`).

Every draw comes from ``rng_for(seed, "completion", source, index, view)``: a view depends on
its mesh and the seed alone, whatever the worker count. The split is by mesh instance: the
last :data:`VAL_FRACTION` of each source's meshes validate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import trimesh

from dsq import view_protocols
from dsq.body_union import MeshVolumeError
from dsq.completion.frame import view_frame
from dsq.completion.meshes import TRAINING_URDFS, training_urdf
from dsq.errors import DsqError
from dsq.metrics.iou import mesh_occupancy
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for

__all__ = ["DOMAIN", "SURFACE_NOISE", "VAL_FRACTION", "CompletionSet", "MeshSource", "build_set", "view_example"]

#: The box of the view frame the network is trained and queried in: the visible extent is
#: about 1, and the unseen side lies behind (z > 0).
DOMAIN = (np.array([-1.6, -1.6, -1.2]), np.array([1.6, 1.6, 2.8]))
#: Standard deviation (frame units) of the near-surface queries' offsets.
SURFACE_NOISE = 0.06
#: Share of each source's meshes held out for validation (the last ones).
VAL_FRACTION = 0.1


@dataclass(frozen=True)
class MeshSource:
    """One training mesh: ``source`` (``random_urdfs`` or ``synth``), ``index`` and, for a
    synthesised object, its mesh ``path``."""

    source: str
    index: int
    path: str = ""

    def load(self) -> trimesh.Trimesh | None:
        """The mesh (None when it cannot be scored: not watertight, or no volume)."""
        try:
            mesh = (training_urdf(self.index) if self.source == "random_urdfs"
                    else trimesh.load(self.path, force="mesh", process=True))
        except MeshVolumeError:
            return None
        return mesh if mesh.is_volume and mesh.extents is not None else None


@dataclass
class CompletionSet:
    """Stacked examples: ``points`` (N, n, 3), ``table`` (N, 5), ``queries`` (N, q, 3)
    float32, ``inside`` (N, q) bool, ``mesh`` (N,) the example's mesh index in the source list."""

    points: np.ndarray
    table: np.ndarray
    queries: np.ndarray
    inside: np.ndarray
    mesh: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def view_example(view: view_protocols.PosedView, points: int, queries: int, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(points (n, 3), table (5,), queries (q, 3), inside (q,)) of one view (module docstring)."""
    frame = view_frame(view.points, view.camera_pose[:3, 3], view.table)
    pick = rng.choice(len(view.points), points, replace=len(view.points) < points)
    uniform = rng.uniform(*DOMAIN, size=(queries // 2, 3))
    surface, _ = trimesh.sample.sample_surface(view.mesh, queries - queries // 2, seed=int(rng.integers(1 << 31)))
    near = frame.to_frame(surface) + rng.normal(scale=SURFACE_NOISE, size=surface.shape)
    q = np.concatenate([uniform, near])
    inside = mesh_occupancy(view.mesh, frame.from_frame(q))
    return (frame.to_frame(view.points[pick]).astype(np.float32), frame.table_code, q.astype(np.float32), inside)


def _mesh_examples(job: tuple[int, MeshSource, int, int, int, int, RenderSettings]) -> list[tuple]:
    position, source, views, points, queries, seed, render = job
    mesh = source.load()
    if mesh is None:
        return []
    poses = None
    out = []
    for k in range(views):
        rng = rng_for(seed, "completion", source.source, source.index, k)
        if k % 2 == 0:
            view = view_protocols.free_pose_view(mesh, rng, render, f"completion-{source.source}-{source.index}-{k}")
        else:
            if poses is None:
                poses = view_protocols.stable_poses(mesh)
            view = view_protocols.tabletop_view(mesh, poses, rng, render)
        if view is None or len(view.points) < render.min_points:
            continue
        out.append((*view_example(view, points, queries, rng), position))
    return out


def build_set(sources: Sequence[MeshSource], views: int, points: int, queries: int, seed: int,
              render: RenderSettings, workers: int = 1) -> CompletionSet:
    """The examples of every mesh of ``sources`` (``views`` each, fewer where a view saw too
    little), in source order, on ``workers`` processes."""
    from dsq.workers import process_pool

    jobs = [(i, s, views, points, queries, seed, render) for i, s in enumerate(sources)]
    if workers > 1:
        with process_pool(workers) as pool:
            results = list(pool.map(_mesh_examples, jobs, chunksize=4))
    else:
        results = [_mesh_examples(j) for j in jobs]
    rows = [r for rs in results for r in rs]
    if not rows:
        raise CompletionDataError("no training mesh gave a usable view")
    return CompletionSet(*(np.stack([r[i] for r in rows]) for i in range(4)), np.array([r[4] for r in rows]))


class CompletionDataError(DsqError):
    """The completion training set could not be built (one line)."""


def training_sources(urdfs: int, objects_dir: Path | None, max_objects: int = 1_000_000) -> list[MeshSource]:
    """The first ``urdfs`` meshes of :data:`TRAINING_URDFS`, then the first ``max_objects``
    ``train``-split objects of ``objects_dir`` (stage ``synth``; None: none)."""
    from dsq.objects.table import read_object_table

    if not 0 <= urdfs <= len(TRAINING_URDFS):
        raise CompletionDataError(f"train_complete.urdfs {urdfs}: there are {len(TRAINING_URDFS)} training meshes")
    sources = [MeshSource("random_urdfs", i) for i in TRAINING_URDFS[:urdfs]]
    if objects_dir is not None:
        rows = read_object_table(objects_dir, ("object_id", "split", "mesh"))
        train = [MeshSource("synth", i, r["mesh"]) for i, r in enumerate(rows) if r["split"] == "train"]
        sources += train[:max_objects]
    return sources


def split_sources(sources: Sequence[MeshSource]) -> tuple[list[MeshSource], list[MeshSource]]:
    """(train, val): per source kind, the last :data:`VAL_FRACTION` of its meshes validate."""
    train, val = [], []
    for kind in dict.fromkeys(s.source for s in sources):
        group = [s for s in sources if s.source == kind]
        cut = len(group) - max(1, int(round(VAL_FRACTION * len(group)))) if len(group) > 1 else len(group)
        train += group[:cut]
        val += group[cut:]
    return train, val
