"""Collision check of the Franka Panda hand and its open fingers (thesis §3.2).

Geometry from pybullet's data (``franka_panda/panda.urdf`` and its collision meshes
``meshes/collision/hand.obj``, ``finger.obj``). The URDF gives the finger joints' origin
(0.0584 m along the hand's z), their axes (±y), the right finger's π turn about z and the
0.04 m joint limit (0.08 m stroke). Both collision meshes are convex (their hulls' volumes
match the meshes' to within 0.04 %), so each link is its convex hull here: a solid, which
makes the table test exact and containment tests simple.

Frames: the gripper frame of DESIGN.md §6 sits ``tcp_offset`` along the hand frame's z, with
the same axes (fingers close along y, approach along z). The fingers' inner (y ≈ 0) pads run
from 0.0362 to 0.0538 m above the finger joint, i.e. 0.0946–0.1122 m along the hand z: their
middle is 0.1034 m, Franka's own flange-to-fingertip-centre offset, which is the default.

Checks, for candidate poses (g, 4, 4) and openings (g,):
- table: every hull vertex must stay above the plane (exact for convex links), vectorised;
- object: python-fcl triangle-BVH tests of the three links against the DSQ meshes
  (:func:`~dsq.shape.surface.dsq_mesh`), plus vectorised containment tests (a link wholly
  inside a part, a part wholly inside a link) that surface intersection alone would miss.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import fcl
import numpy as np
import trimesh
from scipy.optimize import linprog

from dsq.shape.implicit import log_implicit_posed
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh

#: Franka's flange-to-fingertip-centre offset (m) along the hand z: the §6 gripper origin.
TCP_OFFSET = 0.1034
#: Default extra opening beyond the contact width (m), i.e. half of it on each side.
CLEARANCE = 0.005
#: Lowest hull vertex may come this close to the table plane (m) before it counts as contact.
TABLE_MARGIN = 0.001


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll–pitch–yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _origin(element: ET.Element | None) -> np.ndarray:
    """The 4 × 4 transform of a URDF ``<origin>`` (identity when absent)."""
    out = np.eye(4)
    if element is not None:
        out[:3, :3] = _rpy_matrix(*map(float, element.get("rpy", "0 0 0").split()))
        out[:3, 3] = [float(v) for v in element.get("xyz", "0 0 0").split()]
    return out


def _planes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Face planes of a convex mesh: outward normals (f, 3) and offsets (f,), inside iff
    normals · x <= offsets."""
    normals = np.asarray(mesh.face_normals)
    return normals, np.einsum("fi,fi->f", normals, mesh.triangles[:, 0])


def inscribed_box(mesh: trimesh.Trimesh) -> np.ndarray:
    """A large axis-aligned box inside a convex mesh: corners (2, 3) = (low, high).

    Linear programme over the centre c and half-extents e: every corner inside every face
    plane (n · c + |n| · e <= offset) while maximising Σ e_i / E_i, E the mesh's own AABB
    half-extents (so no axis is sacrificed to another).
    """
    normals, offsets = _planes(mesh)
    extents = 0.5 * (mesh.bounds[1] - mesh.bounds[0])
    cost = np.concatenate([np.zeros(3), -1.0 / extents])
    result = linprog(
        cost, A_ub=np.hstack([normals, np.abs(normals)]), b_ub=offsets,
        bounds=[(None, None)] * 3 + [(0.0, None)] * 3,
    )
    if result.status != 0:
        raise RuntimeError(f"no inscribed box for the hand mesh: {result.message}")
    centre, half = result.x[:3], result.x[3:]
    return np.stack([centre - half, centre + half])


