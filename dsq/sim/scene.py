"""A pick-and-place scene built in code: the Panda, a table, a bin, one free object, cameras.

World frame: the Panda's base at the origin, z up, the robot facing +x. The table is a box
whose top surface is at ``table_top`` (default 0, the plane the robot stands on); the bin is
a floor and four walls standing on the table; the object is a free body whose frame is the
object's frame (its DSQ parts' poses map canonical coordinates into it), so the free joint's
position and quaternion are the object's pose.

Physics choices (see docs/simulation.md): 2 ms steps with the implicit-in-velocity
integrator, elliptic friction cones with ``impratio`` 10 (MuJoCo's advice for grasping:
less creep of objects held by friction); the grip force and every friction coefficient
come from ``config.physics`` (:class:`dsq.sim.physics.TrialPhysics`, each constant with its
source). The object's mass is ``config.object_mass`` when given (a YCB mass), else density ×
the solid's volume (:class:`dsq.sim.collision.ObjectGeometry`): every piece gets the same
density, scaled so that the pieces' total is that mass (overlaps and hull excess add
none), and MuJoCo infers the inertia from the pieces.

Cameras are MuJoCo cameras (so MuJoCo can render them too); :func:`camera_pose` returns
them camera-to-world with OpenCV axes (z forward, x right, y down), as the project's
renderer expects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dsq.render.camera import look_at
from dsq.sim import panda
from dsq.sim.collision import ObjectGeometry
from dsq.sim.physics import TrialPhysics

OBJECT_BODY = "object"
OBJECT_JOINT = "object_free"
TABLE_GEOM = "table"
BIN_BODY = "bin"
FIXED_CAMERA = "fixed_camera"
HAND_CAMERA = "hand_camera"

#: MuJoCo cameras look along their −z with y up; OpenCV along +z with y down.
_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


def _default_fixed_camera() -> np.ndarray:
    # In front of the table, 0.6 m up, looking at the workspace centre (0.5, 0, 0).
    return look_at(np.array([1.2, 0.0, 0.6]), np.array([0.5, 0.0, 0.0]))


def _default_hand_camera() -> np.ndarray:
    # On the hand, 6.5 cm off its axis along x (clear of the fingers, which slide along y)
    # and 3 cm below the flange, looking at a point 0.2 m ahead of the flange along the
    # approach; image "up" towards hand +x.
    return look_at(np.array([0.065, 0.0, 0.03]), np.array([0.0, 0.0, 0.2]), np.array([1.0, 0.0, 0.0]))


@dataclass
class SceneConfig:
    """Scene parameters; lengths in metres, in the world frame unless stated.

    ``table_top``: height of the table's top surface. ``table_center`` (2,) and
    ``table_half`` (2,): its xy centre and half extents; ``table_thickness``.
    ``bin_center`` (2,): xy of the bin's centre (within reach: 0.5 m to the robot's right by
    default); ``bin_half`` (2,): inner half extents; ``bin_height`` of the walls (above the
    table), ``bin_wall`` thickness (also the floor's).
    ``density`` (kg/m³) of the object, or its ``object_mass`` (kg) when not None;
    ``object_condim`` of its contacts (3: sliding only; 4: and torsional; 6: and rolling);
    ``physics``: the grip force and the friction of fingers, object and world.
    ``fixed_camera``: (4, 4) camera-to-world pose (OpenCV axes) or None for no camera;
    ``hand_camera``: (4, 4) camera-to-hand pose (OpenCV axes, hand = ``panda_hand`` frame) or
    None; ``camera_fovy``: vertical field of view (degrees) of both, for MuJoCo rendering.
    ``timestep`` (s) of the physics.
    """

    table_top: float = 0.0
    table_center: tuple[float, float] = (0.35, 0.0)
    table_half: tuple[float, float] = (0.65, 0.8)
    table_thickness: float = 0.05
    bin_center: tuple[float, float] = (0.0, -0.5)
    bin_half: tuple[float, float] = (0.12, 0.12)
    bin_height: float = 0.08
    bin_wall: float = 0.01
    density: float = 500.0
    object_mass: float | None = None
    object_condim: int = 3
    physics: TrialPhysics = field(default_factory=TrialPhysics)
    fixed_camera: np.ndarray | None = field(default_factory=_default_fixed_camera)
    hand_camera: np.ndarray | None = field(default_factory=_default_hand_camera)
    camera_fovy: float = 59.0
    timestep: float = 0.002

    def mass_of(self, geometry: ObjectGeometry) -> float:
        """The object's mass (kg): ``object_mass``, else ``density`` × the solid's volume."""
        return self.density * geometry.volume if self.object_mass is None else self.object_mass


@dataclass
class Scene:
    """A compiled scene: ``model``, its ``data``, the ``config`` it was built from and the
    object's ``geometry`` (None for a scene without object)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    config: SceneConfig
    geometry: ObjectGeometry | None

    @property
    def object_body_id(self) -> int:
        return int(self.model.body(OBJECT_BODY).id)

    @property
    def object_qpos_adr(self) -> int:
        """Address of the object's free joint in ``qpos`` (position (3,), quaternion (4,))."""
        return int(self.model.jnt_qposadr[self.model.joint(OBJECT_JOINT).id])

    @property
    def object_dof_adr(self) -> int:
        """Address of the object's free joint in ``qvel`` (linear (3,), angular (3,))."""
        return int(self.model.jnt_dofadr[self.model.joint(OBJECT_JOINT).id])


def pose_to_pos_quat(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) rigid transform → position (3,) and MuJoCo quaternion (4,) (w, x, y, z)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3], dtype=np.float64).ravel())
    return np.asarray(pose[:3, 3], dtype=np.float64).copy(), quat


