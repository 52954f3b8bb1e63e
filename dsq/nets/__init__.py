"""Point-cloud networks: the DGCNN backbone, the segmentation network and SDSFN."""
