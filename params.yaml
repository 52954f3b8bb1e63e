# Profile small (the default): the whole pipeline on 2 CPU cores in under 45 minutes.
# params.yaml is a copy of one profile; switch with  python -m dsq.profile use tiny|small|paper
profile: small
seed: 0

synth:
  classes: [box, cylinder, ellipsoid, cone, truncated_cone, truncated_torus,
            bottle, mug, screwdriver, padlock, hammer, dumbbell]
  objects_per_class: 40
  splits: {train: 0.7, val: 0.15, test: 0.15}
  max_regenerations: 10
  circle_segments: 48

render:
  views: 16
  distance: 0.6
  camera: {width: 640, height: 576, fx: 504.0, fy: 504.0, cx: 319.5, cy: 287.5}
  noise_scale: 1.0
  min_points: 200
  workers: 2

shard:
  seg_points: 512
  fit_points: 256
  surface_points: 512
  composite_parts: false
  rows_per_shard: 2048
  upsample_noise: 0.0005
  fit_min_points: 50
  workers: 2

train_seg:
  max_parts: 4
  widths: [64, 64, 128]
  k: 16
  embedding: 256
  head: [128, 64]
  dropout: 0.3
  epochs: 12
  samples_per_epoch: 2000
  batch_size: 16
  lr: 0.002
  weight_decay: 0.0001
  augment_scale: 0.1
  augment_jitter: 0.001
  device: auto

train_fit:
  widths: [64, 64, 128]
  k: 16
  embedding: 256
  head: [256, 128]
  epochs: 18
  samples_per_epoch: 0
  batch_size: 32
  lr: 0.001
  weight_decay: 0.0
  z_weight: 0.1
  relative_loss: true
  balance: true
  networks: one
  augment_scale: 0.2
  val_iou_resolution: 24
  device: auto


# The completion network (dsq/completion): views of pybullet_data's random_urdfs 100-999 (the
# first `urdfs`; 000-099 are reserved for evaluation) and of synth's train-split objects, `views`
# each (free pose and on the table, alternately); `points` per view, `queries` labelled queries
# per view of which `batch_queries` per step; epochs of `steps_per_epoch` Adam steps; at most
# `max_objects` of synth's train-split objects; the decoder reads each query's distances to its
# `local_k` nearest visible points (0: the shape code alone).
train_complete:
  urdfs: 900
  max_objects: 100000  # all of them
  views: 8
  points: 256
  queries: 2048
  batch_size: 16
  batch_queries: 512
  epochs: 12
  steps_per_epoch: 400
  lr: 0.001
  point_width: 128
  code: 256
  width: 128
  blocks: 4
  local_k: 8
  workers: 2

# Where evaluate and grasp run their jobs (evaluate.workers / grasp.workers at a time): local
# (spawned processes here) or ray (Ray tasks; pip install -e ".[cluster]"). address: a Ray
# cluster's, "" for $RAY_ADDRESS, else a local Ray instance. Results are the same either way.
cluster:
  backend: local
  address: ""

# How the methods estimate shapes (dsq/methods.py, dsq/estimate/methods.py): the same settings in
# evaluate and in the grasp trials. upsample_noise (m): jitter of the points a resampling duplicates.
estimate:
  upsample_noise: 0.0005
  optim: {starts: 6, iterations: 250, lr: 0.02, points: 256}
  refine: {steps: 30, lr: 0.005}
  visibility: {steps: 14, lr: 0.014, optim_iterations: 250}
  icp: {values: 5, refine_top: 32, points: 256, template_points: 2000, max_distance: 0.1,
        fitness_distance: 0.03, iterations: 30}

evaluate:
  views_per_object: 3
  iou_resolution: 64
  # Primitive samples fitted as one torch batch by the whole-cloud optimisation.
  optim_batch: 32
  workers: 2
  # Out-of-distribution tables (free pose, tabletop): views of each of the 40 external meshes.
  external: {views_per_mesh: 3}