def pos_quat_to_pose(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Position (3,) and quaternion (4,) (w, x, y, z) → (4, 4) rigid transform."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = mat.reshape(3, 3), pos
    return pose


def _world_geom(
    body: mujoco.MjsBody, name: str, half: np.ndarray, pos: np.ndarray, rgba: list[float], cfg: SceneConfig
) -> None:
    geom = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(pos), rgba=rgba)
    geom.contype, geom.conaffinity = panda.WORLD_BIT, panda.WORLD_BIT | panda.ROBOT_BIT
    geom.friction = list(cfg.physics.object)


def _add_table(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    half = np.array([*cfg.table_half, cfg.table_thickness / 2])
    pos = np.array([*cfg.table_center, cfg.table_top - cfg.table_thickness / 2])
    _world_geom(spec.worldbody, TABLE_GEOM, half, pos, [0.6, 0.5, 0.4, 1.0], cfg)


def _add_bin(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    """Floor and four walls, outer size = inner + walls, standing on the table."""
    bin_body = spec.worldbody.add_body(name=BIN_BODY, pos=[*cfg.bin_center, cfg.table_top])
    hx, hy = cfg.bin_half
    t, h = cfg.bin_wall, cfg.bin_height
    grey = [0.3, 0.3, 0.35, 1.0]
    _world_geom(bin_body, "bin_floor", np.array([hx + t, hy + t, t / 2]), np.array([0.0, 0.0, t / 2]), grey, cfg)
    for sign in (-1.0, 1.0):
        _world_geom(bin_body, f"bin_wall_x{sign:+.0f}", np.array([t / 2, hy + t, h / 2]),
                    np.array([sign * (hx + t / 2), 0.0, h / 2]), grey, cfg)
        _world_geom(bin_body, f"bin_wall_y{sign:+.0f}", np.array([hx, t / 2, h / 2]),
                    np.array([0.0, sign * (hy + t / 2), h / 2]), grey, cfg)


_NATIVE = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}


def add_object_geoms(spec: mujoco.MjSpec, body: mujoco.MjsBody, geometry: ObjectGeometry, mass: float,
                     cfg: SceneConfig, prefix: str = "object") -> None:
    """One geom per convex piece of ``geometry`` on ``body``, named ``{prefix}_piece{k}`` (its
    meshes ``{prefix}_hull{k}``), at one density that gives the pieces ``mass`` (kg), with the
    object's collision bits, friction and ``object_condim`` of ``cfg``. Any scene with free
    objects builds them here (this one, :mod:`dsq.clutter.scene`)."""
    density = mass / geometry.pieces_volume
    for k, piece in enumerate(geometry.pieces):
        kw: dict = dict(name=f"{prefix}_piece{k}", density=density, rgba=[0.8, 0.3, 0.2, 1.0])
        if piece.kind == "mesh":
            mesh = spec.add_mesh(name=f"{prefix}_hull{k}")
            mesh.uservert = np.asarray(piece.vertices, dtype=np.float64).ravel().tolist()
            mesh.userface = np.asarray(piece.faces, dtype=np.int32).ravel().tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, **kw)
        else:
            gpos, gquat = pose_to_pos_quat(piece.pose)
            geom = body.add_geom(type=_NATIVE[piece.kind], size=list(piece.size), pos=list(gpos),
                                 quat=list(gquat), **kw)
        geom.contype, geom.conaffinity = panda.WORLD_BIT, panda.WORLD_BIT | panda.ROBOT_BIT
        geom.friction = list(cfg.physics.object)
        geom.condim = cfg.object_condim  # 6 makes the torsional and rolling friction act


