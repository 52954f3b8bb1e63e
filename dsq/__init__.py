"""dsq: grasping unseen objects from one partial point cloud with deformable superquadrics."""

from dsq.dispatch import pin_cpu_dispatch

__version__ = "0.1.0"

# Before numpy or torch is imported: the same kernels on every processor (dsq/dispatch.py).
pin_cpu_dispatch()
