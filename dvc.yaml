# The pipeline. Each stage is `python -m stages.<name>`, reads its own params section and
# writes only its declared outputs. Switch profile with `python -m dsq.profile use <name>`.
stages:
  synth:
    cmd: python -m stages.synth
    deps:
      - stages/synth.py
      - dsq/objects
      - dsq/shape
      - dsq/config.py
      - dsq/params_schema.py
      - dsq/atomic.py
      - dsq/seeding.py
    params:
      - seed
      - synth
    outs:
      - data/objects

  render:
    cmd: python -m stages.render
    deps:
      - stages/render.py
      - dsq/render
      - dsq/workers.py
      - dsq/objects/mesh_io.py
      - dsq/config.py
      - dsq/params_schema.py
      - dsq/atomic.py
      - dsq/seeding.py
      - data/objects
    params:
      - seed
      - render
    outs:
      - data/views

  shard:
    cmd: python -m stages.shard
    deps:
      - stages/shard.py
      - dsq/data
      - dsq/workers.py
      - dsq/shape
      - dsq/render/store.py
      - dsq/config.py
      - dsq/params_schema.py
      - dsq/atomic.py
      - dsq/seeding.py
      - data/objects
      - data/views
    params:
      - seed
      - shard
    outs:
      - data/shards

  train_seg:
    cmd: python -m stages.train_seg
    deps:
      - stages/train_seg.py
      - dsq/nets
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
    cmd: python -m stages.train_fit
    deps:
      - stages/train_fit.py
      - dsq/nets
      - dsq/train
      - dsq/eval/iou.py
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

  evaluate:
    cmd: python -m stages.evaluate
    deps:
      - stages/evaluate.py
      - dsq/eval
      - dsq/render
      - dsq/nets
      - dsq/recognition.py
      - dsq/visibility.py
      - dsq/hypotheses.py
      - dsq/viewpoint.py
      - dsq/hardware.py
      - references/thesis.yaml
      - data/objects
      - data/views
      - data/models/seg.pt
      - data/models/fit.pt
    params:
      - seed
      - synth.classes
      - render
      - evaluate
    outs:
      - reports/eval/predictions.parquet
      - reports/eval/primitives.csv
      - reports/eval/objects.csv
      - reports/eval/external.csv
      - reports/eval/figures
    metrics:
      - reports/eval/metrics.json:
          cache: false

  grasp:
    cmd: python -m stages.grasp
    deps:
      - stages/grasp.py
      - dsq/sim
      - dsq/grasp
      - dsq/nets
      - dsq/recognition.py
      - dsq/visibility.py
      - dsq/hypotheses.py
      - dsq/viewpoint.py
      - dsq/render
      - dsq/eval/optimisation.py
      - data/objects
      - data/models/seg.pt
      - data/models/fit.pt
    params:
      - seed
      - render
      - grasp
    outs:
      - reports/grasp/trials.parquet
      - reports/grasp/summary.csv
      - reports/grasp/failures.csv
      - reports/grasp/success.png
      - reports/grasp/logs
    metrics:
      - reports/grasp/metrics.json:
          cache: false

  report:
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - dsq/reporting.py
      - dsq/eval/thesis.py
      - references/thesis.yaml
      - reports/train/seg_metrics.json
      - reports/train/fit_metrics.json
      - reports/eval/metrics.json
      - reports/eval/primitives.csv
      - reports/eval/objects.csv
      - reports/eval/external.csv
      - reports/eval/figures
      - reports/grasp/metrics.json
      - reports/grasp/summary.csv
      - reports/grasp/failures.csv
      - reports/grasp/success.png
    params:
      - profile
      - seed
    outs:
      - reports/REPORT.md
    metrics:
      - reports/metrics.json:
          cache: false
