"""Evaluation of shape estimates (stage ``evaluate``): ``samples`` (the test samples),
``evaluation`` (every registry method on every sample, the stage driver), ``external`` (the
meshes no one here made and their naive completions) and ``tables`` (predictions and summary
tables). The metric is :mod:`dsq.metrics`; the figures are the report stage's."""
