"""A picture of a scene's results over its depth frame, at the frame's own pixel size.

The depth frame in grey (no return: black); per object, in its own colour: its mask (tinted,
outlined), the projected outline of each of its DSQs (dashed: the convex hull of the part's
projected surface samples, exact for convex parts) and its best grasp (the open hand's
fingers and approach, seen from the camera); the scene's best grasp drawn thicker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsq.atomic import save_png
from dsq.cloud.frames import apply_transform, invert_transform
from dsq.render.camera import Intrinsics
from dsq.scene.pipeline import SceneResult
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface

__all__ = ["gripper_outline", "project_outline", "scene_png"]

#: Finger length (m) drawn back from the pads' centre, and the approach stem behind the palm.
FINGER_LENGTH, STEM_LENGTH = 0.045, 0.05
#: Surface samples per DSQ for its projected outline.
OUTLINE_SAMPLES = 800


def _project(points: np.ndarray, to_camera: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pixel coordinates (n, 2) of output-frame ``points`` (n, 3) in front of the camera
    (those behind it are dropped); ``to_camera`` (4, 4) output-to-camera."""
    camera = apply_transform(to_camera, points)
    return intrinsics.project(camera[camera[:, 2] > 1e-6])


def project_outline(dsq: DSQ, to_camera: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(k, 2) closed polygon (u, v): the convex hull of ``dsq``'s projected surface samples;
    empty when fewer than three project in front of the camera."""
    from scipy.spatial import ConvexHull, QhullError

    samples, _ = sample_surface(dsq, OUTLINE_SAMPLES, rng_for(0, "scene-outline"))
    uv = _project(samples, to_camera, intrinsics)
    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError):
        return np.zeros((0, 2))
    return uv[np.append(hull.vertices, hull.vertices[0])]


def gripper_outline(pose: np.ndarray, opening: float) -> np.ndarray:
    """(6, 3) polyline of an open hand in the output frame, for a §6 gripper ``pose`` (4, 4)
    (fingers close along y, approach along z) and finger ``opening`` (m): left fingertip,
    left finger's root, right finger's root, right fingertip, then the palm's centre and the
    approach stem behind it."""
    half = 0.5 * opening
    local = np.array([[0.0, half, 0.01], [0.0, half, -FINGER_LENGTH], [0.0, -half, -FINGER_LENGTH],
                      [0.0, -half, 0.01], [0.0, 0.0, -FINGER_LENGTH], [0.0, 0.0, -FINGER_LENGTH - STEM_LENGTH]])
    return apply_transform(np.asarray(pose, dtype=np.float64), local)


def _depth_image(depth: np.ndarray) -> np.ndarray:
    """(H, W) grey levels in [0, 1] of ``depth`` (near bright), 0 where there is no return."""
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        return np.zeros(depth.shape)
    lo, hi = np.percentile(depth[valid], (1.0, 99.0))
    grey = 1.0 - np.clip((depth - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    return np.where(valid, 0.15 + 0.85 * grey, 0.0)


def scene_png(result: SceneResult, depth: np.ndarray, path: str | Path, title: str = "") -> None:
    """Write the picture of ``result`` (module docstring) over its ``depth`` frame (H, W) to
    ``path``, W × H pixels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patheffects as effects
    import matplotlib.pyplot as plt

    intrinsics = result.intrinsics
    height, width = depth.shape
    fig = plt.figure(figsize=(width / 100, height / 100))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(_depth_image(np.asarray(depth, dtype=np.float64)), cmap="gray", vmin=0.0, vmax=1.0,
              interpolation="nearest")
    colours = plt.get_cmap("tab10")
    to_camera = invert_transform(result.camera_pose)
    best = result.ranking[0].object if result.ranking else None
    halo = [effects.Stroke(linewidth=4, foreground="white"), effects.Normal()]
    for k, obj in enumerate(result.objects):
        colour = colours(k % 10)
        tint = np.zeros((height, width, 4))
        tint[obj.mask] = (*colour[:3], 0.35)
        ax.imshow(tint, interpolation="nearest")
        ax.contour(obj.mask.astype(float), levels=[0.5], colors=[colour], linewidths=1.0)
        for dsq in obj.dsqs:
            outline = project_outline(dsq, to_camera, intrinsics)
            ax.plot(outline[:, 0], outline[:, 1], "--", color=colour, linewidth=1.0)
        if obj.grasps:
            grasp = obj.grasps[0]
            uv = _project(gripper_outline(grasp.pose, grasp.opening), to_camera, intrinsics)
            if len(uv) == 6:
                line = 3.0 if k == best else 1.8
                for part in (uv[:4], uv[4:]):
                    ax.plot(part[:, 0], part[:, 1], "-", color=colour, linewidth=line, path_effects=halo)
        ax.text(obj.bbox[0], obj.bbox[1] - 3, f"{k}: {len(obj.grasps)} grasps", color=colour, fontsize=8,
                path_effects=[effects.Stroke(linewidth=2.5, foreground="black"), effects.Normal()])
    if title:
        ax.text(5, 14, title, color="white", fontsize=9,
                path_effects=[effects.Stroke(linewidth=2.5, foreground="black"), effects.Normal()])
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_axis_off()
    save_png(fig, path, dpi=100, tight=False)
