"""The Franka Emika Panda in MuJoCo, built from pybullet's URDF (``franka_panda/panda.urdf``).

The URDF is read as text, its ``package://`` (and any relative) mesh paths are rewritten to
absolute paths, and MuJoCo's URDF importer turns it into an :class:`mujoco.MjSpec`, to which
this module adds what a URDF cannot say:

- **Inertia.** The URDF's inertia tensors are placeholders (0.1 kg·m² on the diagonal for
  every link, even the 0.1 kg fingers, about ten times a real link's). Each link keeps its
  URDF mass, but its centre of mass and inertia tensor are replaced by those of its
  collision mesh's convex hull at uniform density, scaled to that mass.
- **Actuators.** Position servos on the seven arm joints (gains :data:`ARM_KP`,
  :data:`ARM_KV`; control range = joint limits; force range = the URDF efforts, 87 N·m for
  joints 1–4 and 12 N·m for 5–7), and one position servo on the fixed tendon
  ``finger_width`` = q_finger1 + q_finger2, i.e. the distance between the finger pads in
  metres (0–0.08; force ± the Franka Hand's continuous 70 N, gains that reach it within
  5 mm of squeeze: :class:`dsq.sim.physics.TrialPhysics`; the URDF's finger effort, 20 N,
  is a simulation default, not the hand's rating, and MuJoCo's import of it as a ±20 N
  limit on each finger joint is lifted to the grip force: :func:`apply_physics`). The URDF's
  ``<mimic>`` becomes a joint equality finger2 = finger1 (MuJoCo does this), made as stiff as
  the finger contacts (:data:`FINGER_SOLREF`), so the fingers move as the hand's one rack does.
- **Gravity compensation** (``gravcomp = 1`` on every robot body), as the Panda's own
  controller does, so the servos' steady-state error is not a gravity sag; and an
  ``armature`` of 0.1 kg·m² on the arm joints, standing in for the motors' reflected rotor
  inertia (it also keeps the stiff servos stable at 2 ms steps).
- **Collision filtering.** Robot geoms have ``contype`` :data:`ROBOT_BIT` and
  ``conaffinity`` :data:`WORLD_BIT`: they touch the world (table, bin, object) but not
  each other (no self-collision).
- **Finger contacts**: friction from :class:`dsq.sim.physics.TrialPhysics` with ``condim`` 4
  (torsional friction), stiffer contact parameters (:data:`FINGER_SOLREF`, :data:`FINGER_SOLIMP`) and
  a higher contact priority, so every finger contact uses them.
- **The gripper frame** (DESIGN.md §6) as the site :data:`GRIP_SITE` on the hand: origin
  midway between the fingertip pads, z along the approach, y along the closing direction,
  x = y × z. The hand's frame already has z along the approach and its fingers slide along
  ±y, so the site is the hand frame shifted by :data:`GRIP_OFFSET` along z.

Visual geoms are discarded (the project ray-casts its own depth); the collision meshes are
OBJ files, which MuJoCo reads directly (no conversion is needed).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pybullet_data

from dsq.sim.physics import TrialPhysics

#: Directory of pybullet's Panda: ``panda.urdf`` and ``meshes/``.
PANDA_DIR = Path(pybullet_data.getDataPath()) / "franka_panda"
PANDA_URDF = PANDA_DIR / "panda.urdf"

ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
FINGER_BODIES: tuple[str, ...] = ("panda_leftfinger", "panda_rightfinger")
HAND_BODY = "panda_hand"
BASE_BODY = "panda_link0"
ROBOT_BODIES: tuple[str, ...] = (
    *(f"panda_link{i}" for i in range(9)), HAND_BODY, *FINGER_BODIES, "panda_grasptarget",
)
ARM_ACTUATORS: tuple[str, ...] = tuple(f"{j}_servo" for j in ARM_JOINTS)
GRIPPER_ACTUATOR = "gripper"
GRIPPER_TENDON = "finger_width"
GRIP_SITE = "grip"

#: Distance (m) along the hand's z axis from the hand (= flange, link8) origin to the
#: fingertip-pad centre. From the collision meshes: the finger frames sit 0.0584 m along the
#: hand's z and each finger's flat inner pad (the faces at y ≈ 0) spans z = 0.0362–0.0537 m
#: of its own frame, so the pad centre is at 0.0584 + 0.04495 = 0.10335 m, Franka's
#: documented TCP offset of 0.1034 m. (The URDF's ``panda_grasptarget`` uses 0.105 m.)
GRIP_OFFSET = 0.1034
#: Largest gripper width (m): two fingers of 0.04 m travel each.
MAX_WIDTH = 0.08

#: The Panda's "ready" configuration (rad): elbow up, hand pointing down, fingers along y
#: of the base after the hand's −45° mounting and joint 7 at +45°.
HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])

#: Position-servo gains of the arm joints: stiffness (N·m/rad) and damping (N·m·s/rad).
#: The gains of MuJoCo Menagerie's Panda model; with gravity compensation the residual
#: error is set by contact loads only.
ARM_KP = np.array([4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0])
ARM_KV = np.array([450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0])
#: Arm joint armature (kg·m²): reflected rotor inertia, also a stabiliser for the servos.
ARM_ARMATURE = 0.1
#: Finger contact softness: time constant 4 ms (twice the step, MuJoCo's stiffest safe
#: value) and impedance 0.95–0.99. With MuJoCo's defaults (20 ms, 0.9–0.95) the light
#: fingers sink about 5 mm into an object under the 20 N grip; with these, about 0.2 mm.
FINGER_SOLREF = (0.004, 1.0)
FINGER_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)

#: Collision bits: robot geoms collide with world geoms only, world geoms with both.
WORLD_BIT = 1
ROBOT_BIT = 2


@dataclass(frozen=True)
class JointLimit:
    """One URDF joint's ``<limit>``: position range (rad or m), effort (N·m or N), speed."""

    lower: float
    upper: float
    effort: float
    velocity: float