def _add_object(spec: mujoco.MjSpec, geometry: ObjectGeometry, pose: np.ndarray, cfg: SceneConfig) -> None:
    """The free object body, one geom per convex piece, mass = ``object_mass`` or density ×
    solid volume."""
    pos, quat = pose_to_pos_quat(pose)
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=OBJECT_JOINT)
    add_object_geoms(spec, body, geometry, cfg.mass_of(geometry), cfg)


def _add_camera(body: mujoco.MjsBody, name: str, cv_pose: np.ndarray, fovy: float) -> None:
    mj_pose = np.array(cv_pose, dtype=np.float64)
    mj_pose[:3, :3] = mj_pose[:3, :3] @ _CV_FROM_MJ
    pos, quat = pose_to_pos_quat(mj_pose)
    body.add_camera(name=name, pos=list(pos), quat=list(quat), fovy=fovy)


def scene_spec(
    geometry: ObjectGeometry | None = None,
    config: SceneConfig | None = None,
    object_pose: np.ndarray | None = None,
) -> mujoco.MjSpec:
    """The scene as an editable spec: Panda, table, bin, the object (when ``geometry`` is
    given) at ``object_pose`` (4, 4) (default: 0.5 m in front of the robot, 5 cm above the
    table), and the configured cameras."""
    cfg = config or SceneConfig()
    spec = panda.panda_spec()
    spec.modelname = "dsq_scene"
    spec.option.timestep = cfg.timestep
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    panda.apply_physics(spec, cfg.physics)
    _add_table(spec, cfg)
    _add_bin(spec, cfg)
    if geometry is not None:
        if object_pose is None:
            object_pose = np.eye(4)
            object_pose[:3, 3] = [0.5, 0.0, cfg.table_top + 0.05]
        _add_object(spec, geometry, np.asarray(object_pose, dtype=np.float64), cfg)
    if cfg.fixed_camera is not None:
        _add_camera(spec.worldbody, FIXED_CAMERA, cfg.fixed_camera, cfg.camera_fovy)
    if cfg.hand_camera is not None:
        _add_camera(spec.body(panda.HAND_BODY), HAND_CAMERA, cfg.hand_camera, cfg.camera_fovy)
    spec.worldbody.add_light(name="sun", pos=[0.5, 0.0, 2.0], dir=[0.0, 0.0, -1.0])
    return spec