grasp:
  objects: [snack_box, cube, spam, pringles, baseball, tennis_ball, apple, bottle, screwdriver, hammer, dumbbell,
            banana, mug, padlock]
  trials_per_object: 10
  # Distinct YCB-sized instances of each object, drawn at trial time (trial k uses k mod n).
  instances_per_object: 3
  # dsqnet_vis: the project's estimate (seg. + SDSFN + visibility); seg_optim: seg. + gradient-descent
  # fit per segment; obb, hull: baselines on the observed points; raw: a diagnostic (dsq/methods.py).
  methods: [dsqnet_vis, gt, seg_optim, obb, hull, raw]
  camera: fixed
  workers: 2
  grasp_samples: 300
  max_attempts: 12
  # Density (kg/m³) of a mesh without a known mass; the Table 4.3 objects have YCB masses.
  density: 500.0
  log_rate: 25.0
  # The planners' ranking (docs/grasping.md, "Ranking by weight"): top_down (the thesis's),
  # weight_aware (the gravity torque against the pads' torsional capacity, the centre of
  # mass's lever, per-part sample floors) or torque_only; chosen by benchmarks/grasp_ranking.py
  # on instances and placements of another seed than the stage's.
  ranking: weight_aware
  # How far (mm) a grasp may back off along its approach when its fingertips would reach into
  # the table, the contacts still on the finger pads (docs/grasping.md, "Standoff"): a quarter
  # of the 17.5 mm pad; 0 is the thesis's planner. Chosen by benchmarks/grasp_ranking.py
  # (--standoffs) on instances and placements of another seed than the stage's.
  standoff_mm: 4.375
  # The DSQ planner keeps the points an estimate was made from out of the hand (deeper than
  # the 2 mm sensor tolerance), so that fingers never close through a seen face the estimate
  # falls short of; never for gt. Chosen by benchmarks/grasp_ranking.py (--observed) on seed 101.
  observed_points: true
  # Trial sets of meshes no one here made: {builtin: household} (shipped with pybullet_data)
  # or your own, {folder: path/to/meshes, scale: 0.001} (OBJ/STL/PLY).
  mesh_sets: [{builtin: household}]
  # The physics sensitivity table (REPORT): these methods' first trials_per_object placements of
  # every Table 4.3 object rerun with one finger constant changed at a time (the defaults stay
  # the sourced ones, dsq/sim/physics.py); trials_per_object 0: no table.
  sensitivity:
    methods: [gt]
    trials_per_object: 5
    finger_friction: [0.8, 1.0]
    pad_radius_mm: [5.0, 10.0]

# The clear-the-table benchmark (VGN's protocol, docs/clear_table.md): `scenes` seeded scenes per
# layout of `objects` objects drawn from `sets` (thesis: the Table 4.3 objects, `instances` YCB-sized
# instances each; household: the household meshes); every method clears every scene round by round
# (one depth image, its best reachable grasp of the first `max_attempts`, `grasp_samples` per object)
# until the table is clear, `max_failures` failed grasps in a row, a round without a grasp
# (VGN's rule) or `max_rounds` rounds.
clear_table:
  layouts: [packed, pile]
  scenes: 20
  # dsqnet_vis (the project's; the issue's sdsfn) is paired against each of the others.
  methods: [dsqnet_vis, gt, hull, obb]
  objects: 5
  sets: [thesis, household]
  instances: 3
  grasp_samples: 300
  max_attempts: 12
  max_rounds: 10
  max_failures: 2
  workers: 2
  # The planners' ranking: top_down (the library's); chosen by benchmarks.clear_table --ranking on
  # the scenes of seeds 101 and 202, not the stage's (docs/clear_table.md, "The ranking").
  ranking: top_down

report:
  # Samples per class in the galleries of the evaluation's estimates.
  gallery_per_class: 1