def urdf_joint_limits(urdf: Path = PANDA_URDF) -> dict[str, JointLimit]:
    """The ``<limit>`` of every revolute and prismatic joint of ``urdf``, by joint name."""
    limits = {}
    for joint in ET.parse(urdf).getroot().iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") in ("revolute", "prismatic") and limit is not None:
            limits[joint.get("name", "")] = JointLimit(
                *(float(limit.get(k, "0")) for k in ("lower", "upper", "effort", "velocity"))
            )
    return limits


def urdf_text(urdf: Path = PANDA_URDF) -> str:
    """The URDF with absolute mesh paths and MuJoCo compiler options, ready for MjSpec.

    Options: keep directories in file names (``strippath``: the collision and visual meshes
    share base names), keep static bodies (``fusestatic``: the hand must stay a body of its
    own), and drop the visual meshes (``discardvisual``).
    """
    urdf = Path(urdf).resolve()
    text = urdf.read_text()

    def absolute(match: re.Match[str]) -> str:
        name = match.group(1)
        if name.startswith("package://"):
            # pybullet's URDF names paths relative to its own directory as "package://".
            path = urdf.parent / name[len("package://"):]
        else:
            path = Path(name) if Path(name).is_absolute() else urdf.parent / name
        return f'filename="{path.resolve()}"'

    text = re.sub(r'filename="([^"]+)"', absolute, text)
    options = '<mujoco><compiler strippath="false" fusestatic="false" discardvisual="true"/></mujoco>'
    return re.sub(r"(<robot\b[^>]*>)", lambda m: m.group(1) + options, text, count=1)


def _mesh_inertials(spec: mujoco.MjSpec) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per body: centre of mass (3,), principal-axes quaternion (4,), principal inertia (3,)
    and mass of its collision geoms' convex hulls at the default density (1000 kg/m³)."""
    probe = spec.copy()
    probe.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    for mesh in probe.meshes:
        # Some Panda collision meshes are not closed; their hull's inertia is well defined.
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
    model = probe.compile()
    out = {}
    for i in range(1, model.nbody):
        if model.body_mass[i] > 0:
            out[model.body(i).name] = (
                model.body_ipos[i].copy(),
                model.body_iquat[i].copy(),
                model.body_inertia[i].copy(),
                float(model.body_mass[i]),
            )
    return out


