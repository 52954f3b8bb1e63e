"""Point clouds: reading and checking users' files (:mod:`dsq.cloud.io`), the sensor's
viewpoint (:mod:`dsq.cloud.viewpoint`), and rigid transforms and the canonical PCA frame
(:mod:`dsq.cloud.frames`). Nothing here imports torch or open3d at import time."""
