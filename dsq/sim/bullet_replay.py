"""Replaying a trial's executed grasp in a second physics engine: Bullet, through pybullet.

The MuJoCo trial's outcome rests on one engine's contact model. This module replays the
part of a trial that contact decides — close the hand on the object, lift, carry — in
Bullet with the same object, mass, friction and grip force, so that the two engines'
verdicts can be compared (docs/engine_agreement.md).

**What is replayed.** The object (its convex pieces, :class:`dsq.sim.collision.ObjectGeometry`)
starts at rest at a given pose on a static table; the hand starts *at the grasp* with the
fingers open to ``min(opening + 0.01, 0.08)`` m, as the trial opens them before its
approach. The approach is not replayed (nor the arm: the hand is a free-floating body moved
along the hand path), and nor is the release. Sequence: settle :data:`SETTLE_TIME` s with
the hand open, close with the grip force until the fingers stall (the trial's stall test,
:func:`dsq.sim.motion.close_gripper`), then the lift, a :data:`HOLD_TIME` s hold and the
trial's lift check, the rest of the path (rise, carry to over the bin), a hold and the
trial's carry check. "Held" is the trial's test: both fingers touch the object, or it
moved less than :data:`dsq.sim.motion.HELD_DRIFT` in the hand since the close; and the object stands at
least half the lift above where it was at the close.

**The bodies.**

- *Object*: one multibody with one link per convex piece, rigidly joined (``JOINT_FIXED``):
  native boxes and cylinders (Bullet's, like MuJoCo's, along z), spheres for round
  ellipsoids, the convex hull of the piece's vertices for meshes and for other ellipsoids
  (an icosphere of :data:`ELLIPSOID_SUBDIVISIONS` subdivisions scaled to the semi-axes;
  Bullet's spheres cannot be scaled). Each piece gets the mass density × its volume, with
  the density that makes the pieces' total the object's mass, and its own centre of mass
  and inertia tensor at that density — what MuJoCo does with ``density`` per geom
  (:mod:`dsq.sim.scene`), so both engines see the same centre of mass and inertia
  (:func:`mass_properties`). Bullet collides with a hull grown by its collision margin
  (1 mm, :data:`HULL_MARGIN`), so every hull, the fingers' and the hand's included, is
  first inset by that margin (:func:`inset_hull`): its faces then stand where MuJoCo's are.
- *Table*: a static plane at ``table_top`` (the carry never reaches the table's edges; the
  bin is not modelled, since the release is not replayed).
- *Hand*: the Franka Hand of pybullet's ``franka_panda/panda.urdf`` — the model MuJoCo's
  Panda is built from (:mod:`dsq.sim.panda`) — as a base (the hand, the convex hull of its
  collision mesh, 0.81 kg) with two prismatic fingers (the convex hull of ``finger.obj``,
  0.1 kg each, joint origin, axes and 0–0.04 m travel from the URDF). Its pads are the
  faces at y = 0 of the finger meshes, 17.5 mm × 17.4 mm, centred :data:`dsq.sim.panda.
  GRIP_OFFSET` along the hand's z. The fingers are geared to move symmetrically (a
  ``JOINT_GEAR`` constraint, ratio −1), like MuJoCo's equality from the URDF's
  ``<mimic>``, and each is driven by a force-limited position motor at
  ``physics.grip_force``, the force the MuJoCo model's width servo is set to apply to each
  finger once the squeeze exceeds 5 mm (docs/engine_agreement.md notes what MuJoCo's
  finger joints let through). The free fingers close at :data:`CLOSING_SPEED` each, half
  the rate at which the trials' width target closes. Gravity on the hand is cancelled by an
  external force every step, as MuJoCo's ``gravcomp`` does.

**Driving the hand.** A fixed constraint between the hand and the world, moved every step
to the next pose of the path (``changeConstraint``) with a large force limit
(:data:`HAND_FORCE`). Resetting the base pose every step instead would teleport the hand:
within each step the solver would see a hand at rest, and the object would follow it only
through the penetration each jump creates; through a constraint the hand moves with a
velocity that the contacts and their friction see, as a stiff servo-driven arm does.

**Friction.** Bullet combines the coefficients of the two bodies of a contact as
(``btManifoldResult::calculateCombinedFriction`` and its neighbours, bullet3
``src/BulletCollision/CollisionDispatch/btManifoldResult.cpp``)::

    sliding  = f_A · f_B
    spinning = s_A · f_B + s_B · f_A
    rolling  = r_A · f_B + r_B · f_A

(the product is also measured in tests/test_sim_bullet_replay.py: a block pushed along a
table slides against f_A · f_B · m g, not the smaller, the larger or the mean of the two).
Bullet's spinning and rolling coefficients are, like MuJoCo's torsional and rolling ones,
lengths: the largest torque per newton of normal force. So the object gets sliding 1, spinning 0, rolling 0, and every other body carries
the value MuJoCo gives its contacts with the object (MuJoCo mixes two geoms by the
element-wise maximum unless one has the higher priority, as the fingers do):

- finger–object: ``physics.finger`` — sliding μ_f, spinning (2/3)·μ_f·r, rolling 0 (MuJoCo's
  finger contacts have condim 4);
- table–object: ``physics.object`` — sliding μ_o, spinning (2/3)·μ_o·r, rolling
  ``physics.rolling``;
- palm–object: the element-wise maximum of ``physics.object`` and MuJoCo's default geom
  friction (1, 0.005, 0.0001), which the palm keeps from the URDF importer;
- finger–table: sliding μ_f · μ_o (MuJoCo: the finger's μ_f, by priority; the hand is
  driven along its path, so this hardly matters).

Friction cones are Bullet's implicit cones (``enableConeFriction``), the counterpart of
MuJoCo's elliptic cones (the test pushes the block diagonally, where a pyramid would give
√2 μ); Bullet applies spinning and rolling friction at up to four points of each contact
manifold.

**Determinism.** Each replay connects its own ``p.DIRECT`` client and disconnects it in a
``finally``; a fixed step and solver iterations (:class:`ReplayNumerics`; by default
:data:`TIMESTEP` and :data:`SOLVER_ITERATIONS`), no randomness: the same inputs give the same
:class:`ReplayOutcome`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterator, Sequence

import numpy as np
import pybullet as p
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

from dsq.sim import motion, panda
from dsq.sim.collision import CollisionPiece, ObjectGeometry
from dsq.sim.physics import TrialPhysics

__all__ = [
    "BulletObject",
    "CLOSING_SPEED",
    "HOLD_TIME",
    "HULL_MARGIN",
    "ReplayNumerics",
    "ReplayOutcome",
    "SETTLE_TIME",
    "SOLVER_ITERATIONS",
    "TIMESTEP",
    "bullet_client",
    "contact_coefficients",
    "create_object",
    "create_table",
    "inset_hull",
    "mass_properties",
    "replay_grasp",
    "trial_hand_path",
]

#: Physics step (s) of the replay. Not MuJoCo's 2 ms: at 2 ms and 100 solver iterations,
#: 21 of the stage's 90 household replays of DSQNet + visibility end otherwise than at
#: 0.25 ms (light blocks squeezed by 70 N); at 1 ms and 300 iterations, 3
#: (``python -m benchmarks.replay_numerics``; docs/engine_agreement.md, "Numerics").
TIMESTEP = 1.0 / 1000.0
#: Constraint-solver iterations per step (pybullet's default is 50): a squeezed object has
#: contacts on both fingers and the table coupled through it, which converge slowly.
SOLVER_ITERATIONS = 300
GRAVITY = 9.81
#: The collision margin (m) pybullet gives a convex hull: its surface lies this far outside
#: the hull's vertices (measured; ``changeDynamics(collisionMargin=…)`` changes it for a
#: base only, not for links). Hulls are inset by it (:func:`inset_hull`), so the surface Bullet
#: collides with is the hull's own, its edges rounded by 1 mm.
HULL_MARGIN = 1e-3
#: Grid (m) on which the corners of an inset hull are merged.
INSET_GRID = 1e-4
#: Subdivisions of the icosphere that stands for a non-spherical ellipsoid: 642 vertices,
#: its faces at most 0.5 % of the semi-axes inside the surface (2 subdivisions: 1.8 %).
ELLIPSOID_SUBDIVISIONS = 3
#: Time (s) the object rests with the hand open around it before the close.
SETTLE_TIME = 0.2
#: Hold (s) after the lift and after the carry before each check, as the trial holds.
HOLD_TIME = 0.2
#: Free closing speed (m/s) of each finger: half the width speed of the trials' closing
#: (:data:`dsq.sim.motion.CLOSING_SPEED`, 0.05 m/s of pad separation).
CLOSING_SPEED = 0.5 * motion.CLOSING_SPEED
#: The trial's stall test of the close (:func:`dsq.sim.motion.close_gripper`): width speed
#: (m/s) below which the fingers count as stalled, for how long (s), after at least (s), at most (s).
STALL_SPEED, STALL_TIME, CLOSE_MIN_TIME, CLOSE_MAX_TIME = 2e-3, 0.05, 0.1, 1.5
#: Force limit (N) of the constraint that moves the hand: far above the object's weight and
#: the grip, so the hand follows its path as a stiff arm would.
HAND_FORCE = 5000.0
#: Force limit (N) of the gear that keeps the fingers symmetric, as MuJoCo's joint equality
#: does: far above what pushing an object across the table takes.
GEAR_FORCE = 1000.0
#: A Bullet contact point counts as touching within this distance (m): Bullet keeps manifold
#: points up to its 2 cm breaking threshold, while a squeezed pad sits about 0.01 mm deep.
CONTACT_DISTANCE = 5e-4
#: MuJoCo's default geom friction (sliding, torsional m, rolling m), which the palm keeps.
MUJOCO_DEFAULT_FRICTION = (1.0, 0.005, 0.0001)


@dataclass(frozen=True)
class ReplayNumerics:
    """The replay's numerical settings: the physics step ``timestep`` (s) and the constraint
    solver's ``iterations`` per step. Not physics: the defaults are the setting, among those
    measured, whose verdicts on the stage's household replays come closest to those at a
    0.25 ms step (docs/engine_agreement.md, "Numerics")."""

    timestep: float = TIMESTEP
    iterations: int = SOLVER_ITERATIONS

    def __post_init__(self) -> None:
        if not (0.0 < self.timestep <= 0.01) or not (1 <= self.iterations <= 10_000):
            raise ValueError(f"replay numerics: timestep {self.timestep} s must lie in (0, 0.01] and "
                             f"iterations {self.iterations} in 1..10000")

    def steps(self, seconds: float) -> int:
        """The number of steps (≥ 1) that make up ``seconds``."""
        return max(1, int(round(seconds / self.timestep)))


@dataclass(frozen=True)
class ReplayOutcome:
    """What the Bullet replay of one grasp found.

    ``held_after_lift`` / ``held_after_carry``: the trial's checks after the lift and after
    the carry (each after a :data:`HOLD_TIME` hold; the carry is not run when the lift
    failed). ``lift_m``: how far (m) the object rose from the close to the lift check;
    ``drift_m``: how far (m) it had moved in the hand frame at the last check;
    ``closed_width`` (m): the finger-pad distance when the close stalled.
    """

    held_after_lift: bool
    held_after_carry: bool
    lift_m: float
    drift_m: float
    closed_width: float

    @property
    def held(self) -> bool:
        """Held through the lift and the carry: the counterpart of a MuJoCo trial that reached
        the release (``success`` or ``missed_bin``)."""
        return self.held_after_lift and self.held_after_carry

    @property
    def failure_stage(self) -> str | None:
        """The trial's failure stage for this outcome: ``"slipped_on_lift"``,
        ``"dropped_in_transit"`` or None (held)."""
        if not self.held_after_lift:
            return "slipped_on_lift"
        return None if self.held_after_carry else "dropped_in_transit"


# --------------------------------------------------------------------------- the client


@contextmanager
def bullet_client(numerics: ReplayNumerics = ReplayNumerics()) -> Iterator[int]:
    """A fresh pybullet ``DIRECT`` client (its id) with gravity, the step and solver
    iterations of ``numerics`` and implicit friction cones; disconnected on exit."""
    client = p.connect(p.DIRECT)
    if client < 0:
        raise RuntimeError("pybullet could not start a DIRECT physics server")
    try:
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=client)
        p.setPhysicsEngineParameter(
            fixedTimeStep=numerics.timestep, numSolverIterations=numerics.iterations, numSubSteps=0,
            enableConeFriction=1, deterministicOverlappingPairs=1, physicsClientId=client)
        yield client
    finally:
        p.disconnect(physicsClientId=client)


def contact_coefficients(physics: TrialPhysics) -> dict[str, tuple[float, float, float]]:
    """Bullet (lateral, spinning, rolling) friction of each body — ``"object"``, ``"finger"``,
    ``"palm"``, ``"table"`` — such that Bullet's combination (module docstring) gives every
    contact with the object MuJoCo's coefficients of that pair."""
    finger, obj = physics.finger, physics.object
    palm = tuple(max(a, b) for a, b in zip(MUJOCO_DEFAULT_FRICTION, obj))
    return {
        "object": (1.0, 0.0, 0.0),
        # MuJoCo's finger contacts have condim 4: torsional friction, no rolling.
        "finger": (finger[0], finger[1], 0.0),
        "palm": (palm[0], palm[1], palm[2]),
        "table": (obj[0], obj[1], obj[2]),
    }