def _set_inertials(spec: mujoco.MjSpec) -> None:
    """Replace the URDF's placeholder inertias by mesh inertias scaled to the URDF masses."""
    meshes = _mesh_inertials(spec)
    for body in spec.bodies:
        if body.name != "world" and body.mass <= 0:
            # Massless frames (link8, grasptarget) carry placeholder 0.1 kg·m² tensors too,
            # which MuJoCo would add to the hand's rotational inertia: zero them.
            body.explicitinertial = True
            body.fullinertia = np.full(6, np.nan)
            body.inertia = np.zeros(3)
        elif body.name in meshes:
            ipos, iquat, inertia, mesh_mass = meshes[body.name]
            body.explicitinertial = True
            body.ipos, body.iquat = ipos, iquat
            body.fullinertia = np.full(6, np.nan)  # use the principal form below
            body.inertia = inertia * (body.mass / mesh_mass)


def _add_actuators(spec: mujoco.MjSpec, limits: dict[str, JointLimit]) -> None:
    """Arm position servos, the finger-width tendon and its servo."""
    for name, actuator, kp, kv in zip(ARM_JOINTS, ARM_ACTUATORS, ARM_KP, ARM_KV):
        lim = limits[name]
        act = spec.add_actuator(name=actuator, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=float(kp), kv=float(kv))
        act.ctrllimited, act.ctrlrange = True, [lim.lower, lim.upper]
        act.forcelimited, act.forcerange = True, [-lim.effort, lim.effort]

    tendon = spec.add_tendon(name=GRIPPER_TENDON)
    for name in FINGER_JOINTS:
        tendon.wrap_joint(name, 1.0)  # length = q1 + q2 = pad separation
    act = spec.add_actuator(name=GRIPPER_ACTUATOR, target=GRIPPER_TENDON, trntype=mujoco.mjtTrn.mjTRN_TENDON)
    act.ctrllimited, act.ctrlrange = True, [0.0, MAX_WIDTH]


def apply_physics(spec: mujoco.MjSpec, physics: TrialPhysics) -> None:
    """Set the gripper servo's gains and force limit and the finger pads' friction of a
    :func:`panda_spec` from ``physics``."""
    kp, kv = physics.gripper_gains
    act = spec.actuator(GRIPPER_ACTUATOR)
    act.set_to_position(kp=kp, kv=kv)
    act.forcelimited, act.forcerange = True, [-physics.grip_force, physics.grip_force]
    # The URDF's finger joints carry effort="20", which MuJoCo imports as a ±20 N limit on the
    # actuator force each joint passes on: without this, the fingers squeezed with 20 N
    # whatever the servo's limit. The hand's grasp force is the datasheet's (physics.grip_force).
    for name in FINGER_JOINTS:
        joint = spec.joint(name)
        joint.actfrclimited, joint.actfrcrange = True, [-physics.grip_force, physics.grip_force]
    # The fingers are one rack on one motor: the URDF's <mimic> equality, as stiff as MuJoCo
    # advises (the finger contacts' time constant); at its default 20 ms, the finger that
    # touches first runs ahead of the other under 70 N and shoves the object aside.
    for equality in spec.equalities:
        equality.solref = list(FINGER_SOLREF)
    for geom in spec.geoms:
        if geom.parent.name in FINGER_BODIES:
            geom.friction = list(physics.finger)


