"""Point-cloud networks, owned here and imported by training and inference alike: ``knn``
and ``dgcnn`` (the DGCNN backbone), ``segmentation`` (the part-segmentation network),
``matching`` (its permutation-invariant loss), ``sdsfn`` (the DSQ fitting network and its
bounded parameterisation), ``rotation`` (6-D rotations), ``fit_loss`` (SDSFN's loss),
``device`` (the torch device) and ``model_file`` (model files: tensors and plain values only)."""
