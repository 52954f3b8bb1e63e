"""Evaluation of shape estimates: the voxel IoU metric (:mod:`dsq.eval.iou`)."""