def panda_spec(urdf: Path = PANDA_URDF) -> mujoco.MjSpec:
    """The Panda as an editable :class:`mujoco.MjSpec` (base fixed at the world origin).

    Add world geoms, bodies and cameras to the returned spec and ``compile()`` it to build a
    scene; geoms added for the world should use ``contype = WORLD_BIT`` and
    ``conaffinity = WORLD_BIT | ROBOT_BIT`` so the robot can touch them.
    """
    spec = mujoco.MjSpec.from_string(urdf_text(urdf))
    spec.modelname = "panda"
    limits = urdf_joint_limits(urdf)
    _set_inertials(spec)

    for joint in spec.joints:
        lim = limits.get(joint.name)
        if lim is not None:  # enforce the URDF's limits explicitly
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = [lim.lower, lim.upper]
        if joint.name in ARM_JOINTS:
            joint.armature = ARM_ARMATURE

    for body in spec.bodies:
        if body.name in ROBOT_BODIES:
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT_BIT, WORLD_BIT
        if geom.parent.name in FINGER_BODIES:
            geom.solref, geom.solimp = list(FINGER_SOLREF), list(FINGER_SOLIMP)
            geom.condim = 4
            geom.priority = 1

    _add_actuators(spec, limits)
    apply_physics(spec, TrialPhysics())
    hand = spec.body(HAND_BODY)
    hand.add_site(name=GRIP_SITE, pos=[0.0, 0.0, GRIP_OFFSET], size=[0.005, 0.005, 0.005])

    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # implicit servo damping
    return spec


def load_panda(urdf: Path = PANDA_URDF) -> mujoco.MjModel:
    """The compiled Panda alone (no table, no object)."""
    return panda_spec(urdf).compile()


def arm_qpos_indices(model: mujoco.MjModel) -> np.ndarray:
    """(7,) int: qpos addresses of :data:`ARM_JOINTS`."""
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS])


def arm_dof_indices(model: mujoco.MjModel) -> np.ndarray:
    """(7,) int: dof (qvel) addresses of :data:`ARM_JOINTS`."""
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM_JOINTS])


def finger_qpos_indices(model: mujoco.MjModel) -> np.ndarray:
    """(2,) int: qpos addresses of :data:`FINGER_JOINTS`."""
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in FINGER_JOINTS])


def finger_dof_indices(model: mujoco.MjModel) -> np.ndarray:
    """(2,) int: dof (qvel) addresses of :data:`FINGER_JOINTS`."""
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in FINGER_JOINTS])


def arm_joint_limits(model: mujoco.MjModel) -> np.ndarray:
    """(7, 2) float: lower and upper limits (rad) of the arm joints in ``model``."""
    return np.array([model.jnt_range[model.joint(j).id] for j in ARM_JOINTS])


def arm_actuator_ids(model: mujoco.MjModel) -> np.ndarray:
    """(7,) int: actuator indices of :data:`ARM_ACTUATORS` (into ``data.ctrl``)."""
    return np.array([model.actuator(a).id for a in ARM_ACTUATORS])


def gripper_actuator_id(model: mujoco.MjModel) -> int:
    """Index of the gripper servo in ``data.ctrl``."""
    return int(model.actuator(GRIPPER_ACTUATOR).id)


def site_pose(data: mujoco.MjData, site: str) -> np.ndarray:
    """(4, 4) world pose of a site (from the last forward kinematics)."""
    pose = np.eye(4)
    pose[:3, :3] = data.site(site).xmat.reshape(3, 3)
    pose[:3, 3] = data.site(site).xpos
    return pose


def grip_pose(data: mujoco.MjData) -> np.ndarray:
    """(4, 4) world pose of the gripper frame (DESIGN.md §6), from the last kinematics."""
    return site_pose(data, GRIP_SITE)


def gripper_width(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Current distance (m) between the finger pads: q_finger1 + q_finger2."""
    return float(data.qpos[finger_qpos_indices(model)].sum())


def set_configuration(
    model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, width: float | None = None
) -> None:
    """Place the arm at ``q`` (7,) (and the fingers at ``width``, m) at rest, with the servos
    commanded to hold it, and recompute the kinematics. With ``width`` None the fingers and
    the gripper command are left as they are (a fresh MjData commands width 0: closed)."""
    q = np.asarray(q, dtype=np.float64).reshape(7)
    data.qpos[arm_qpos_indices(model)] = q
    data.qvel[arm_dof_indices(model)] = 0.0
    data.ctrl[arm_actuator_ids(model)] = q
    if width is not None:
        w = float(np.clip(width, 0.0, MAX_WIDTH))
        data.qpos[finger_qpos_indices(model)] = w / 2.0
        data.ctrl[gripper_actuator_id(model)] = w
    mujoco.mj_forward(model, data)
