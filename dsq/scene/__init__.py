"""Scenes: one depth frame of a table with several objects → each object's DSQs and grasps
(``python -m dsq scene``, docs/scene.md).

- :mod:`~dsq.scene.frame_io`: depth frames from 16-bit PNG, NPY, NPZ and organised PCD files;
- :mod:`~dsq.scene.calibration`: the camera's intrinsics (ROS CameraInfo, ROS
  camera_calibration, open3d) and its camera-to-robot pose;
- :mod:`~dsq.scene.segmentation`: back-projection, the table plane (seeded RANSAC) and one
  mask per object (connected components of the depth image above the table, cut at depth
  jumps and at concave creases);
- :mod:`~dsq.scene.creases`: the fold of the surface at every pixel, and the concave creases
  along which objects that touch are parted;
- :mod:`~dsq.scene.obstacles`: the DSQ planner's geometry with the rest of the scene as
  obstacles for the hand;
- :mod:`~dsq.scene.pipeline`: :func:`run_scene` and its :class:`SceneResult`;
- :mod:`~dsq.scene.report`: the scene JSON and the mesh of all estimates;
- :mod:`~dsq.scene.picture`: the depth frame with masks, estimates and best grasps drawn over it;
- :mod:`~dsq.scene.synthetic`: rendered tabletop frames with known answers, and mask IoU
  (the tests and ``benchmarks/scene.py``).
"""

from dsq.scene.pipeline import RankedGrasp, SceneObject, SceneResult, run_scene

__all__ = ["RankedGrasp", "SceneObject", "SceneResult", "run_scene"]
