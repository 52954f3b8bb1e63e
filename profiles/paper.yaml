# Profile paper: the thesis's scale (12 classes x 100 objects, 16 views, 3000 / 1500 points).
# params.yaml is a copy of one profile; switch with  python -m dsq.profile use tiny|small|paper
profile: paper
seed: 0

synth:
  classes: [box, cylinder, ellipsoid, cone, truncated_cone, truncated_torus,
            bottle, mug, screwdriver, padlock, hammer, dumbbell]
  objects_per_class: 100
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
  seg_points: 3000
  fit_points: 1500
  surface_points: 1500
  composite_parts: true
  rows_per_shard: 1024
  upsample_noise: 0.0005
  fit_min_points: 50
  workers: 2

train_seg:
  max_parts: 4
  widths: [64, 64, 128, 256]
  k: 20
  embedding: 1024
  head: [256, 128]
  dropout: 0.5
  epochs: 100
  samples_per_epoch: 0
  batch_size: 16
  lr: 0.001
  weight_decay: 0.0001
  augment_scale: 0.1
  augment_jitter: 0.001
  device: auto

train_fit:
  widths: [64, 64, 128, 256]
  k: 20
  embedding: 1024
  head: [512, 256]
  epochs: 100
  samples_per_epoch: 0
  batch_size: 32
  lr: 0.001
  weight_decay: 0.0
  z_weight: 0.1
  relative_loss: true
  balance: true
  networks: one
  augment_scale: 0.2
  val_iou_resolution: 32
  device: auto


# The completion network (dsq/completion): every training mesh, 16 views each.
train_complete:
  urdfs: 900
  max_objects: 100000  # all of them
  views: 16
  points: 1024
  queries: 4096
  batch_size: 32
  batch_queries: 1024
  epochs: 40
  steps_per_epoch: 1000
  lr: 0.001
  point_width: 256
  code: 512
  width: 256
  blocks: 5
  local_k: 8
  workers: 16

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
  optim: {starts: 6, iterations: 400, lr: 0.02, points: 512}
  refine: {steps: 30, lr: 0.005}
  visibility: {steps: 14, lr: 0.014, optim_iterations: 400}
  icp: {values: 5, refine_top: 64, points: 512, template_points: 3000, max_distance: 0.1,
        fitness_distance: 0.03, iterations: 30}

evaluate:
  views_per_object: 3
  iou_resolution: 64
  # Primitive samples fitted as one torch batch by the whole-cloud optimisation.
  optim_batch: 32
  workers: 2
  # Out-of-distribution tables (free pose, tabletop): views of each of the 40 external meshes.
  external: {views_per_mesh: 5}

grasp:
  objects: [snack_box, cube, spam, pringles, baseball, tennis_ball, apple, bottle, screwdriver, hammer, dumbbell,
            banana, mug, padlock]
  trials_per_object: 20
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
  scenes: 50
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
