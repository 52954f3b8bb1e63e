"""A union of posed DSQs as one watertight triangle mesh (manifold3d booleans)."""

from __future__ import annotations

from typing import Sequence

import manifold3d as mf
import numpy as np
import trimesh

from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh


def union_mesh(dsqs: Sequence[DSQ], resolution: int = 16) -> trimesh.Trimesh:
    """The boolean union of ``dsqs`` (each meshed by :func:`dsq_mesh`), merged into one
    watertight mesh in the DSQs' reporting frame."""
    if not dsqs:
        raise ValueError("union_mesh needs at least one DSQ")
    solids = []
    for dsq in dsqs:
        # The grid mesh is manifold by its indices (a cone's tip keeps coincident but
        # distinct vertices), which is what manifold3d checks.
        part = dsq_mesh(dsq, resolution)
        mesh = mf.Mesh(np.asarray(part.vertices, np.float32), np.asarray(part.faces, np.uint32))
        solids.append(mf.Manifold(mesh))
    out = mf.Manifold.batch_boolean(solids, mf.OpType.Add).to_mesh()
    vertices = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(out.tri_verts, dtype=np.int64).reshape(-1, 3)
    return trimesh.Trimesh(vertices, faces, process=False)
