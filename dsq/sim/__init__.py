"""The simulator: the Franka Panda in MuJoCo, its scenes and its sensor (docs/simulation.md).

Modules: ``physics`` (the grip force and friction constants, each with its source), ``panda``
(the robot from pybullet's URDF, actuators, gripper frame), ``collision`` (DSQ parts or a
mesh → convex collision pieces and volume), ``scene`` (table, bin, object, cameras; object
pose and settling), ``ik`` (mink inverse kinematics of the gripper frame), ``motion``
(joint-space moves and gripper commands through the servos) and ``perception`` (depth
rendering of the live scene, table removal). The pick-and-place benchmark built on it is
:mod:`dsq.trials`.
"""
