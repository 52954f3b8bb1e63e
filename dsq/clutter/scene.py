"""A MuJoCo scene of several free objects on the trials' table: the Panda, the table, the bin,
the cameras (all from :func:`dsq.sim.scene.scene_spec`), then one free body per object and,
for pile layouts, the four walls of a virtual box.

Object ``i`` is the body ``object{i}`` with the free joint ``object{i}_free``; its frame is
the object's frame (its mesh, its DSQ parts and its collision pieces are given there), so
the free joint's position and quaternion are its pose, as in :mod:`dsq.sim.scene`. Its mass
is the object's (a YCB mass) or ``density`` × its solid's volume, spread over its convex
pieces by one density, as :mod:`dsq.sim.scene` does.

**Parking.** An object that is not on the table (not dropped yet, or taken out of the bin
after a successful grasp, or fallen off) is *parked*: moved to its own spot far from
everything (:data:`PARK_ORIGIN`, 1 m apart), its gravity compensated (``body_gravcomp`` 1:
it floats at rest), its contacts switched off (``geom_contype`` = ``geom_conaffinity`` = 0).
Only the model's per-body and per-geom arrays change, so parking is deterministic and
cheap, and :meth:`ClutterScene.snapshot` / :meth:`ClutterScene.restore` bring a scene back
to a saved state exactly (MuJoCo's full integration state, the parked set and the walls).
The walls of the pile's box are parked the same way once the pile has settled (moved far
away, contacts off).

**Perception** (:func:`render_depth`): one ray-cast depth image of the live scene from the
fixed camera (:func:`dsq.sim.perception.render_scene_view`, the render stage's noise, the
robot's links included), cropped to the workspace over the table
(:func:`dsq.sim.perception.table_workspace`): returns outside it are dropped (depth 0), as a
real cell crops its depth to the table's volume. That leaves out the robot's base and arm
(behind x = 0.2 m or above 30 cm at the home pose), the bin and whatever is parked. Each
pixel keeps its true owner (the object index, −1 for the table), for the records only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import mujoco
import numpy as np

from dsq.render.camera import Intrinsics
from dsq.render.settings import RenderSettings
from dsq.sim import panda
from dsq.sim.collision import ObjectGeometry
from dsq.sim.scene import (
    FIXED_CAMERA,
    SceneConfig,
    add_object_geoms,
    camera_pose,
    pos_quat_to_pose,
    pose_to_pos_quat,
    scene_spec,
)

__all__ = [
    "PARK_ORIGIN",
    "ClutterObject",
    "ClutterScene",
    "DepthView",
    "Snapshot",
    "WallBox",
    "build_clutter_scene",
    "render_depth",
]

#: Where parked object ``i`` floats: this point plus ``i`` metres along x (far off the table,
#: out of the camera's workspace, no two parked objects within reach of each other).
PARK_ORIGIN = np.array([5.0, 5.0, 2.0])
#: Where the pile's box walls go once the pile has settled.
WALL_PARK = np.array([-5.0, 5.0, 2.0])


@dataclass
class ClutterObject:
    """One object of a clutter scene: ``name``, ``set`` and ``source`` (as in
    :class:`dsq.trials.trial_objects.TrialObject`); ``geometry`` its collision pieces and
    volume (object frame); ``vertices`` (v, 3) its mesh's vertices and ``faces`` (f, 3) (object
    frame); ``parts`` its true DSQs (object frame; empty for a mesh); ``mass`` (kg; None:
    density × volume). :attr:`label` names it in the records; :meth:`surface_points` samples
    its surface (the ``gt`` planner's obstacles)."""

    name: str
    set: str
    source: str
    geometry: ObjectGeometry
    vertices: np.ndarray
    faces: np.ndarray
    parts: list = field(default_factory=list)
    mass: float | None = None
    _surface: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def label(self) -> str:
        """The name in the records: the name for a Table 4.3 object (set ``thesis``), else
        ``set:name`` (the household set has a ``mug`` too)."""
        return self.name if self.set == "thesis" else f"{self.set}:{self.name}"

    def surface_points(self, count: int = 2000) -> np.ndarray:
        """(count + v, 3) points on the object's surface (object frame): its mesh vertices
        and ``count`` area-weighted samples (trimesh, seed 0), computed once."""
        if self._surface is None:
            import trimesh

            mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
            samples, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
            self._surface = np.concatenate([self.vertices, np.asarray(samples, dtype=np.float64)])
        return self._surface


@dataclass(frozen=True)
class WallBox:
    """The virtual box of a pile layout: inner half sizes ``half`` (2,) about ``center`` (2,)
    (xy, m), walls ``height`` m tall and ``thickness`` m thick, standing on the table."""

    center: tuple[float, float]
    half: tuple[float, float]
    height: float = 0.15
    thickness: float = 0.01


@dataclass(frozen=True)
class Snapshot:
    """A saved scene: MuJoCo's integration state, which objects were on the table, and
    whether the walls were up."""

    state: np.ndarray
    active: np.ndarray
    walls_up: bool


def _add_object(spec: mujoco.MjSpec, index: int, obj: ClutterObject, cfg: SceneConfig) -> None:
    """Free body ``object{index}`` with one geom per convex piece (cf. dsq.sim.scene)."""
    body = spec.worldbody.add_body(name=f"object{index}", pos=list(PARK_ORIGIN + [index, 0.0, 0.0]))
    body.add_freejoint(name=f"object{index}_free")
    geometry = obj.geometry
    mass = cfg.density * geometry.volume if obj.mass is None else obj.mass
    add_object_geoms(spec, body, geometry, mass, cfg, prefix=f"object{index}")


def _add_walls(spec: mujoco.MjSpec, box: WallBox, cfg: SceneConfig) -> None:
    (cx, cy), (hx, hy), t, h = box.center, box.half, box.thickness, box.height
    z = cfg.table_top + h / 2
    walls = [("x-", [t / 2, hy + t, h / 2], [cx - hx - t / 2, cy, z]),
             ("x+", [t / 2, hy + t, h / 2], [cx + hx + t / 2, cy, z]),
             ("y-", [hx, t / 2, h / 2], [cx, cy - hy - t / 2, z]),
             ("y+", [hx, t / 2, h / 2], [cx, cy + hy + t / 2, z])]
    for name, half, pos in walls:
        geom = spec.worldbody.add_geom(name=f"pile_wall_{name}", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=pos,
                                       rgba=[0.5, 0.5, 0.9, 0.3])
        geom.contype, geom.conaffinity = panda.WORLD_BIT, panda.WORLD_BIT | panda.ROBOT_BIT
        geom.friction = [0.2, 0.005, 0.0001]  # slippery: the pile slumps once they go


class ClutterScene:
    """A compiled clutter scene (module docstring): ``model``, ``data``, ``config``, the
    ``objects`` and which of them are ``active`` (on the table, not parked)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: SceneConfig,
                 objects: Sequence[ClutterObject], walls: WallBox | None) -> None:
        self.model, self.data, self.config = model, data, config
        self.objects = list(objects)
        self.bodies = np.array([model.body(f"object{i}").id for i in range(len(self.objects))], dtype=np.int64)
        joints = [model.joint(f"object{i}_free").id for i in range(len(self.objects))]
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in joints], dtype=np.int64)
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in joints], dtype=np.int64)
        self.geoms = [np.flatnonzero(model.geom_bodyid == b) for b in self.bodies]
        self._contype = {int(g): (int(model.geom_contype[g]), int(model.geom_conaffinity[g]))
                         for gs in self.geoms for g in gs}
        self.walls = walls
        self.wall_geoms = np.array([model.geom(f"pile_wall_{n}").id for n in ("x-", "x+", "y-", "y+")]
                                   if walls is not None else [], dtype=np.int64)
        self._wall_pos = model.geom_pos[self.wall_geoms].copy()
        self.active = np.zeros(len(self.objects), dtype=bool)
        self.walls_up = walls is not None
        self._meshes: Any = None
        for i in range(len(self.objects)):
            self.park(i)
        mujoco.mj_forward(model, data)

    # -- poses --------------------------------------------------------------------------

    def pose(self, i: int) -> np.ndarray:
        """(4, 4) pose of object ``i`` (its frame → world) from its free joint."""
        a = self.qpos_adr[i]
        return pos_quat_to_pose(self.data.qpos[a : a + 3], self.data.qpos[a + 3 : a + 7])

    def set_pose(self, i: int, pose: np.ndarray) -> None:
        """Teleport object ``i`` to ``pose`` (4, 4), at rest (kinematics not recomputed)."""
        pos, quat = pose_to_pos_quat(np.asarray(pose, dtype=np.float64))
        a, v = self.qpos_adr[i], self.dof_adr[i]
        self.data.qpos[a : a + 3], self.data.qpos[a + 3 : a + 7] = pos, quat
        self.data.qvel[v : v + 6] = 0.0

    def velocity(self, i: int) -> np.ndarray:
        """(6,) object ``i``'s free-joint velocity: linear (world) then angular (body)."""
        v = self.dof_adr[i]
        return self.data.qvel[v : v + 6].copy()

    def world_vertices(self, i: int) -> np.ndarray:
        """(v, 3) object ``i``'s mesh vertices in the world at its current pose."""
        pose = self.pose(i)
        return self.objects[i].vertices @ pose[:3, :3].T + pose[:3, 3]

    # -- parking ------------------------------------------------------------------------

    def park(self, i: int) -> None:
        """Take object ``i`` off the table (module docstring); kinematics not recomputed."""
        pose = np.eye(4)
        pose[:3, 3] = PARK_ORIGIN + [float(i), 0.0, 0.0]
        self.set_pose(i, pose)
        self.model.body_gravcomp[self.bodies[i]] = 1.0
        for g in self.geoms[i]:
            self.model.geom_contype[g] = self.model.geom_conaffinity[g] = 0
        self.active[i] = False

    def place(self, i: int, pose: np.ndarray) -> None:
        """Put object ``i`` at ``pose`` (4, 4), at rest, with gravity and contacts on."""
        self.model.body_gravcomp[self.bodies[i]] = 0.0
        for g in self.geoms[i]:
            self.model.geom_contype[g], self.model.geom_conaffinity[g] = self._contype[int(g)]
        self.set_pose(i, pose)
        self.active[i] = True

    def remove_walls(self) -> None:
        """Park the pile's box walls (no-op without walls)."""
        for k, g in enumerate(self.wall_geoms):
            self.model.geom_pos[g] = WALL_PARK + [0.0, float(k), 0.0]
            self.model.geom_contype[g] = self.model.geom_conaffinity[g] = 0
        self.walls_up = False

    def raise_walls(self) -> None:
        """Put the pile's box walls back (no-op without walls)."""
        for k, g in enumerate(self.wall_geoms):
            self.model.geom_pos[g] = self._wall_pos[k]
            self.model.geom_contype[g], self.model.geom_conaffinity[g] = panda.WORLD_BIT, panda.WORLD_BIT | panda.ROBOT_BIT
        self.walls_up = self.walls is not None

    # -- state --------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """The scene's state (module docstring), to :meth:`restore` later."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return Snapshot(state, self.active.copy(), self.walls_up)

    def restore(self, snapshot: Snapshot) -> None:
        """Bring the scene back to ``snapshot`` exactly (the same later steps follow)."""
        for i, on in enumerate(snapshot.active):
            if not on:
                self.park(i)
            else:
                self.place(i, np.eye(4))  # the pose comes from the state below
        if snapshot.walls_up:
            self.raise_walls()
        else:
            self.remove_walls()
        mujoco.mj_setState(self.model, self.data, snapshot.state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.active[:] = snapshot.active
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def settle(self, linear_tol: float = 5e-3, angular_tol: float = 5e-2, max_time: float = 3.0,
               min_time: float = 0.1, hold_time: float = 0.1, chunk: int = 10) -> bool:
        """Step until every active object's speed stays below ``linear_tol`` (m/s) and
        ``angular_tol`` (rad/s) for ``hold_time`` s (after at least ``min_time``), checking
        every ``chunk`` steps, or until ``max_time`` s pass; whether they came to rest."""
        dt = self.model.opt.timestep
        need, quiet, t = max(1, int(round(hold_time / (dt * chunk)))), 0, 0.0
        active = np.flatnonzero(self.active)
        while t < max_time:
            self.step(chunk)
            t += chunk * dt
            if len(active) == 0:
                still = True
            else:
                vel = np.stack([self.velocity(i) for i in active])
                still = bool(np.all(np.linalg.norm(vel[:, :3], axis=1) < linear_tol)
                             and np.all(np.linalg.norm(vel[:, 3:], axis=1) < angular_tol))
            quiet = quiet + 1 if still else 0
            if t >= min_time and quiet >= need:
                return True
        return False

    # -- queries ------------------------------------------------------------------------

    def in_bin(self, i: int) -> bool:
        """Object ``i`` rests in the bin: its box's centre over the bin's inner floor and its
        lowest point below the rim (as :func:`dsq.trials.trial._in_bin`)."""
        cfg = self.config
        world = self.world_vertices(i)
        centre = 0.5 * (world.min(axis=0) + world.max(axis=0))
        over = np.all(np.abs(centre[:2] - np.asarray(cfg.bin_center)) <= np.asarray(cfg.bin_half))
        return bool(over and world[:, 2].min() < cfg.table_top + cfg.bin_height)

    def on_table(self, i: int, area: np.ndarray) -> bool:
        """Object ``i``'s centre is inside the workspace box ``area`` (2, 3) (low, high
        corners) and above the table top less 1 cm."""
        centre = self.pose(i)[:3, 3]
        return bool(np.all(centre[:2] >= area[0, :2]) and np.all(centre[:2] <= area[1, :2])
                    and centre[2] > self.config.table_top - 0.01)

    def body_object(self, body: int) -> int:
        """The object index of MuJoCo body ``body`` (−1 when it is no object)."""
        hit = np.flatnonzero(self.bodies == int(body))
        return int(hit[0]) if hit.size else -1

    def penetration(self) -> float:
        """The deepest interpenetration (m, >= 0) of any contact involving an active object."""
        d, n = self.data, self.data.ncon
        if n == 0:
            return 0.0
        bodies = self.model.geom_bodyid[np.stack([d.contact.geom1[:n], d.contact.geom2[:n]], axis=1)]
        mine = np.isin(bodies, self.bodies[self.active]).any(axis=1)
        return float(max(0.0, -d.contact.dist[:n][mine].min(initial=0.0)))

    def scene_meshes(self) -> Any:
        """The scene's triangles for rendering (:class:`dsq.sim.perception.SceneMeshes`), built once."""
        if self._meshes is None:
            from dsq.sim.perception import SceneMeshes

            self._meshes = SceneMeshes.from_model(self.model, include_robot=True)
        return self._meshes


def build_clutter_scene(objects: Sequence[ClutterObject], config: SceneConfig, walls: WallBox | None = None
                        ) -> ClutterScene:
    """The scene of ``objects`` (all parked; a layout places them) on the table of ``config``,
    with the pile's box ``walls`` when given, the arm at home with the gripper open."""
    spec = scene_spec(None, config)
    spec.modelname = "dsq_clutter"
    for i, obj in enumerate(objects):
        _add_object(spec, i, obj, config)
    if walls is not None:
        _add_walls(spec, walls, config)
    model = spec.compile()
    data = mujoco.MjData(model)
    panda.set_configuration(model, data, panda.HOME, panda.MAX_WIDTH)
    return ClutterScene(model, data, config, objects, walls)


@dataclass(frozen=True)
class DepthView:
    """One depth image of a clutter scene: ``depth`` (H, W) m (0: no return or cropped),
    ``owner`` (H, W) int64 the object index each pixel sees (−1: the table or nothing),
    ``camera_pose`` (4, 4) camera-to-world (OpenCV axes), ``intrinsics``, ``points`` (n, 3)
    world points of the kept returns and ``point_owner`` (n,)."""

    depth: np.ndarray
    owner: np.ndarray
    camera_pose: np.ndarray
    intrinsics: Intrinsics
    points: np.ndarray
    point_owner: np.ndarray


def render_depth(scene: ClutterScene, settings: RenderSettings, rng: np.random.Generator,
                 workspace: np.ndarray) -> DepthView:
    """The fixed camera's depth image of ``scene`` now (module docstring): ``settings`` the
    camera's intrinsics and noise (``rng`` draws it), cropped to ``workspace`` (2, 3)."""
    from dsq.sim.perception import render_scene_view

    pose = camera_pose(scene, FIXED_CAMERA)  # type: ignore[arg-type]  # uses .data only
    view = render_scene_view(scene, pose, settings, rng, True, scene.scene_meshes(), nthreads=1)  # type: ignore[arg-type]
    intr = settings.intrinsics
    keep = np.all((view.points >= workspace[0]) & (view.points <= workspace[1]), axis=1)
    keep &= np.isfinite(view.depth) & (view.depth > 0)
    u, v = view.pixels[keep, 0], view.pixels[keep, 1]
    depth = np.zeros((intr.height, intr.width))
    owner = np.full(depth.shape, -1, dtype=np.int64)
    body_of_geom = scene.model.geom_bodyid[view.geoms[keep]]
    lookup = np.full(scene.model.nbody, -1, dtype=np.int64)
    lookup[scene.bodies] = np.arange(len(scene.bodies))
    owners = lookup[body_of_geom]
    depth[v, u] = view.depth[keep]
    owner[v, u] = owners
    return DepthView(depth, owner, pose, intr, view.points[keep], owners)
