"""Antipodal grasp planning on a union of DSQs (thesis §3.2) and its baselines, see docs/grasping.md.

- :mod:`dsq.grasp.intersect`: line/surface intersections by safeguarded Newton;
- :mod:`dsq.grasp.frames`: the DESIGN.md §6 gripper frame from a contact pair;
- :mod:`dsq.grasp.antipodal`: surface samples → antipodal pairs → gripper candidates;
- :mod:`dsq.grasp.hand`: the Panda hand (pybullet's URDF and meshes) and its collision tests;
- :mod:`dsq.grasp.hand_points`: which gripper poses put an observed point inside the hand;
- :mod:`dsq.grasp.mass`: the estimated solids (volume, centre of mass) the weight-aware ranking uses;
- :mod:`dsq.grasp.planner`: :class:`PlannerSettings`, the scores (rankings) and :func:`~dsq.grasp.planner.plan`,
  the skeleton every planner runs with its :class:`~dsq.grasp.planner.PlannerGeometry`;
- :mod:`dsq.grasp.selection`: :func:`plan_grasps`, the DSQ planner;
- :mod:`dsq.grasp.obb`: the bounding-box baseline (the observed points' gravity-aligned box);
- :mod:`dsq.grasp.hull`: the visible-hull baseline (the antipodal planner on the points' hull);
- :mod:`dsq.grasp.raw`: the raw-points diagnostic planner.
"""

from dsq.grasp.antipodal import AntipodalPairs, GraspCandidates, grasp_candidates
from dsq.grasp.hand import ObjectCollider, PandaHand, load_panda_hand, table_collisions
from dsq.grasp.intersect import UnionHit, farthest_intersection, intersect_primitives
from dsq.grasp.mass import MassProperties
from dsq.grasp.planner import RANKINGS, Grasp, PlannerGeometry, PlannerSettings, Proposal, grasp_scores
from dsq.grasp.selection import plan_grasps

__all__ = [
    "RANKINGS",
    "AntipodalPairs",
    "Grasp",
    "GraspCandidates",
    "MassProperties",
    "ObjectCollider",
    "PandaHand",
    "PlannerGeometry",
    "PlannerSettings",
    "Proposal",
    "UnionHit",
    "farthest_intersection",
    "grasp_candidates",
    "grasp_scores",
    "intersect_primitives",
    "load_panda_hand",
    "plan_grasps",
    "table_collisions",
]
