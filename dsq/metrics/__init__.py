"""Shape metrics, below the estimators and training: ``iou`` (voxel IoU of DSQ unions and
meshes, and mesh occupancy)."""
