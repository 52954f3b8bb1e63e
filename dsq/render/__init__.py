"""Stage ``render``: off-screen multi-view depth rendering into labelled partial point clouds.

Modules: ``camera`` (intrinsics, view directions, look-at poses), ``noise`` (depth-noise
model), ``settings`` (the stage's params as one object), ``raycast`` (casting one object's views with open3d), ``store`` (the Parquet view
files and their reader, :func:`dsq.render.store.read_views`; no open3d import), ``views``
(the per-object and stage driver).
"""
