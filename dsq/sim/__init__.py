"""The simulator: the Franka Panda in MuJoCo, its scenes and its sensor (docs/simulation.md).

Modules: ``physics`` (the grip force and friction constants, each with its source), ``panda``
(the robot from pybullet's URDF, actuators, gripper frame), ``collision`` (DSQ parts or a
mesh → convex collision pieces and volume), ``scene`` (table, bin, object, cameras; object
pose and settling), ``ik`` (mink inverse kinematics of the gripper frame), ``limits`` (the
Panda's published joint and Cartesian motion limits, with their source), ``motion``
(joint-space moves and gripper commands through the servos), ``perception`` (depth
rendering of the live scene, table removal) and ``bullet_replay`` (an executed grasp replayed
in Bullet, the second engine that checks MuJoCo's outcomes). The pick-and-place benchmark built on it is
:mod:`dsq.trials`.
"""
