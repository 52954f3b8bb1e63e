"""Evaluation of shape estimates (stage ``evaluate``): ``iou`` (the voxel IoU metric),
``samples`` (the test samples), ``evaluation`` (every estimator on every sample, the stage
driver), ``external`` (the meshes no one here made), ``tables`` (predictions and summary
tables), ``figures`` (IoU bars and galleries) and ``thesis`` (the thesis's figures)."""
