"""Pictures for people: a partial cloud over its fitted DSQs, from two viewpoints, and the
flat-shaded mesh drawing that the report's figures share."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dsq.atomic import save_png
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface

#: Two views a quarter-turn-and-a-half apart, so the unseen side of the cloud shows in one.
VIEWS: tuple[tuple[float, float], ...] = ((25.0, -60.0), (25.0, 120.0))


def cloud_and_shapes_png(points: np.ndarray, dsqs: Sequence[DSQ], path: str | Path,
                         title: str = "", surface_points: int = 1500) -> None:
    """Write a PNG: ``points`` (n, 3) in black over area-uniform samples of each DSQ's surface
    (one colour per part), same frame, two viewpoints side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = rng_for(0)
    surfaces = [sample_surface(d, surface_points, rng)[0] for d in dsqs]
    everything = np.concatenate([points, *surfaces]) if surfaces else points
    centre = (everything.min(0) + everything.max(0)) / 2
    half = (everything.max(0) - everything.min(0)).max() / 2 * 1.05
    shown = points[rng.permutation(len(points))[:4000]]
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(10, 5))
    for i, (elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        for j, s in enumerate(surfaces):
            ax.scatter(*s.T, s=2, alpha=0.25, color=colours(j % 10), label=dsqs[j].label or f"part {j}")
        ax.scatter(*shown.T, s=1, color="black", label="observed")
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev, azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        if i == 0:
            ax.legend(loc="upper left", fontsize=7, markerscale=4)
    if title:
        fig.suptitle(title)
    save_png(fig, path)


#: Direction (unit, in the view frame) of the light that shades the surfaces.
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def shade_mesh(ax: Any, vertices: np.ndarray, faces: np.ndarray, colour: np.ndarray, alpha: float,
           view: np.ndarray) -> None:
    """Draw a triangle mesh (vertices (v, 3), faces (f, 3)) as flat-shaded polygons: Lambert
    shading of each face against a light fixed relative to the ``view`` direction (3,)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    triangles = vertices[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(view, up)
    right /= np.linalg.norm(right) + 1e-12
    light = _LIGHT[0] * right + _LIGHT[1] * np.cross(right, view) + _LIGHT[2] * -view
    brightness = 0.35 + 0.65 * np.abs(normals @ light)  # two-sided: hull faces need not be oriented
    colours = np.clip(colour[None, :3] * brightness[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(triangles, facecolors=np.c_[colours, np.full(len(colours), alpha)],
                                         edgecolors="none"))


def frame_axes(ax: Any, centre: np.ndarray, half: float, elev: float, azim: float) -> None:
    """A 3-D axes showing the cube of half-side ``half`` around ``centre`` (3,), equal scales,
    from ``elev``, ``azim`` (degrees), without axes."""
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev, azim)
    ax.set_axis_off()


def view_direction(elev: float, azim: float) -> np.ndarray:
    """The unit direction (3,) a matplotlib 3-D camera at ``elev``, ``azim`` (degrees) looks in."""
    e, a = np.radians(elev), np.radians(azim)
    return -np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def dsqs_mesh(dsqs: Sequence[DSQ], resolution: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """One triangle soup of all parts: vertices (v, 3) and faces (f, 3), a coarse mesh each."""
    from dsq.shape.surface import dsq_mesh

    vertices, faces, offset = [], [], 0
    for d in dsqs:
        mesh = dsq_mesh(d, resolution)
        vertices.append(np.asarray(mesh.vertices))
        faces.append(np.asarray(mesh.faces) + offset)
        offset += len(mesh.vertices)
    return np.concatenate(vertices), np.concatenate(faces)
