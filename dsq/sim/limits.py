"""The Franka Emika Panda's published motion limits, used as upper bounds on planned motions.

Source: Franka Emika, "Robot and interface specifications", section "Limits for Panda", of
the Franka Control Interface documentation
(https://frankaemika.github.io/docs/control_parameters.html). The same figures are
libfranka's ``franka::kMaxJointVelocity``, ``kMaxJointAcceleration``, ``kMaxJointJerk``,
``kMaxTranslational*`` and ``kMaxRotational*`` (``include/franka/rate_limiting.h``, before a
small ``kLimitEps`` margin). They are the FCI's *necessary* conditions on a commanded
trajectory: a command beyond them aborts the real robot's motion. The URDF's joint velocity
limits are the same figures. Joint position limits are not here: the simulation uses the
URDF's (:func:`dsq.sim.panda.arm_joint_limits`), which are a few degrees wider than the
FCI's q_min/q_max (joint 1: ±2.9671 rad in the URDF, ±2.8973 rad in the FCI's table).

Joint limits are per joint, panda_joint1 … panda_joint7; Cartesian limits are on the
end effector's translation (m) and rotation (rad) as the magnitudes of its linear and angular
velocity, acceleration and jerk.
"""

from __future__ import annotations

import numpy as np

#: Joint velocity limits q̇_max (rad/s).
JOINT_VELOCITY = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
#: Joint acceleration limits q̈_max (rad/s²).
JOINT_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Joint jerk limits (rad/s³).
JOINT_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])

#: End-effector translation: velocity (m/s), acceleration (m/s²), jerk (m/s³).
TRANSLATION_VELOCITY = 1.7
TRANSLATION_ACCELERATION = 13.0
TRANSLATION_JERK = 6500.0

#: End-effector rotation: velocity (rad/s), acceleration (rad/s²), jerk (rad/s³).
ROTATION_VELOCITY = 2.5
ROTATION_ACCELERATION = 25.0
ROTATION_JERK = 12500.0

for _array in (JOINT_VELOCITY, JOINT_ACCELERATION, JOINT_JERK):
    _array.setflags(write=False)  # shared constants: no caller may change them
