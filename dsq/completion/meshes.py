"""The meshes the completion network trains on, and the rule that keeps evaluation out.

Two sources, both allowed to enter training:

- pybullet_data's procedurally generated ``random_urdfs`` from :data:`TRAINING_URDFS` on:
  000–099 are reserved for evaluation (:data:`dsq.eval.external.EVALUATION_URDFS` scores
  some of them), and :func:`training_urdf` refuses them;
- the project's own synthesised objects of the ``train`` split (stage ``synth``).

No household or toy mesh of pybullet_data is ever named here: the out-of-distribution
tables' meshes stay unseen (``tests/test_completion_meshes.py``).
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from dsq.body_union import MeshVolumeError, body_union
from dsq.errors import DsqError

__all__ = ["EvaluationMeshError", "TRAINING_URDFS", "training_urdf", "urdf_path"]

#: ``random_urdfs`` indices that training may use (pybullet_data ships 000–999).
TRAINING_URDFS: range = range(100, 1000)


class EvaluationMeshError(DsqError):
    """A mesh reserved for evaluation was asked for in training."""


def urdf_path(index: int) -> Path:
    """The path of ``random_urdfs/<index>/<index>.obj`` in pybullet_data (not checked)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "random_urdfs" / f"{index:03d}" / f"{index:03d}.obj"


def training_urdf(index: int) -> trimesh.Trimesh:
    """The ``random_urdfs`` mesh ``index`` as one watertight union of its bodies
    (:func:`dsq.body_union.body_union`); :class:`EvaluationMeshError` for an index outside
    :data:`TRAINING_URDFS`. Raises :class:`dsq.body_union.MeshVolumeError` when a body is
    not watertight (the caller skips the mesh)."""
    if index not in TRAINING_URDFS:
        raise EvaluationMeshError(f"random_urdfs {index:03d} is reserved for evaluation; training uses "
                                  f"{TRAINING_URDFS.start}–{TRAINING_URDFS.stop - 1}")
    path = urdf_path(index)
    if not path.is_file():
        raise MeshVolumeError(f"{path}: training mesh not found (is pybullet installed?)")
    mesh = trimesh.load(str(path), force="mesh", process=True)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    return body_union(mesh, str(path))