def _convex(path: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh")
    mesh.merge_vertices()  # the OBJ repeats every vertex per face
    return mesh.convex_hull


@dataclass(frozen=True, eq=False)  # eq=False: hashed by identity, for the BVH cache
class PandaHand:
    """The Panda hand's collision geometry.

    ``palm`` convex hull in the hand frame; ``finger`` convex hull in the left finger's link
    frame; ``left_origin``/``right_origin`` (4, 4) the finger joints' origins in the hand
    frame, ``left_axis``/``right_axis`` (3,) their prismatic axes, ``right_collision`` (4, 4)
    the right finger's collision origin (a π turn about z); ``max_opening`` (m) the stroke;
    ``palm_box``/``finger_box`` (2, 3) boxes inscribed in the hulls (:func:`inscribed_box`),
    in the link frames; ``tcp_offset`` (m) the §6 gripper origin along the hand z.
    """

    palm: trimesh.Trimesh
    finger: trimesh.Trimesh
    left_origin: np.ndarray
    right_origin: np.ndarray
    left_axis: np.ndarray
    right_axis: np.ndarray
    right_collision: np.ndarray
    max_opening: float
    palm_box: np.ndarray
    finger_box: np.ndarray
    tcp_offset: float = TCP_OFFSET

    @property
    def links(self) -> tuple[trimesh.Trimesh, trimesh.Trimesh, trimesh.Trimesh]:
        """Palm, left finger, right finger hulls (each in its own link frame)."""
        return self.palm, self.finger, self.finger

    def link_transforms(self, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """World transforms (g, 3, 4, 4) of palm, left and right finger meshes, for gripper
        poses (g, 4, 4) (§6 frame) and finger openings (g,) (m, distance between the pads;
        clipped to [0, max_opening])."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        half = 0.5 * np.clip(np.asarray(openings, dtype=np.float64).reshape(-1), 0.0, self.max_opening)
        hand = poses.copy()
        hand[:, :3, 3] -= self.tcp_offset * poses[:, :3, 2]  # hand frame = gripper frame − tcp z
        local = np.broadcast_to(np.eye(4), (len(poses), 3, 4, 4)).copy()
        local[:, 1] = self.left_origin
        local[:, 1, :3, 3] += half[:, None] * self.left_axis
        local[:, 2] = self.right_origin
        local[:, 2, :3, 3] += half[:, None] * self.right_axis
        local[:, 2] = local[:, 2] @ self.right_collision
        return hand[:, None] @ local

    def inner_boxes(self, openings: np.ndarray) -> np.ndarray:
        """The links' inscribed boxes in the gripper frame, for openings (g,): (g, 3, 2, 3)
        (palm, left, right; low and high corners). In that frame every link is axis-aligned
        (identity or a π turn about z), so the turned corners still bound a box."""
        local = self.link_transforms(np.eye(4)[None].repeat(len(openings), 0), openings)
        corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(8, 3)
        boxes = []
        for i, box in enumerate((self.palm_box, self.finger_box, self.finger_box)):
            points = box[corners, [0, 1, 2]]  # (8, 3)
            world = points @ local[:, i, :3, :3].transpose(0, 2, 1) + local[:, i, None, :3, 3]
            boxes.append(np.stack([world.min(axis=1), world.max(axis=1)], axis=1))
        return np.stack(boxes, axis=1)

    def link_vertices(self, poses: np.ndarray, openings: np.ndarray) -> list[np.ndarray]:
        """World hull vertices per link for g poses: [palm (g, Vp, 3), left, right (g, Vf, 3)]."""
        return self.link_vertices_at(self.link_transforms(poses, openings))

    def link_vertices_at(self, transforms: np.ndarray) -> list[np.ndarray]:
        """:meth:`link_vertices` from the link transforms (g, 3, 4, 4) already computed."""
        return [
            link.vertices @ transforms[:, i, :3, :3].transpose(0, 2, 1) + transforms[:, i, None, :3, 3]
            for i, link in enumerate(self.links)
        ]


@functools.cache
def load_panda_hand(tcp_offset: float = TCP_OFFSET) -> PandaHand:
    """Read the hand from pybullet's data (URDF joints and collision meshes), cached."""
    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "franka_panda"
    urdf = ET.parse(root / "panda.urdf").getroot()
    links = {link.get("name"): link for link in urdf.findall("link")}
    joints = {joint.get("name"): joint for joint in urdf.findall("joint")}

    def collision(link: str) -> tuple[Path, np.ndarray]:
        element = links[link].find("collision")
        filename = element.find("geometry/mesh").get("filename").replace("package://", "")
        return root / filename, _origin(element.find("origin"))

    def joint(name: str) -> tuple[np.ndarray, np.ndarray, float]:
        element = joints[name]
        axis = np.array([float(v) for v in element.find("axis").get("xyz").split()])
        return _origin(element.find("origin")), axis, float(element.find("limit").get("upper"))

    palm_path, _ = collision("panda_hand")
    finger_path, left_collision = collision("panda_leftfinger")
    _, right_collision = collision("panda_rightfinger")
    left_origin, left_axis, upper = joint("panda_finger_joint1")
    right_origin, right_axis, _ = joint("panda_finger_joint2")
    palm, finger = _convex(palm_path), _convex(finger_path)
    finger.apply_transform(left_collision)
    return PandaHand(
        palm, finger, left_origin, right_origin, left_axis, right_axis, right_collision,
        2.0 * upper, inscribed_box(palm), inscribed_box(finger), tcp_offset,
    )


def lowest_heights(
    hand: PandaHand,
    poses: np.ndarray,
    openings: np.ndarray,
    table_point: np.ndarray,
    table_normal: np.ndarray,
) -> np.ndarray:
    """(g,) the height (m) of the hand's lowest point above the table plane (``table_point``
    (3,), ``table_normal`` (3,) pointing up, away from the table), for poses (g, 4, 4) and
    openings (g,); negative below it. Exact for the convex links: a convex body's lowest
    point is a vertex, found by its support function min_v v · Rᵀ n."""
    normal = np.asarray(table_normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    point = np.asarray(table_point, dtype=np.float64)
    transforms = hand.link_transforms(poses, openings)
    lowest = np.full(len(transforms), np.inf)
    for i, link in enumerate(hand.links):
        down = transforms[:, i, :3, :3].transpose(0, 2, 1) @ normal  # n in link coordinates (g, 3)
        height = (transforms[:, i, :3, 3] - point) @ normal + (down @ link.vertices.T).min(axis=1)
        lowest = np.minimum(lowest, height)
    return lowest


def table_collisions(
    hand: PandaHand,
    poses: np.ndarray,
    openings: np.ndarray,
    table_point: np.ndarray,
    table_normal: np.ndarray,
    margin: float = TABLE_MARGIN,
) -> np.ndarray:
    """(g,) bool: the hand or a finger reaches below ``margin`` above the table plane, for
    poses (g, 4, 4) and openings (g,) (:func:`lowest_heights`)."""
    return lowest_heights(hand, poses, openings, table_point, table_normal) < margin


def certain_collisions(
    hand: PandaHand, poses: np.ndarray, openings: np.ndarray, surface_points: np.ndarray
) -> np.ndarray:
    """(g,) bool: some object surface point (n, 3) lies inside a box inscribed in the palm
    or an open finger, for poses (g, 4, 4) and openings (g,). Sound (every hit is a real
    collision) but not complete: a cheap pre-filter before :class:`ObjectCollider`."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    rot_t = poses[:, :3, :3].transpose(0, 2, 1)
    # Gripper-frame coordinates as (g, 3, n): one contiguous (g, n) array per axis.
    local = rot_t @ np.asarray(surface_points, dtype=np.float64).T - (rot_t @ poses[:, :3, 3, None])
    boxes = hand.inner_boxes(openings)  # (g, 3 links, 2, 3)
    centres = 0.5 * (boxes[:, :, 0] + boxes[:, :, 1])
    halves = 0.5 * (boxes[:, :, 1] - boxes[:, :, 0])
    hit = np.zeros(len(poses), dtype=bool)
    for link in range(boxes.shape[1]):
        inside = np.abs(local[:, 0] - centres[:, link, 0, None]) <= halves[:, link, 0, None]
        for axis in (1, 2):
            inside &= np.abs(local[:, axis] - centres[:, link, axis, None]) <= halves[:, link, axis, None]
        hit |= inside.any(axis=1)
    return hit


def _bvh(vertices: np.ndarray, faces: np.ndarray) -> fcl.BVHModel:
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.asarray(vertices, np.float64), np.asarray(faces, np.int32))
    model.endModel()
    return model


@functools.cache
def _link_models(hand: PandaHand) -> tuple[fcl.BVHModel, ...]:
    """fcl models of the palm and finger hulls, built once per hand."""
    return tuple(_bvh(m.vertices, m.faces) for m in hand.links)


@functools.cache
def link_planes(hand: PandaHand) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Face planes (unit outward normals (f, 3), offsets (f,); inside iff normals · x <=
    offsets) of the palm and finger hulls, each in its link's frame, once per hand."""
    return tuple(_planes(m) for m in hand.links)


class MeshCollider:
    """Collision test of the Panda hand against a solid given by its closed surface mesh
    ``vertices`` (v, 3), ``faces`` (f, 3): a vectorised AABB broad phase and fcl's surface
    test per nearby link (built once per object), plus the containment test the surface test
    misses (a link inside the solid, or the solid inside a link), which subclasses give in
    :meth:`_contained`."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, hand: PandaHand | None = None) -> None:
        self.hand = hand or load_panda_hand()
        vertices = np.asarray(vertices, dtype=np.float64)
        self._object = fcl.CollisionObject(_bvh(vertices, faces), fcl.Transform())
        self._links = [fcl.CollisionObject(model, fcl.Transform()) for model in _link_models(self.hand)]
        self._planes = link_planes(self.hand)
        self._bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)])  # (2, 3) AABB

    def _contained(self, transforms: np.ndarray, link_vertices: list[np.ndarray]) -> np.ndarray:
        """(g,) bool: one solid lies inside the other, for link transforms (g, 3, 4, 4) and
        the links' world vertices [(g, V, 3)] per link."""
        raise NotImplementedError

    def collisions(self, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(g,) bool: the palm or an open finger touches or penetrates the solid, for
        gripper poses (g, 4, 4) (§6 frame) and openings (g,) (m)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        transforms = self.hand.link_transforms(poses, openings)  # (g, 3, 4, 4)
        link_vertices = self.hand.link_vertices_at(transforms)  # [(g, V, 3)] per link
        hit = self._contained(transforms, link_vertices)
        # Broad phase, vectorised: a link whose world AABB misses the object's cannot touch it.
        near = np.stack(
            [(v.min(axis=1) <= self._bounds[1]).all(axis=1) & (v.max(axis=1) >= self._bounds[0]).all(axis=1)
             for v in link_vertices],
            axis=1,
        )  # (g, 3)
        request = fcl.CollisionRequest()
        # Narrow phase: one fcl call per nearby link and candidate (fingers first, they hit
        # most). Candidates are a few hundred by design (selection.py subsamples).
        for index in np.flatnonzero(~hit & near.any(axis=1)):
            for link in (1, 2, 0):
                if not near[index, link]:
                    continue
                obj = self._links[link]
                transform = transforms[index, link]
                obj.setTransform(fcl.Transform(transform[:3, :3], transform[:3, 3]))
                if fcl.collide(obj, self._object, request, fcl.CollisionResult()):
                    hit[index] = True
                    break
        return hit


class ObjectCollider(MeshCollider):
    """Collision test of the Panda hand against a union of DSQs (the estimated object).

    Builds once per object: one fcl BVH over all parts' meshes (a union's surface is inside
    the parts' surfaces, and touching any part's surface means entering the union) and one
    surface point per part for the containment test.
    """

    def __init__(
        self,
        dsqs: Sequence[DSQ],
        hand: PandaHand | None = None,
        resolution: int = 4,
        meshes: Sequence[trimesh.Trimesh] | None = None,
    ) -> None:
        if len(dsqs) == 0:
            raise ValueError("ObjectCollider needs at least one DSQ")
        self.dsqs = list(dsqs)
        # Vertices on the surface, so the mesh is inscribed: at resolution 4 (762 vertices
        # per part) it lies within 0.75 mm of the surface for parts up to 5 cm (1.6 mm for
        # a 10 cm sphere), well inside the fingers' clearance.
        meshes = list(meshes) if meshes is not None else [dsq_mesh(d, resolution) for d in self.dsqs]
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        vertices = np.concatenate([m.vertices for m in meshes])
        faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets)])
        super().__init__(vertices, faces, hand)
        self._part_points = np.stack([m.vertices[0] for m in meshes])  # (P, 3), on each part
        self._params = np.stack([d.params for d in self.dsqs])
        self._poses = np.stack([d.pose for d in self.dsqs])

    def _contained(self, transforms: np.ndarray, link_vertices: list[np.ndarray]) -> np.ndarray:
        """(g,) bool: a part lies inside a link, or a link inside a part, for link
        transforms (g, 3, 4, 4)."""
        g = len(transforms)
        hit = np.zeros(g, dtype=bool)
        for i, (normals, offsets) in enumerate(self._planes):
            rot, trans = transforms[:, i, :3, :3], transforms[:, i, :3, 3]
            local = np.einsum("gji,gpj->gpi", rot, self._part_points[None] - trans[:, None])  # (g, P, 3)
            hit |= (np.einsum("gpi,fi->gpf", local, normals) <= offsets).all(axis=2).any(axis=1)
        # One point per link (its first hull vertex) tested against every part.
        link_points = np.stack([v[:, 0] for v in link_vertices], axis=1).reshape(-1, 3)  # (3g, 3)
        log_f = log_implicit_posed(
            np.broadcast_to(link_points, (len(self.dsqs), *link_points.shape)), self._params, self._poses
        )  # (P, 3g)
        hit |= (log_f <= 0.0).any(axis=0).reshape(g, 3).any(axis=1)
        return hit


def grasp_openings(widths: np.ndarray, hand: PandaHand, clearance: float = CLEARANCE) -> np.ndarray:
    """Finger openings (g,) for contact widths (g,): width + clearance, at most the stroke."""
    return np.minimum(np.asarray(widths, dtype=np.float64) + clearance, hand.max_opening)
