# The pipeline. Each stage is `python -m stages.<name>` with every path it reads or writes on
# its command line, and lists as deps the code it runs: the project modules it imports,
# transitively (tests/test_dvc_deps.py checks both). Switch profile with
# `python -m dsq.profile use <name>`.
#
# Small results (metrics, summary tables, figures, REPORT.md) are `cache: false`: git holds
# them, so a clone shows the results and `dvc metrics diff` / `dvc plots diff` compare commits.
# Data, shards, models, prediction tables and trial logs stay in the DVC cache.
stages:
  synth:
    cmd: python -m stages.synth --params params.yaml --out data/objects
    deps:
      - stages/__init__.py
      - stages/synth.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/objects
      - dsq/shape
    params:
      - seed
      - synth
    outs:
      - data/objects

  render:
    cmd: python -m stages.render --params params.yaml --objects data/objects --out data/views
    deps:
      - stages/__init__.py
      - stages/render.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/objects
      - dsq/render
      - data/objects
    params:
      - seed
      - render
    outs:
      - data/views

  shard:
    cmd: python -m stages.shard --params params.yaml --objects data/objects --views data/views --out data/shards
    deps:
      - stages/__init__.py
      - stages/shard.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/cloud
      - dsq/data
      - dsq/objects
      - dsq/render
      - dsq/shape
      - data/objects
      - data/views
    params:
      - seed
      - shard
    outs:
      - data/shards

  train_seg:
    cmd: >-
      python -m stages.train_seg --params params.yaml --shards data/shards --model data/models/seg.pt
      --reports reports/train --checkpoints data/checkpoints
    deps:
      - stages/__init__.py
      - stages/train_seg.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/data
      - dsq/nets
      - dsq/shape
      - dsq/train
      - data/shards
    params:
      - seed
      - shard.seg_points
      - shard.upsample_noise
      - train_seg
    outs:
      - data/models/seg.pt
      - data/checkpoints/seg.pt:
          persist: true
          cache: false
    metrics:
      - reports/train/seg_metrics.json:
          cache: false
    plots:
      - reports/train/seg_curves.csv:
          x: epoch
          cache: false

  train_fit:
    cmd: >-
      python -m stages.train_fit --params params.yaml --shards data/shards --objects data/objects
      --model data/models/fit.pt --reports reports/train --checkpoints data/checkpoints/fit
    deps:
      - stages/__init__.py
      - stages/train_fit.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/cloud
      - dsq/data
      - dsq/metrics
      - dsq/nets
      - dsq/objects
      - dsq/shape
      - dsq/train
      - data/shards
      - data/objects
    params:
      - seed
      - shard.fit_points
      - shard.upsample_noise
      - train_fit
    outs:
      - data/models/fit.pt
      - data/checkpoints/fit:
          persist: true
          cache: false
    metrics:
      - reports/train/fit_metrics.json:
          cache: false
    plots:
      - reports/train/fit_curves.csv:
          x: epoch
          cache: false

  train_complete:
    cmd: >-
      python -m stages.train_complete --params params.yaml --objects data/objects
      --model data/models/complete.pt --reports reports/train --checkpoints data/checkpoints
    deps:
      - stages/__init__.py
      - stages/train_complete.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/body_union.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/view_protocols.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/data/__init__.py
      - dsq/data/schema.py
      - dsq/completion/__init__.py
      - dsq/completion/data.py
      - dsq/completion/frame.py
      - dsq/completion/meshes.py
      - dsq/completion/net.py
      - dsq/completion/training.py
      - dsq/estimate/__init__.py
      - dsq/estimate/table.py
      - dsq/metrics
      - dsq/nets
      - dsq/objects
      - dsq/render
      - dsq/shape
      - dsq/train
      - data/objects
    params:
      - seed
      - render
      - train_complete
    outs:
      - data/models/complete.pt
      - data/checkpoints/complete.pt:
          persist: true
          cache: false
    metrics:
      - reports/train/complete_metrics.json:
          cache: false
    plots:
      - reports/train/complete_curves.csv:
          x: epoch
          cache: false

  evaluate:
    cmd: >-
      python -m stages.evaluate --params params.yaml --objects data/objects --views data/views
      --models data/models --out reports/eval
    deps:
      - stages/__init__.py
      - stages/evaluate.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/body_union.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/environment.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/methods.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/tables.py
      - dsq/view_protocols.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/cloud
      - dsq/completion
      - dsq/data
      - dsq/estimate
      - dsq/eval
      - dsq/grasp
      - dsq/metrics
      - dsq/nets
      - dsq/objects
      - dsq/render
      - dsq/shape
      - data/objects
      - data/views
      - data/models/seg.pt
      - data/models/fit.pt
      - data/models/complete.pt
    params:
      - seed
      - synth.classes
      - render
      - estimate
      - evaluate
    outs:
      - reports/eval/predictions.parquet
      - reports/eval/primitives.csv:
          cache: false
      - reports/eval/objects.csv:
          cache: false
      - reports/eval/free_pose.csv:
          cache: false
      - reports/eval/tabletop.csv:
          cache: false
    metrics:
      - reports/eval/metrics.json:
          cache: false

  grasp:
    cmd: >-
      python -m stages.grasp --params params.yaml --models data/models --out reports/grasp
    deps:
      - stages/__init__.py
      - stages/grasp.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/environment.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/input_limits.py
      - dsq/methods.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/tables.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/cloud
      - dsq/data
      - dsq/estimate
      - dsq/grasp
      - dsq/nets
      - dsq/objects
      - dsq/render
      - dsq/shape
      - dsq/sim
      - dsq/trial_log
      - dsq/trials
      - data/models/seg.pt
      - data/models/fit.pt
    params:
      - seed
      - render
      - estimate
      - grasp
    outs:
      - reports/grasp/trials.parquet
      - reports/grasp/logs
      - reports/grasp/summary.csv:
          cache: false
      - reports/grasp/failures.csv:
          cache: false
      - reports/grasp/comparisons.csv:
          cache: false
      - reports/grasp/sensitivity.csv:
          cache: false
    metrics:
      - reports/grasp/metrics.json:
          cache: false

  clear_table:
    cmd: >-
      python -m stages.clear_table --params params.yaml --models data/models --out reports/clear_table
      --logs data/clear_table/logs
    deps:
      - stages/__init__.py
      - stages/clear_table.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/environment.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/input_limits.py
      - dsq/methods.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/tables.py
      - dsq/workers.py
      - dsq/workers_ray.py
      - dsq/cloud
      - dsq/clutter
      - dsq/data/__init__.py
      - dsq/data/resample.py
      - dsq/data/samples.py
      - dsq/data/settings.py
      - dsq/estimate/__init__.py
      - dsq/estimate/evidence.py
      - dsq/estimate/hypotheses.py
      - dsq/estimate/optimisation.py
      - dsq/estimate/recognition.py
      - dsq/estimate/table.py
      - dsq/estimate/visibility.py
      - dsq/grasp
      - dsq/nets/__init__.py
      - dsq/nets/device.py
      - dsq/nets/dgcnn.py
      - dsq/nets/fit_loss.py
      - dsq/nets/knn.py
      - dsq/nets/model_file.py
      - dsq/nets/rotation.py
      - dsq/nets/sdsfn.py
      - dsq/nets/segmentation.py
      - dsq/objects
      - dsq/render/__init__.py
      - dsq/render/camera.py
      - dsq/render/noise.py
      - dsq/render/raycast.py
      - dsq/render/settings.py
      - dsq/render/store.py
      - dsq/scene/__init__.py
      - dsq/scene/calibration.py
      - dsq/scene/creases.py
      - dsq/scene/frame_io.py
      - dsq/scene/obstacles.py
      - dsq/scene/pipeline.py
      - dsq/scene/segmentation.py
      - dsq/shape/__init__.py
      - dsq/shape/deformation.py
      - dsq/shape/implicit.py
      - dsq/shape/normals.py
      - dsq/shape/ops.py
      - dsq/shape/primitive.py
      - dsq/shape/surface.py
      - dsq/sim/__init__.py
      - dsq/sim/collision.py
      - dsq/sim/ik.py
      - dsq/sim/limits.py
      - dsq/sim/motion.py
      - dsq/sim/panda.py
      - dsq/sim/perception.py
      - dsq/sim/physics.py
      - dsq/sim/scene.py
      - dsq/trial_log
      - dsq/trials/__init__.py
      - dsq/trials/household.py
      - dsq/trials/release.py
      - dsq/trials/trial.py
      - dsq/trials/trial_objects.py
      - dsq/trials/trial_stats.py
      - dsq/trials/ycb.py
      - data/models/seg.pt
      - data/models/fit.pt
    params:
      - seed
      - clear_table
    outs:
      - reports/clear_table/rounds.parquet
      - data/clear_table/logs
      - reports/clear_table/summary.csv:
          cache: false
    metrics:
      - reports/clear_table/metrics.json:
          cache: false

  report:
    cmd: >-
      python -m stages.report --params params.yaml --reports reports --thesis references/thesis.yaml
      --objects data/objects --views data/views
    deps:
      - stages/__init__.py
      - stages/report.py
      - dsq/__init__.py
      - dsq/atomic.py
      - dsq/config.py
      - dsq/dispatch.py
      - dsq/environment.py
      - dsq/errors.py
      - dsq/fields.py
      - dsq/hardware.py
      - dsq/methods.py
      - dsq/params_schema.py
      - dsq/seeding.py
      - dsq/tables.py
      - dsq/visualise.py
      - dsq/grasp
      - dsq/objects
      - dsq/render
      - dsq/report
      - dsq/shape
      - dsq/trial_log
      - references/thesis.yaml
      - data/objects
      - data/views
      - reports/train/seg_metrics.json
      - reports/train/fit_metrics.json
      - reports/train/complete_metrics.json
      - reports/eval/metrics.json
      - reports/eval/predictions.parquet
      - reports/eval/primitives.csv
      - reports/eval/objects.csv
      - reports/eval/free_pose.csv
      - reports/eval/tabletop.csv
      - reports/grasp/metrics.json
      - reports/grasp/trials.parquet
      - reports/grasp/logs
      - reports/grasp/summary.csv
      - reports/grasp/failures.csv
      - reports/grasp/comparisons.csv
      - reports/grasp/sensitivity.csv
      - reports/clear_table/metrics.json
    params:
      - profile
      - seed
      - report
    outs:
      - reports/REPORT.md:
          cache: false
      - reports/figures:
          cache: false
    metrics:
      - reports/metrics.json:
          cache: false
