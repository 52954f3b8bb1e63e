"""Seeded placements of a clutter scene's objects: VGN's *packed* and *pile* scenes.

**Packed** (:func:`packed_layout`): every object stands *upright* (:func:`upright_rotation`)
at a random quarter turn about the vertical plus a small jitter, in a grid of
``round(√n)`` rows along x (away from the robot) and as many columns along y as it takes,
each object's footprint (the box of its rotated mesh) beside its neighbours' with gaps drawn
from ``packed_gap`` (2–3 cm: room for a finger, no more); the grid's order is a seeded
shuffle and the grid is centred on ``center`` with a small random shift. Each object is put
down with its lowest point 2 mm above the table, then all settle together.

**Pile** (:func:`pile_layout`): a virtual box of ``box_half`` half sizes stands on the table
about ``center`` (:class:`dsq.clutter.scene.WallBox`); the objects are dropped into it one at
a time in the drawn order, each at a uniformly random orientation (a unit quaternion from
four normal draws, as :func:`dsq.trials.trial.placement`) and a random xy inside the box, its
lowest point 2 cm above the highest point of what is already there, and settles before the
next; then the walls go and the pile settles once more (it slumps).

In both, an object that ends outside the clearing area (:attr:`LayoutSettings.area`) or off
the table is taken out (parked, :meth:`dsq.clutter.scene.ClutterScene.park`) and does not
count as one of the scene's objects, as VGN's simulation removes what falls outside its
workspace. The same generator state gives the same placement, and the physics is
deterministic, so the same seed gives the same settled scene.

**Upright** is, of the six orientations that put one of the object frame's axes (±x, ±y,
±z) up, the tallest one that stands: its tipping angle (the angle the object must lean
before its centre of mass, uniform density, passes the edge of its support polygon, the
convex hull of the vertices within :data:`SUPPORT_BAND` of its lowest point) is at least
:data:`MIN_TIPPING`, and some horizontal side of its box is at most the hand's widest grasp
(:data:`dsq.grasp.antipodal.MAX_WIDTH`) so that it can be grasped across the top. A pringles
can stands on its end, a snack box on its long narrow side, a hammer lies on its side (on
its handle's end it would topple); an object that stands in none of them (a ball, a thin
can, a hammer, whose handle keeps the head's face from being its whole support) takes the
one of lowest centre of mass, where it would fall to (a lying can, a hammer flat on its
head's side, a ball its own frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsq.clutter.scene import ClutterScene, WallBox
from dsq.grasp.antipodal import MAX_WIDTH

__all__ = [
    "LAYOUTS",
    "MIN_TIPPING",
    "SUPPORT_BAND",
    "LayoutSettings",
    "lay_out",
    "packed_layout",
    "pile_layout",
    "tipping_angle",
    "upright_rotation",
]

#: The two layouts.
LAYOUTS: tuple[str, ...] = ("packed", "pile")
#: Vertices within this height (m) of an object's lowest point make its support polygon: a
#: flat face's vertices are, a round side's (a lying can of 48 segments) only in a strip a
#: few millimetres wide.
SUPPORT_BAND = 5e-4
#: An orientation stands when its tipping angle is at least this (rad).
MIN_TIPPING = math.radians(15.0)


@dataclass(frozen=True)
class LayoutSettings:
    """Where and how the objects go (m, rad): the layouts' ``center`` (xy) on the table,
    the packed grid's ``packed_gap`` range between neighbours, ``yaw_jitter`` about its
    quarter turns and ``shift`` of the whole grid; the pile's box ``box_half`` (xy inner half
    sizes) and ``box_height``; the clearing ``area`` ((2, 2): low and high xy corners):
    objects outside it are taken out. ``settle_time``: the longest settle (s)."""

    center: tuple[float, float] = (0.52, 0.0)
    packed_gap: tuple[float, float] = (0.02, 0.03)
    yaw_jitter: float = math.radians(10.0)
    shift: float = 0.02
    box_half: tuple[float, float] = (0.11, 0.11)
    box_height: float = 0.15
    area: tuple[tuple[float, float], tuple[float, float]] = ((0.3, -0.28), (0.78, 0.28))
    settle_time: float = 3.0

    def wall_box(self) -> WallBox:
        """The pile's virtual box."""
        return WallBox(self.center, self.box_half, self.box_height)

    def area_box(self, table_top: float, height: float = 0.35) -> np.ndarray:
        """(2, 3) the clearing area as a box from 1 cm below the table to ``height`` above it:
        the camera's crop and the on-table test."""
        (x0, y0), (x1, y1) = self.area
        return np.array([[x0, y0, table_top - 0.01], [x1, y1, table_top + height]])


