"""The physical constants of the pick-and-place trials, each with its source.

Nothing here is tuned towards a result: every value is a datasheet figure, a tabulated
material property, or follows from one by a stated formula. docs/trials.md prints the same
table with the sources; ``benchmarks/grasp_physics.py`` measures how the trials' success
moves when the grip force or the finger friction is changed.

- **Grip force 70 N.** The Franka Hand's continuous force (Franka Emika, *Panda datasheet*,
  "Hand: continuous force 70 N, maximum force 140 N, travel 80 mm"). The URDF that
  pybullet ships gives its finger joints an effort of 20 N, which is a simulation default,
  not the hand's rating.
- **Finger stroke 80 mm** (two fingers of 40 mm each, the same datasheet and the URDF's
  joint limits); the hand closes at up to 0.1 m/s (libfranka / frankx ``max_speed``).
- **Sliding friction 0.5**, for the finger pads on an object and for an object on the
  table. Tabulated dry pairs: wood on wood μ_s 0.40–0.75, μ_k 0.30–0.50; steel on plastic
  μ_s 0.20–0.45 (Lust, *CDA3000 Engineering Guide*, Table 7.21, "coefficients of friction
  of various material pairings"). The YCB objects are cardboard, plastic, wood, fruit and
  metal, the fingertips hard plastic; 0.5 is the top of the sliding ranges and the bottom
  of the static wood range, so no higher than the tables support. MuJoCo's own default
  is 1.0, which the trials used before.
- **Torsional friction (2/3)·μ·r.** The largest torque about the contact normal that a
  circular patch of radius r under uniform pressure can transmit (Howe & Cutkosky, "Practical
  force-motion models for sliding manipulation", IJRR 1996, eq. for the uniform-pressure
  disc); r = 8 mm, a disc just inside the flat 17.5 × 17.4 mm pad of the Franka finger's
  collision mesh: 2.7 mm.
- **Rolling resistance 2 mm** (MuJoCo's rolling coefficient is the lever arm f of rolling
  friction, a length): "plastic on steel f = 2.0 mm" (Lust, Table 7.22); the balls of the
  trials are leather, felt-covered rubber and fruit rolling on a wooden table top, the
  nearest tabulated pair. With MuJoCo's default 0.1 mm a dropped ball still rolled
  centimetres per second after seconds, like a ball on ice.
- **Contacts.** Elliptic friction cones with ``impratio`` 10 and condim 6 on the object
  (sliding, torsional and rolling), condim 4 on the fingers: MuJoCo's documentation
  recommends elliptic cones and a large impratio for grasping, to stop the creep of
  objects held by friction. Finger contacts: solref (4 ms, damping ratio 1), the stiffest
  time constant MuJoCo advises (2 × the 2 ms step), solimp 0.95–0.99.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "FINGER_PAD_RADIUS",
    "GRIP_FORCE",
    "GRIP_FORCE_MAX",
    "GRIP_SATURATION",
    "ROLLING_LEVER_ARM",
    "SLIDING_FRICTION",
    "TrialPhysics",
    "torsional_friction",
]

#: The Franka Hand's continuous and maximum grip force (N), datasheet.
GRIP_FORCE = 70.0
GRIP_FORCE_MAX = 140.0
#: Sliding friction coefficient of the finger pads and of the objects (see the module docstring).
SLIDING_FRICTION = 0.5
#: Radius (m) of a finger pad's contact patch: a disc just inside the flat 17.5 × 17.4 mm pad of
#: the finger's collision mesh (half its side: 8.7 mm).
FINGER_PAD_RADIUS = 0.008
#: Lever arm (m) of rolling friction, Lust Table 7.22 (plastic on steel).
ROLLING_LEVER_ARM = 0.002
#: Width error (m) at which the gripper's servo reaches its force limit. A real Franka grasp
#: is force controlled; a stiff position servo that saturates within 5 mm of squeeze applies
#: the set force to anything thicker than 5 mm, as the hand would.
GRIP_SATURATION = 0.005


def torsional_friction(mu: float, radius: float = FINGER_PAD_RADIUS) -> float:
    """MuJoCo's torsional coefficient (m): the largest torque per unit normal force of a
    uniform-pressure disc of ``radius`` with sliding friction ``mu``, (2/3)·μ·r."""
    return 2.0 * mu * radius / 3.0


@dataclass(frozen=True)
class TrialPhysics:
    """The grip and contact constants of a trial scene: ``grip_force`` (N), ``finger_friction``
    and ``object_friction`` (sliding μ of the finger pads and of the object and world),
    ``pad_radius`` (m, the finger pads' contact patch, which sets their torsional friction)
    and ``rolling`` (m). The defaults are the sourced values above; only the physics
    benchmark and the grasp stage's sensitivity sweep (``grasp.sensitivity``) change them."""

    grip_force: float = GRIP_FORCE
    finger_friction: float = SLIDING_FRICTION
    object_friction: float = SLIDING_FRICTION
    rolling: float = ROLLING_LEVER_ARM
    pad_radius: float = FINGER_PAD_RADIUS

    def __post_init__(self) -> None:
        if not 0.0 < self.grip_force <= GRIP_FORCE_MAX:
            raise ValueError(f"grip_force {self.grip_force} N outside (0, {GRIP_FORCE_MAX}] (the Franka Hand's range)")
        for name in ("finger_friction", "object_friction"):
            if not 0.0 < getattr(self, name) <= 2.0:
                raise ValueError(f"{name} {getattr(self, name)} outside (0, 2]")
        if not 0.0 < self.pad_radius <= 0.02:
            raise ValueError(f"pad_radius {self.pad_radius} m outside (0, 0.02] (the Franka pad is 17.5 mm long)")

    @property
    def finger(self) -> tuple[float, float, float]:
        """MuJoCo friction (sliding, torsional m, rolling m) of the finger pads (condim 4: no rolling)."""
        return (self.finger_friction, torsional_friction(self.finger_friction, self.pad_radius), 0.0001)

    @property
    def object(self) -> tuple[float, float, float]:
        """MuJoCo friction (sliding, torsional m, rolling m) of the object's and the world's geoms."""
        return (self.object_friction, torsional_friction(self.object_friction), self.rolling)

    @property
    def gripper_gains(self) -> tuple[float, float]:
        """The width servo's stiffness (N/m) and damping (N·s/m): the force limit is reached at
        :data:`GRIP_SATURATION` of squeeze, and the free fingers close at force / damping =
        0.05 m/s, half the hand's 0.1 m/s maximum."""
        kp = self.grip_force / GRIP_SATURATION
        return kp, self.grip_force / 0.05