def _set_friction(client: int, body: int, link: int, coefficients: tuple[float, float, float]) -> None:
    lateral, spinning, rolling = coefficients
    p.changeDynamics(body, link, lateralFriction=lateral, spinningFriction=spinning, rollingFriction=rolling,
                     restitution=0.0, physicsClientId=client)


def create_table(client: int, table_top: float, physics: TrialPhysics) -> int:
    """A static plane (body id) with its normal along +z at height ``table_top`` (m)."""
    shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    table = p.createMultiBody(0.0, shape, basePosition=[0.0, 0.0, table_top], physicsClientId=client)
    _set_friction(client, table, -1, contact_coefficients(physics)["table"])
    return table


# --------------------------------------------------------------------------- the object


def _piece_inertia(piece: CollisionPiece, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) and inertia tensor (3, 3) about it, object frame, of ``piece``
    at uniform density with total ``mass`` (kg)."""
    if piece.kind == "mesh":
        hull = trimesh.convex.convex_hull(np.asarray(piece.vertices, dtype=np.float64))
        # trimesh's tensor is at density 1 (mass = volume); the hull is what MuJoCo integrates.
        return np.asarray(hull.center_mass), np.asarray(hull.moment_inertia) * (mass / hull.volume)
    a, b, c = (float(v) for v in piece.size)
    if piece.kind == "box":
        diagonal = mass / 3.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    elif piece.kind == "cylinder":  # radius a, half height b, axis z
        side = mass * (3.0 * a * a + 4.0 * b * b) / 12.0
        diagonal = np.array([side, side, mass * a * a / 2.0])
    elif piece.kind == "ellipsoid":
        diagonal = mass / 5.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    else:
        raise ValueError(f"unknown piece kind {piece.kind!r}")
    rotation = np.asarray(piece.pose, dtype=np.float64)[:3, :3]
    return np.asarray(piece.pose, dtype=np.float64)[:3, 3].copy(), rotation @ np.diag(diagonal) @ rotation.T


def _piece_masses(geometry: ObjectGeometry, mass: float) -> np.ndarray:
    """(n,) each piece's mass: one density for all, such that the pieces total ``mass``
    (as :mod:`dsq.sim.scene` gives MuJoCo's geoms)."""
    volumes = np.array([piece.volume for piece in geometry.pieces], dtype=np.float64)
    return mass * volumes / volumes.sum()


def mass_properties(geometry: ObjectGeometry, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) and inertia tensor (3, 3) about it (kg·m², object frame) of the
    object's pieces at the one density that gives them ``mass`` (kg) in total — overlaps
    counted twice, as MuJoCo sums its geoms."""
    masses = _piece_masses(geometry, mass)
    parts = [_piece_inertia(piece, m) for piece, m in zip(geometry.pieces, masses)]
    com = sum(m * c for m, (c, _) in zip(masses, parts)) / masses.sum()
    tensor = np.zeros((3, 3))
    for m, (c, inertia) in zip(masses, parts):
        d = c - com
        tensor += inertia + m * (d @ d * np.eye(3) - np.outer(d, d))  # parallel axes
    return com, tensor


def _principal(tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) and a proper rotation (3, 3) whose columns are the axes."""
    moments, axes = np.linalg.eigh(0.5 * (tensor + tensor.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return np.maximum(moments, 0.0), axes


def _xyzw(rotation: np.ndarray) -> list[float]:
    return [float(v) for v in Rotation.from_matrix(rotation).as_quat()]


def _pose_matrix(position: Sequence[float], quaternion: Sequence[float]) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(np.asarray(quaternion, dtype=np.float64)).as_matrix()
    pose[:3, 3] = position
    return pose


@lru_cache(maxsize=1)
def _unit_icosphere() -> np.ndarray:
    return np.asarray(trimesh.creation.icosphere(subdivisions=ELLIPSOID_SUBDIVISIONS).vertices)


def _piece_shape(client: int, piece: CollisionPiece) -> int:
    """A Bullet collision shape of ``piece`` in the object's frame (the link frame)."""
    pose = np.asarray(piece.pose, dtype=np.float64)
    frame = dict(collisionFramePosition=pose[:3, 3].tolist(), collisionFrameOrientation=_xyzw(pose[:3, :3]))
    size = np.asarray(piece.size, dtype=np.float64)
    if piece.kind == "box":
        return p.createCollisionShape(p.GEOM_BOX, halfExtents=size.tolist(), physicsClientId=client, **frame)
    if piece.kind == "cylinder":
        return p.createCollisionShape(p.GEOM_CYLINDER, radius=float(size[0]), height=2.0 * float(size[1]),
                                      physicsClientId=client, **frame)
    if piece.kind == "ellipsoid" and np.ptp(size) <= 1e-9 * size.max():
        return p.createCollisionShape(p.GEOM_SPHERE, radius=float(size[0]), physicsClientId=client, **frame)
    if piece.kind == "ellipsoid":
        points = _unit_icosphere() * size @ pose[:3, :3].T + pose[:3, 3]
    else:
        points = np.asarray(piece.vertices, dtype=np.float64)
    return _hull_shape(client, points)


def inset_hull(points: np.ndarray, margin: float = HULL_MARGIN) -> np.ndarray:
    """Vertices (m, 3) of the convex hull of ``points`` (n, 3) with every face moved inwards
    by ``margin`` (m): grown again by a sphere of that radius, as Bullet grows a hull by its
    collision margin, it has the original faces (and edges rounded by ``margin``). A hull
    thinner than 2 ``margin`` somewhere is returned as it is."""
    points = np.asarray(points, dtype=np.float64)
    hull = ConvexHull(points)
    planes = hull.equations.copy()  # n · x + d <= 0 inside, |n| = 1
    planes[:, 3] += margin
    centre = points[hull.vertices].mean(axis=0)
    if np.any(planes[:, :3] @ centre + planes[:, 3] >= -1e-9):
        return points[hull.vertices]
    corners = HalfspaceIntersection(planes, centre).intersections
    # Offsetting nearly coplanar faces splits each shared corner into a cluster of close
    # ones (the hand's 102 vertices become ~400): keep one per 0.1 mm cell, then the hull's.
    corners = np.unique(np.round(corners / INSET_GRID) * INSET_GRID, axis=0)
    return corners[ConvexHull(corners).vertices]


def _hull_shape(client: int, points: np.ndarray) -> int:
    return p.createCollisionShape(p.GEOM_MESH, vertices=inset_hull(points).tolist(), physicsClientId=client)


@dataclass(frozen=True)
class BulletObject:
    """An object built by :func:`create_object`: its pybullet ``body`` (one link per
    piece: the base and ``links`` fixed links) in ``client``."""

    client: int
    body: int
    links: int

    def pose(self) -> np.ndarray:
        """(4, 4) the object frame's world pose now (the base's link frame, which pybullet
        reports through the base's centre of mass)."""
        position, orientation = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        info = p.getDynamicsInfo(self.body, -1, physicsClientId=self.client)
        return _pose_matrix(position, orientation) @ np.linalg.inv(_pose_matrix(info[3], info[4]))

    def mass(self) -> float:
        """Total mass (kg) of the body's links, as pybullet holds it."""
        return float(sum(p.getDynamicsInfo(self.body, link, physicsClientId=self.client)[0]
                         for link in range(-1, self.links)))


def create_object(client: int, geometry: ObjectGeometry, mass: float, object_pose: np.ndarray,
                  physics: TrialPhysics) -> BulletObject:
    """The object as a pybullet multibody at rest at ``object_pose`` (4, 4), world frame.

    ``geometry``: its convex pieces (object frame); ``mass`` (kg), shared by the pieces at one
    density, each link with its piece's centre of mass and principal inertia
    (:func:`mass_properties` sums them); friction from :func:`contact_coefficients`.
    """
    if mass <= 0.0:
        raise ValueError(f"the object's mass must be positive, not {mass}")
    if not geometry.pieces:
        raise ValueError("the object has no collision pieces")
    masses = _piece_masses(geometry, mass)
    shapes, inertial = [], []
    for piece, m in zip(geometry.pieces, masses):
        shapes.append(_piece_shape(client, piece))
        com, tensor = _piece_inertia(piece, float(m))
        moments, axes = _principal(tensor)
        inertial.append((com, axes, moments))
    pose = np.asarray(object_pose, dtype=np.float64)
    n_links = len(shapes) - 1
    # Every link's frame is the object frame (fixed joints at the identity); each link's
    # inertial frame sits at its piece's centre of mass along its principal axes.
    body = p.createMultiBody(
        baseMass=float(masses[0]), baseCollisionShapeIndex=shapes[0],
        basePosition=pose[:3, 3].tolist(), baseOrientation=_xyzw(pose[:3, :3]),
        baseInertialFramePosition=inertial[0][0].tolist(), baseInertialFrameOrientation=_xyzw(inertial[0][1]),
        linkMasses=[float(m) for m in masses[1:]], linkCollisionShapeIndices=shapes[1:],
        linkVisualShapeIndices=[-1] * n_links, linkPositions=[[0.0, 0.0, 0.0]] * n_links,
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * n_links,
        linkInertialFramePositions=[c.tolist() for c, _, _ in inertial[1:]],
        linkInertialFrameOrientations=[_xyzw(axes) for _, axes, _ in inertial[1:]],
        linkParentIndices=[0] * n_links, linkJointTypes=[p.JOINT_FIXED] * n_links,
        linkJointAxis=[[0.0, 0.0, 1.0]] * n_links, physicsClientId=client)
    friction = contact_coefficients(physics)["object"]
    for link, (piece, (_, _, moments)) in enumerate(zip(geometry.pieces, inertial), start=-1):
        # pybullet takes the inertia from the shape's bounding box; set the piece's own (alone:
        # given with a link's damping, pybullet writes a link's inertia to the base).
        p.changeDynamics(body, link, localInertiaDiagonal=moments.tolist(), physicsClientId=client)
        _set_friction(client, body, link, friction)
    # No air drag (MuJoCo has none; damping is the whole multibody's in Featherstone), and no
    # sleeping: Bullet may freeze an object that rests a moment before the hand closes.
    p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0,
                     activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client)
    return BulletObject(client, body, n_links)


# --------------------------------------------------------------------------- the hand


@dataclass(frozen=True)
class _HandModel:
    """The Franka Hand from the URDF: hull vertices (n, 3) of the hand and of the left and
    right fingers (in their link frames), masses (kg), the finger joints' origin (3,) in
    the hand frame, their axes (2, 3) and travel (m)."""

    hand: np.ndarray
    fingers: tuple[np.ndarray, np.ndarray]
    hand_mass: float
    finger_mass: float
    joint_origin: np.ndarray
    axes: np.ndarray
    travel: float


def _urdf_mesh(link: ET.Element) -> tuple[np.ndarray, float]:
    """Hull vertices (n, 3) of a URDF link's collision mesh (in its link frame, the
    collision origin's yaw applied) and the link's mass."""
    collision = link.find("collision")
    assert collision is not None
    mesh = collision.find("geometry/mesh")
    assert mesh is not None
    name = mesh.get("filename", "")
    path = panda.PANDA_DIR / name.removeprefix("package://")
    vertices = np.asarray(trimesh.convex.convex_hull(trimesh.load(path, force="mesh").vertices).vertices)
    origin = collision.find("origin")
    if origin is not None:
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        vertices = vertices @ Rotation.from_euler("xyz", rpy).as_matrix().T + xyz
    mass = link.find("inertial/mass")
    return vertices, float(mass.get("value", "0")) if mass is not None else 0.0


@lru_cache(maxsize=1)
def _hand_model() -> _HandModel:
    root = ET.parse(panda.PANDA_URDF).getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    joints = {joint.get("name"): joint for joint in root.iter("joint")}
    hand, hand_mass = _urdf_mesh(links[panda.HAND_BODY])
    left, finger_mass = _urdf_mesh(links[panda.FINGER_BODIES[0]])
    right, _ = _urdf_mesh(links[panda.FINGER_BODIES[1]])

    def vector(joint: str, tag: str, key: str) -> np.ndarray:
        element = joints[joint].find(tag)
        assert element is not None
        return np.array([float(v) for v in element.get(key, "0 0 0").split()])

    first, second = panda.FINGER_JOINTS
    limit = panda.urdf_joint_limits()[first]
    return _HandModel(hand, (left, right), hand_mass, finger_mass, vector(first, "origin", "xyz"),
                      np.stack([vector(first, "axis", "xyz"), vector(second, "axis", "xyz")]), limit.upper)


class _Hand:
    """The free-floating Franka Hand in ``client``: base = hand frame (``panda_hand``),
    links 0 and 1 = the left and right fingers, each joint position = half the width."""

    def __init__(self, client: int, hand_pose: np.ndarray, width: float, physics: TrialPhysics) -> None:
        model = _hand_model()
        self.client, self.grip_force = client, physics.grip_force
        shapes = [_hull_shape(client, v) for v in (model.hand, *model.fingers)]
        # Inertial frames at the link frames: pybullet's constraint pivots are given in the
        # base's inertial frame, so the driven frame is then the hand frame itself.
        self.body = p.createMultiBody(
            baseMass=model.hand_mass, baseCollisionShapeIndex=shapes[0],
            basePosition=hand_pose[:3, 3].tolist(), baseOrientation=_xyzw(hand_pose[:3, :3]),
            linkMasses=[model.finger_mass] * 2, linkCollisionShapeIndices=shapes[1:],
            linkVisualShapeIndices=[-1, -1], linkPositions=[model.joint_origin.tolist()] * 2,
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * 2, linkInertialFramePositions=[[0.0, 0.0, 0.0]] * 2,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_PRISMATIC] * 2, linkJointAxis=model.axes.tolist(), physicsClientId=client)
        self.masses = [model.hand_mass, model.finger_mass, model.finger_mass]
        coefficients = contact_coefficients(physics)
        _set_friction(client, self.body, -1, coefficients["palm"])
        for link in (0, 1):
            _set_friction(client, self.body, link, coefficients["finger"])
            p.changeDynamics(self.body, link, jointLowerLimit=0.0, jointUpperLimit=model.travel,
                             physicsClientId=client)
        p.changeDynamics(self.body, -1, linearDamping=0.0, angularDamping=0.0,
                         activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client)
        half = float(np.clip(width, 0.0, panda.MAX_WIDTH)) / 2.0
        for link in (0, 1):
            p.resetJointState(self.body, link, half, 0.0, physicsClientId=client)
        gear = p.createConstraint(self.body, 0, self.body, 1, p.JOINT_GEAR, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0],
                                  [0.0, 0.0, 0.0], physicsClientId=client)
        # Both joint coordinates grow as the fingers open (axes ±y): q0 − q1 = 0.
        p.changeConstraint(gear, gearRatio=-1.0, maxForce=GEAR_FORCE, erp=0.2, physicsClientId=client)
        self.mount = p.createConstraint(self.body, -1, -1, -1, p.JOINT_FIXED, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                        hand_pose[:3, 3].tolist(), [0.0, 0.0, 0.0, 1.0],
                                        _xyzw(hand_pose[:3, :3]), physicsClientId=client)
        self.move_to(hand_pose[:3, 3], np.asarray(_xyzw(hand_pose[:3, :3])))
        self.command(2.0 * half, physics.grip_force)

    def move_to(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Set the hand frame's target position (3,) and quaternion (4,) (x, y, z, w) for the
        coming step."""
        p.changeConstraint(self.mount, jointChildPivot=position.tolist(),
                           jointChildFrameOrientation=quaternion.tolist(), maxForce=HAND_FORCE,
                           physicsClientId=self.client)

    def command(self, width: float, force: float) -> None:
        """Drive each finger towards ``width`` / 2 with at most ``force`` (N)."""
        target = float(np.clip(width, 0.0, panda.MAX_WIDTH)) / 2.0
        for link in (0, 1):
            p.setJointMotorControl2(self.body, link, p.POSITION_CONTROL, targetPosition=target, force=force,
                                    maxVelocity=CLOSING_SPEED, physicsClientId=self.client)

    def step(self) -> None:
        """One physics step, gravity on the hand cancelled (MuJoCo's ``gravcomp``)."""
        for link, mass in zip((-1, 0, 1), self.masses):
            if link < 0:
                where = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)[0]
            else:
                where = p.getLinkState(self.body, link, physicsClientId=self.client)[0]
            p.applyExternalForce(self.body, link, [0.0, 0.0, mass * GRAVITY], where, p.WORLD_FRAME,
                                 physicsClientId=self.client)
        p.stepSimulation(physicsClientId=self.client)

    def width(self) -> tuple[float, float]:
        """The finger-pad distance (m) and its rate (m/s)."""
        states = p.getJointStates(self.body, [0, 1], physicsClientId=self.client)
        return float(states[0][0] + states[1][0]), float(states[0][1] + states[1][1])

    def grip_pose(self) -> np.ndarray:
        """(4, 4) the §6 gripper frame's world pose now (the hand frame moved
        :data:`dsq.sim.panda.GRIP_OFFSET` along its z)."""
        position, orientation = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return _pose_matrix(position, orientation) @ _along_z(panda.GRIP_OFFSET)

    def touches(self, body: int) -> bool:
        """Both fingers touch ``body`` (a contact point within :data:`CONTACT_DISTANCE`)."""
        return all(
            any(point[8] <= CONTACT_DISTANCE for point in
                p.getContactPoints(self.body, body, link, physicsClientId=self.client))
            for link in (0, 1))


def _along_z(distance: float) -> np.ndarray:
    shift = np.eye(4)
    shift[2, 3] = distance
    return shift


# --------------------------------------------------------------------------- the path


def _min_jerk(tau: np.ndarray | float) -> np.ndarray:
    """The minimum-jerk scaling σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵ of ``tau`` (any shape), clipped to
    [0, 1]: at rest at both ends."""
    x = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _segment(start: np.ndarray, end: np.ndarray, duration: float,
             numerics: ReplayNumerics = ReplayNumerics()) -> tuple[np.ndarray, np.ndarray]:
    """The hand-frame poses after each step (of ``numerics``) of the minimum-jerk move of the
    grip frame from ``start`` to ``end`` (both (4, 4)) in ``duration`` s: positions (n, 3)
    along the line and quaternions (n, 4) (x, y, z, w) along the slerp, the grip offset taken off."""
    steps = numerics.steps(duration)
    sigma = _min_jerk(np.arange(1, steps + 1) / steps)
    turn = Rotation.from_matrix(start[:3, :3].T @ end[:3, :3]).as_rotvec()
    rotations = Rotation.from_matrix(start[:3, :3]) * Rotation.from_rotvec(sigma[:, None] * turn[None, :])
    grip = start[:3, 3] + sigma[:, None] * (end[:3, 3] - start[:3, 3])
    hand = grip - panda.GRIP_OFFSET * rotations.as_matrix()[:, :, 2]  # the hand sits back along z
    return hand, rotations.as_quat()


def trial_hand_path(grasp_pose: np.ndarray, lift: float, carry_z: float, bin_xy: Sequence[float],
                    lift_time: float = 1.0, carry_time: float = 2.0) -> tuple[list[np.ndarray], list[float]]:
    """The trial's grip poses after the grasp and their durations, for :func:`replay_grasp`.

    ``grasp_pose`` (4, 4): the executed grasp (§6 frame, world); ``lift`` (m) straight up in
    ``lift_time`` s; then up to the grip height ``carry_z`` (m; skipped when the lift is
    already there) and across at that height to over ``bin_xy`` (2,) in ``carry_time`` s,
    shared between the two moves in proportion to their lengths. Returns the poses (each
    (4, 4)) and durations (s), the first pose the lift.
    """
    grasp = np.asarray(grasp_pose, dtype=np.float64)
    lifted = grasp.copy()
    lifted[2, 3] += lift
    risen = lifted.copy()
    risen[2, 3] = max(carry_z, lifted[2, 3])
    over_bin = risen.copy()
    over_bin[:2, 3] = np.asarray(bin_xy, dtype=np.float64)
    lengths = [risen[2, 3] - lifted[2, 3], float(np.linalg.norm(over_bin[:2, 3] - risen[:2, 3]))]
    moves = [(pose, length) for pose, length in zip((risen, over_bin), lengths) if length > 1e-9]
    total = sum(length for _, length in moves)
    poses = [lifted] + [pose for pose, _ in moves]
    durations = [lift_time] + [carry_time * length / total for _, length in moves]
    return poses, durations


# --------------------------------------------------------------------------- the replay


def replay_grasp(
    geometry: ObjectGeometry,
    mass: float,
    object_pose: np.ndarray,
    grasp_pose: np.ndarray,
    opening: float,
    physics: TrialPhysics,
    table_top: float,
    hand_path: Sequence[np.ndarray],
    durations: Sequence[float],
    lift_segments: int = 1,
    numerics: ReplayNumerics = ReplayNumerics(),
) -> ReplayOutcome:
    """Replay one executed grasp in Bullet (module docstring) and return what it found.

    ``geometry``: the object's convex pieces (object frame); ``mass`` (kg); ``object_pose``
    (4, 4): where it rests (world; e.g. the trial's settled pose); ``grasp_pose`` (4, 4): the
    §6 gripper frame at the grasp (world); ``opening`` (m): the grasp's opening (the fingers
    start at min(opening + 0.01, 0.08)); ``physics``: grip force and friction;
    ``table_top`` (m); ``hand_path`` (k, 4, 4): the grip poses after the grasp, each reached
    from the one before in its ``durations`` (k,) s with a minimum-jerk time law. The first
    ``lift_segments`` poses are the lift: after them (and a :data:`HOLD_TIME` hold) comes the
    lift check, after the last (and a hold) the carry check. The lift height is the rise of
    the last lift pose over the grasp pose. ``numerics``: the step and solver iterations.
    """
    grasp = np.asarray(grasp_pose, dtype=np.float64).reshape(4, 4)
    path = [np.asarray(pose, dtype=np.float64).reshape(4, 4) for pose in hand_path]
    times = [float(t) for t in durations]
    if not path or len(path) != len(times):
        raise ValueError(f"hand_path ({len(path)} poses) and durations ({len(times)}) must be non-empty and match")
    if not 1 <= lift_segments <= len(path):
        raise ValueError(f"lift_segments {lift_segments} outside 1..{len(path)}")
    lift = float(path[lift_segments - 1][2, 3] - grasp[2, 3])
    to_hand = _along_z(-panda.GRIP_OFFSET)  # grip frame → hand frame

    with bullet_client(numerics) as client:
        create_table(client, table_top, physics)
        obj = create_object(client, geometry, mass, object_pose, physics)
        hand = _Hand(client, grasp @ to_hand, min(opening + 0.01, panda.MAX_WIDTH), physics)

        def run(seconds: float) -> None:
            for _ in range(numerics.steps(seconds)):
                hand.step()

        run(SETTLE_TIME)
        closed = _close(hand, numerics)
        z0 = float(obj.pose()[2, 3])
        in_hand = np.linalg.inv(hand.grip_pose()) @ obj.pose()

        def check() -> tuple[bool, float, float]:
            now = np.linalg.inv(hand.grip_pose()) @ obj.pose()
            drift = float(np.linalg.norm(now[:3, 3] - in_hand[:3, 3]))
            rise = float(obj.pose()[2, 3]) - z0
            held = (hand.touches(obj.body) or drift < motion.HELD_DRIFT) and rise >= 0.5 * lift
            return held, rise, drift

        def follow(poses: Sequence[np.ndarray], seconds: Sequence[float], start: np.ndarray) -> None:
            for end, duration in zip(poses, seconds):
                for position, quaternion in zip(*_segment(start, end, duration, numerics)):
                    hand.move_to(position, quaternion)
                    hand.step()
                start = end
            run(HOLD_TIME)

        follow(path[:lift_segments], times[:lift_segments], grasp)
        held_lift, lifted, drift = check()
        held_carry = False
        if held_lift:
            follow(path[lift_segments:], times[lift_segments:], path[lift_segments - 1])
            held_carry, _, drift = check()
    return ReplayOutcome(held_lift, held_carry, lifted, drift, closed)


def _close(hand: _Hand, numerics: ReplayNumerics) -> float:
    """Close the fingers with the grip force until they stall (the trial's test); the width (m)."""
    hand.command(0.0, hand.grip_force)
    need = numerics.steps(STALL_TIME)
    quiet, t = 0, 0.0
    while t < CLOSE_MAX_TIME:
        hand.step()
        t += numerics.timestep
        quiet = quiet + 1 if abs(hand.width()[1]) < STALL_SPEED else 0
        if t >= CLOSE_MIN_TIME and quiet >= need:
            break
    return hand.width()[0]
