"""Point clouds: reading and checking users' files (:mod:`dsq.cloud.io`; a PLY's vertices with
numpy in :mod:`dsq.cloud.ply`), the sensor's viewpoint
(:mod:`dsq.cloud.viewpoint`), and rigid transforms and the canonical PCA frame
(:mod:`dsq.cloud.frames`). Nothing here imports torch, open3d or trimesh at import time."""
