"""Training of the segmentation network and SDSFN (stages ``train_seg`` and ``train_fit``)."""
