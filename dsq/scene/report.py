"""A scene's results as files: the JSON document (schema in docs/scene.md) and the mesh of all
objects' estimates.

JSON, in the output frame (``frame``: ``"robot"`` or ``"camera"``), metres:

- ``frame``, ``image`` (``width``, ``height``), ``camera_pose`` (4 × 4 camera-to-output);
- ``table``: ``plane`` [a, b, c, d] of n·x + d = 0, n unit and pointing up (towards the
  camera), and ``points``, the returns on it;
- ``objects``, largest first: ``id`` (its index), ``bbox`` [u0, v0, u1, v1] (pixels,
  half-open), ``points`` (its returns), ``primitives`` (DESIGN.md §2 DSQ JSON, as
  :func:`dsq.shape.primitive.primitives_to_json` writes it), ``grasps`` (best first, each
  ``{"pose", "width", "score"}`` as ``python -m dsq grasp`` prints them), ``note`` (why it
  has no grasp, else null);
- ``ranking``: every grasp of the scene, best first, ``{"object", "grasp", "score"}``
  (indices into ``objects`` and its ``grasps``);
- ``notes``: what was left out of the frame and why.
"""

from __future__ import annotations

import json
from typing import Any

import trimesh

from dsq.scene.pipeline import SceneResult
from dsq.shape.primitive import primitives_to_json

__all__ = ["scene_json", "scene_mesh"]


def scene_json(result: SceneResult) -> dict[str, Any]:
    """The JSON document (module docstring) of ``result``, as plain Python values."""
    intrinsics = result.intrinsics
    return {
        "frame": result.frame,
        "image": {"width": intrinsics.width, "height": intrinsics.height},
        "camera_pose": [[float(v) for v in row] for row in result.camera_pose],
        "table": {"plane": [float(v) for v in result.table.as_array()], "points": result.table_points},
        "objects": [
            {
                "id": k,
                "bbox": [int(v) for v in obj.bbox],
                "points": int(len(obj.points)),
                "primitives": json.loads(primitives_to_json(obj.dsqs))["primitives"],
                "grasps": [g.to_json() for g in obj.grasps],
                "note": obj.note,
            }
            for k, obj in enumerate(result.objects)
        ],
        "ranking": [{"object": r.object, "grasp": r.grasp, "score": r.score} for r in result.ranking],
        "notes": list(result.notes),
    }


def scene_mesh(result: SceneResult, resolution: int = 16) -> trimesh.Trimesh:
    """One watertight mesh of every object's DSQs (their boolean union,
    :func:`dsq.shape.union.union_mesh`), in the output frame."""
    from dsq.shape.union import union_mesh

    return union_mesh([d for obj in result.objects for d in obj.dsqs], resolution)