def _rotation_to_z(axis: np.ndarray) -> np.ndarray:
    """(3, 3) a rotation taking the unit ``axis`` (3,) onto +z."""
    import trimesh

    return np.asarray(trimesh.geometry.align_vectors(axis, [0.0, 0.0, 1.0]))[:3, :3]


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tipping_angle(vertices: np.ndarray, com: np.ndarray) -> float:
    """The tipping angle (rad, 0 when it does not stand) of an object whose ``vertices``
    (v, 3) and centre of mass ``com`` (3,) are given in a frame with z up (module
    docstring)."""
    from scipy.spatial import ConvexHull, QhullError

    low = vertices[:, 2].min()
    support = vertices[vertices[:, 2] <= low + SUPPORT_BAND, :2]
    height = float(com[2] - low)
    if len(support) < 3 or height <= 0.0:
        return 0.0
    try:
        hull = ConvexHull(support)
    except QhullError:
        return 0.0  # a line or a point of support
    # Inside: every equation's a·x + b·y + c <= 0; the margin is the smallest −(a·x + b·y + c).
    margin = float(-(hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]).max())
    return max(0.0, math.atan2(margin, height))


def upright_rotation(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation that stands the object (mesh ``vertices`` (v, 3), ``faces`` (f, 3),
    object frame) upright (module docstring)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    com = np.asarray(mesh.center_mass if mesh.is_volume else mesh.vertices.mean(axis=0))
    options = []
    for k, axis in enumerate(np.concatenate([np.eye(3)[::-1], -np.eye(3)[::-1]])):  # +z, +y, +x, −z, −y, −x
        rot = _rotation_to_z(axis)
        turned = vertices @ rot.T
        extent = np.ptp(turned, axis=0)
        angle = tipping_angle(turned, rot @ com)
        graspable = float(extent[:2].min()) <= MAX_WIDTH
        com_height = float((rot @ com)[2] - turned[:, 2].min())
        options.append((rot, float(extent[2]), angle, graspable, k, com_height))
    standing = [o for o in options if o[2] >= MIN_TIPPING and o[3]]
    if standing:  # the tallest that stands; ties: the order above
        return max(standing, key=lambda o: (round(o[1], 4), -o[4]))[0]
    # Stands nowhere: the pose of lowest centre of mass, where it would fall to (ties: the
    # order above, so a ball keeps its own frame).
    return min(options, key=lambda o: (round(o[5], 4), o[4]))[0]


def _place_pose(rotation: np.ndarray, vertices: np.ndarray, centre_xy: np.ndarray, bottom: float) -> np.ndarray:
    """(4, 4) the pose with ``rotation`` (3, 3) that puts the box of the rotated ``vertices``
    (v, 3) at ``centre_xy`` (2,) with the lowest point at height ``bottom``."""
    turned = vertices @ rotation.T
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:2, 3] = centre_xy - 0.5 * (lo[:2] + hi[:2])
    pose[2, 3] = bottom - lo[2]
    return pose


def _take_out_strays(scene: ClutterScene, settings: LayoutSettings) -> list[int]:
    """Park every active object outside the clearing area; the indices still on the table."""
    import mujoco

    area = settings.area_box(scene.config.table_top)
    for i in np.flatnonzero(scene.active):
        if not scene.on_table(int(i), area):
            scene.park(int(i))
    mujoco.mj_forward(scene.model, scene.data)
    return [int(i) for i in np.flatnonzero(scene.active)]


