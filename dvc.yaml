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
      - dsq/objects/mesh_io.py
      - dsq/config.py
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
      - dsq/shape
      - dsq/render/store.py
      - dsq/config.py
      - dsq/atomic.py
      - dsq/seeding.py
      - data/objects
      - data/views
    params:
      - seed
      - shard
    outs:
      - data/shards
