"""dsq: grasping unseen objects from one partial point cloud with deformable superquadrics."""

__version__ = "0.1.0"
