"""The two ways the project poses a mesh and takes one view of it.

- **free pose**: the mesh turned to a random 3-D orientation, centred, scaled to a household
  size, seen from one of stage ``render``'s viewpoints (noise and intrinsics of stage
  ``render``); no table.
- **tabletop**: the mesh at rest on a table (z = 0) in one of its stable poses (trimesh's,
  drawn by their probabilities), a random yaw and a position in the grasp trials' placement
  area, seen from the grasp trials' fixed camera (:data:`TABLETOP_CAMERA`); the table is known.

The out-of-distribution tables of stage ``evaluate`` (:mod:`dsq.eval.external`) draw their
samples here, and so does the completion network's training set
(:mod:`dsq.completion.data`), on other meshes: the protocols are the same, the meshes never
are. Every draw comes from the generator the caller passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from dsq.estimate.table import TablePlane
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics, look_at
from dsq.render.settings import RenderSettings

__all__ = ["PLACEMENT", "PROTOCOLS", "SIZE_RANGE", "TABLE", "TABLETOP_CAMERA", "PosedView", "free_pose_view",
           "random_rotation", "stable_poses", "tabletop_view"]

#: The two protocols (module docstring).
PROTOCOLS: tuple[str, ...] = ("free_pose", "tabletop")
#: Longest side (m) of a posed mesh: uniform in this range.
SIZE_RANGE = (0.08, 0.18)
#: The grasp trials' fixed camera (:mod:`dsq.sim.scene`): eye and target (m, world frame,
#: table top z = 0), and their placement area x, y (m) (:class:`dsq.trials.trial.TrialSettings`);
#: a test checks both against the trials'.
TABLETOP_CAMERA = (np.array([1.2, 0.0, 0.6]), np.array([0.5, 0.0, 0.0]))
PLACEMENT = ((0.45, 0.6), (-0.12, 0.12))
#: The table of the tabletop protocol: z = 0, normal up.
TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)


@dataclass
class PosedView:
    """One view of a posed mesh: ``pose`` (4, 4) the similarity from the mesh's frame to the
    view's world, ``mesh`` the posed mesh, ``points`` (n, 3) the noisy view, ``camera_pose``
    (4, 4) camera-to-world (OpenCV axes), ``intrinsics``, ``pixels`` (n, 2) and ``depth`` (n,)
    the hits' image positions and noisy depths, ``view`` the viewpoint's index (0 on the
    table) and ``table`` the support plane (tabletop only)."""

    pose: np.ndarray
    mesh: trimesh.Trimesh
    points: np.ndarray
    camera_pose: np.ndarray
    intrinsics: Intrinsics
    pixels: np.ndarray
    depth: np.ndarray
    view: int
    table: TablePlane | None = None


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (4, 4) (a normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))


def stable_poses(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's stable resting poses (k, 4, 4) of ``mesh`` on z = 0 and their
    probabilities (k,), normalised."""
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh)
    return np.asarray(transforms), np.asarray(probabilities) / float(np.sum(probabilities))


def _labelled(mesh: trimesh.Trimesh) -> LabelledMesh:
    return LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))


def free_pose_view(base: trimesh.Trimesh, rng: np.random.Generator, settings: RenderSettings,
                   render_id: str) -> PosedView | None:
    """``base`` turned, centred and scaled by ``rng``, rendered from all of ``settings``'
    viewpoints (noise keyed by ``render_id``) and one of the kept views drawn by ``rng``;
    None when no view kept enough points."""
    from dsq.render.views import render_mesh

    pose = random_rotation(rng)
    pose[:3, :3] *= rng.uniform(*SIZE_RANGE) / float(base.extents.max())
    pose[:3, 3] = -pose[:3, :3] @ base.bounding_box.centroid
    mesh = base.copy().apply_transform(pose)
    views, _ = render_mesh(_labelled(mesh), render_id, settings)
    if not views:
        return None
    view = views[int(rng.integers(len(views)))]
    return PosedView(pose, mesh, view.points.astype(np.float64), view.camera_pose, settings.intrinsics, view.pixels,
                     view.depth, view.view)


def tabletop_view(base: trimesh.Trimesh, poses: tuple[np.ndarray, np.ndarray], rng: np.random.Generator,
                  settings: RenderSettings) -> PosedView:
    """``base`` at rest in one of its stable ``poses`` (transforms (k, 4, 4), probabilities
    (k,)), drawn by ``rng`` with its scale, yaw and place, seen from :data:`TABLETOP_CAMERA`."""
    from dsq.render.noise import noisy_depth
    from dsq.render.raycast import box_corners, build_scene, cast_views, face_normals, unproject

    transforms, probabilities = poses
    rest = transforms[int(rng.choice(len(transforms), p=probabilities))]
    scale = rng.uniform(*SIZE_RANGE) / float(base.extents.max())
    yaw = trimesh.transformations.rotation_matrix(rng.uniform(-np.pi, np.pi), [0.0, 0.0, 1.0])
    pose = yaw @ np.diag([scale, scale, scale, 1.0]) @ rest  # resting on z = 0, scaled about it
    mesh = base.copy().apply_transform(pose)
    shift = np.eye(4)  # the bounding box's centre to a random place of the placement area
    shift[:2, 3] = [rng.uniform(*PLACEMENT[0]), rng.uniform(*PLACEMENT[1])] - mesh.bounds.mean(axis=0)[:2]
    pose = shift @ pose
    mesh.apply_transform(shift)
    labelled = _labelled(mesh)
    camera_pose = look_at(*TABLETOP_CAMERA)
    intr = settings.intrinsics
    hits = cast_views(build_scene(labelled, nthreads=1), camera_pose[None], intr,
                      box_corners(*mesh.bounds), face_normals(labelled))[0]
    depth = noisy_depth(hits.depth, settings.noise_scale, rng)
    points = unproject(hits.pixels, depth, camera_pose, intr)
    return PosedView(pose, mesh, points, camera_pose, intr, hits.pixels, depth, 0, TABLE)
