"""The pick-and-place benchmark on the simulator (:mod:`dsq.sim`), stage ``grasp`` (the
thesis's Table 4.3; docs/trials.md).

Modules: ``ycb`` (the real objects' sizes and masses), ``trial_objects`` (the Table 4.3
objects drawn at YCB sizes, users' mesh sets), ``household`` (the shipped household meshes,
repaired in code), ``release`` (the release over the bin, planned from what the robot knows),
``trial`` (one pick-and-place trial and its failure stages), ``trial_stats`` (Wilson
intervals, McNemar's exact test), ``engine_agreement`` (each closed grasp replayed in Bullet, the engines' agreement),
``sensitivity`` (the physics sweep: one finger constant
changed at a time, paired with the defaults) and ``grasp_stage`` (the stage driver: trials × methods over
workers, the tables). The trial logs' format is :mod:`dsq.trial_log`; the figures and the
REPORT.md section are the report stage's (:mod:`dsq.report`).
"""
