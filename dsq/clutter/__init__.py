"""The clear-the-table benchmark: VGN's protocol (Breyer et al., CoRL 2020) on the project's
simulator — packed and pile scenes of several objects, cleared round by round with one depth
image, one grasp and one removal per round (docs/clear_table.md); DVC stage ``clear_table``,
and ``benchmarks/clear_table.py`` from the command line.

Modules: ``scene`` (a MuJoCo scene of several free objects on the trials' table, parking of
objects that are off the table, snapshots, the cropped depth image), ``layouts`` (the seeded
packed and pile placements, the upright pose), ``planning`` (each method's scene-wide ranked
grasps on one image: ``run_scene`` for dsqnet_vis, the hull and box baselines on segmented
points, the truth, all with the other objects as obstacles), ``rounds`` (the clear-the-table
loop of one scene and method, its execution and its records), ``stats`` (success rates,
percent cleared, Wilson intervals, paired tests over the same scenes), ``runner`` (the
settings, scenes × methods over workers, object draws, one MCAP log per scene and method) and
``stage`` (the stage's driver: the measurement, its metrics and files).
"""