def packed_layout(scene: ClutterScene, rng: np.random.Generator, settings: LayoutSettings) -> list[int]:
    """Stand every object of ``scene`` upright in a grid (module docstring) and settle; the
    indices of the objects on the table afterwards."""
    n = len(scene.objects)
    order = rng.permutation(n)
    rows = max(1, int(round(math.sqrt(n))))
    cols = int(math.ceil(n / rows))
    rotations, extents = {}, {}
    for i in order:
        obj = scene.objects[int(i)]
        yaw = 0.5 * math.pi * int(rng.integers(4)) + rng.uniform(-settings.yaw_jitter, settings.yaw_jitter)
        rot = _about_z(yaw) @ upright_rotation(obj.vertices, obj.faces)
        rotations[int(i)] = rot
        extents[int(i)] = np.ptp(obj.vertices @ rot.T, axis=0)
    grid = [[int(i) for i in order[r * cols : (r + 1) * cols]] for r in range(rows)]
    grid = [row for row in grid if row]
    depths = [max(extents[i][0] for i in row) for row in grid]
    row_gaps = rng.uniform(*settings.packed_gap, size=max(0, len(grid) - 1))
    x_size = sum(depths) + float(row_gaps.sum())
    centre = np.asarray(settings.center, dtype=np.float64) + rng.uniform(-settings.shift, settings.shift, 2)
    x = centre[0] - 0.5 * x_size
    top = scene.config.table_top
    for r, row in enumerate(grid):
        x_mid = x + 0.5 * depths[r]
        gaps = rng.uniform(*settings.packed_gap, size=max(0, len(row) - 1))
        widths = [extents[i][1] for i in row]
        y = centre[1] - 0.5 * (sum(widths) + float(gaps.sum()))
        for k, i in enumerate(row):
            y_mid = y + 0.5 * widths[k]
            obj = scene.objects[i]
            scene.place(i, _place_pose(rotations[i], obj.vertices, np.array([x_mid, y_mid]), top + 0.002))
            y += widths[k] + (gaps[k] if k < len(gaps) else 0.0)
        x += depths[r] + (row_gaps[r] if r < len(row_gaps) else 0.0)
    scene.settle(max_time=settings.settle_time)
    return _take_out_strays(scene, settings)


def pile_layout(scene: ClutterScene, rng: np.random.Generator, settings: LayoutSettings) -> list[int]:
    """Drop every object of ``scene`` into the virtual box one at a time, take the walls away
    and settle (module docstring); the indices of the objects on the table afterwards."""
    from scipy.spatial.transform import Rotation

    if scene.walls is None:
        raise ValueError("a pile layout needs a scene built with the pile's walls")
    scene.raise_walls()
    half = np.asarray(settings.box_half, dtype=np.float64)
    centre = np.asarray(settings.center, dtype=np.float64)
    for i in rng.permutation(len(scene.objects)):
        i = int(i)
        obj = scene.objects[i]
        quaternion = rng.normal(size=4)
        rot = Rotation.from_quat(quaternion / np.linalg.norm(quaternion)).as_matrix()
        turned = obj.vertices @ rot.T
        reach = 0.5 * np.ptp(turned[:, :2], axis=0)
        room = np.maximum(half - reach - 0.005, 0.0)
        xy = centre + rng.uniform(-1.0, 1.0, 2) * room
        tops = [scene.world_vertices(int(j))[:, 2].max() for j in np.flatnonzero(scene.active)]
        bottom = max([scene.config.table_top, *tops]) + 0.02
        scene.place(i, _place_pose(rot, obj.vertices, xy, bottom))
        scene.settle(max_time=0.5 * settings.settle_time)
    scene.remove_walls()
    scene.settle(max_time=settings.settle_time)
    return _take_out_strays(scene, settings)


def lay_out(scene: ClutterScene, layout: str, rng: np.random.Generator, settings: LayoutSettings) -> list[int]:
    """:func:`packed_layout` or :func:`pile_layout` by name (one of :data:`LAYOUTS`)."""
    if layout == "packed":
        return packed_layout(scene, rng, settings)
    if layout == "pile":
        return pile_layout(scene, rng, settings)
    raise ValueError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