def build_scene(
    geometry: ObjectGeometry | None = None,
    config: SceneConfig | None = None,
    object_pose: np.ndarray | None = None,
    arm_q: np.ndarray | None = None,
    width: float = panda.MAX_WIDTH,
) -> Scene:
    """Compile :func:`scene_spec` and place the arm at ``arm_q`` (7,) (default
    :data:`dsq.sim.panda.HOME`) with the gripper open to ``width`` (m), servos holding."""
    cfg = config or SceneConfig()
    model = scene_spec(geometry, cfg, object_pose).compile()
    data = mujoco.MjData(model)
    panda.set_configuration(model, data, panda.HOME if arm_q is None else arm_q, width)
    return Scene(model, data, cfg, geometry)


def set_object_pose(scene: Scene, pose: np.ndarray) -> None:
    """Teleport the object to ``pose`` (4, 4), at rest, and recompute the kinematics."""
    pos, quat = pose_to_pos_quat(np.asarray(pose, dtype=np.float64))
    a, v = scene.object_qpos_adr, scene.object_dof_adr
    scene.data.qpos[a : a + 3], scene.data.qpos[a + 3 : a + 7] = pos, quat
    scene.data.qvel[v : v + 6] = 0.0
    mujoco.mj_forward(scene.model, scene.data)


def object_pose(scene: Scene) -> np.ndarray:
    """(4, 4) current object pose (object frame → world) from the free joint."""
    a = scene.object_qpos_adr
    return pos_quat_to_pose(scene.data.qpos[a : a + 3], scene.data.qpos[a + 3 : a + 7])


def object_velocity(scene: Scene) -> np.ndarray:
    """(6,) the free joint's velocity: linear (m/s, world) then angular (rad/s, body)."""
    v = scene.object_dof_adr
    return scene.data.qvel[v : v + 6].copy()


def step(scene: Scene, n: int = 1) -> None:
    """Advance the physics by ``n`` steps of ``config.timestep`` with the current controls."""
    mujoco.mj_step(scene.model, scene.data, nstep=int(n))


@dataclass(frozen=True)
class SettleResult:
    """Outcome of :func:`settle`: the object's final ``pose`` (4, 4), the simulated
    ``time`` (s) it took and whether it came to rest (``settled``) before the limit."""

    pose: np.ndarray
    time: float
    settled: bool


def settle(
    scene: Scene,
    linear_tol: float = 2e-3,
    angular_tol: float = 2e-2,
    max_time: float = 3.0,
    min_time: float = 0.1,
    hold_time: float = 0.1,
) -> SettleResult:
    """Step until the object's speed stays below ``linear_tol`` (m/s) and ``angular_tol``
    (rad/s) for ``hold_time`` seconds (after at least ``min_time``), or ``max_time``
    passes: the resting pose settled by physics."""
    dt = scene.model.opt.timestep
    quiet, t = 0, 0.0
    need = max(1, int(round(hold_time / dt)))
    while t < max_time:
        step(scene)
        t += dt
        vel = object_velocity(scene)
        still = np.linalg.norm(vel[:3]) < linear_tol and np.linalg.norm(vel[3:]) < angular_tol
        quiet = quiet + 1 if still else 0
        if t >= min_time and quiet >= need:
            return SettleResult(object_pose(scene), t, True)
    return SettleResult(object_pose(scene), t, False)


def camera_pose(scene: Scene, name: str = FIXED_CAMERA) -> np.ndarray:
    """(4, 4) camera-to-world pose with OpenCV axes (z forward, x right, y down) of camera
    ``name`` (:data:`FIXED_CAMERA` or :data:`HAND_CAMERA`), from the last kinematics."""
    cam = scene.data.camera(name)
    pose = np.eye(4)
    pose[:3, :3] = cam.xmat.reshape(3, 3) @ _CV_FROM_MJ
    pose[:3, 3] = cam.xpos
    return pose
