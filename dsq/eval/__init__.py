"""Evaluation of shape estimates (stage ``evaluate``): ``samples`` (the test samples),
``evaluation`` (every registry method on every sample, the stage driver), ``external`` (the
meshes no one here made, their free-pose and tabletop views and naive completions),
``ceiling`` (the true hull carved by a view's free space) and ``tables`` (predictions, summary
tables, the paired comparison with the best naive completion). The metric is :mod:`dsq.metrics`; the figures are the report stage's."""
