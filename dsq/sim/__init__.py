"""Simulation of the grasping trials: the Franka Panda in MuJoCo and its scenes (docs/simulation.md).

Modules: ``panda`` (the robot from pybullet's URDF, actuators, gripper frame), ``collision``
(DSQ parts or a user's mesh → convex collision pieces and volume), ``scene`` (table, bin,
object, cameras; object pose and settling), ``ik`` (mink inverse kinematics of the gripper
frame), ``motion`` (joint-space moves and gripper commands through the servos),
``perception`` (depth rendering of the live scene, table removal), ``trial_objects`` (the
Table 4.3 objects and users' mesh sets), ``trial`` (one pick-and-place trial), ``trial_log``
(MCAP trial logs and their reader), ``grasp_stage`` (the stage driver) and ``grasp_figures``
(its figures).
"""
