"""One watertight solid for a mesh made of several bodies.

A mesh file often holds its object as several closed bodies that touch or overlap (teddy's 15
convex pieces, pybullet_data's random objects of 2–6 boxes and cylinders). Ray parity on the
raw file counts the space where two bodies overlap as empty; the object is their union.
"""

from __future__ import annotations

import numpy as np
import trimesh

from dsq.errors import DsqError

__all__ = ["MeshVolumeError", "body_union"]


class MeshVolumeError(DsqError):
    """A body of a mesh is not a watertight volume; one line naming the mesh."""


def body_union(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    """One watertight mesh for the union of the bodies (connected components) of ``mesh``
    (manifold3d's boolean union). Raises :class:`MeshVolumeError` when a body is not a
    watertight volume."""
    bodies = mesh.split(only_watertight=False, repair=False)  # repair would quietly fill holes
    if not all(b.is_volume for b in bodies):
        raise MeshVolumeError(f"{name}: a body is not a watertight volume, cannot score IoU against it")
    if len(bodies) == 1:
        return mesh
    import manifold3d

    solids = [manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(b.vertices, np.float64),
                                                  tri_verts=np.asarray(b.faces, np.uint32))) for b in bodies]
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add).to_mesh()
    # process=False: merging near-coincident vertices of touching bodies would pinch edges.
    return trimesh.Trimesh(np.asarray(union.vert_properties)[:, :3], np.asarray(union.tri_verts), process=False)
