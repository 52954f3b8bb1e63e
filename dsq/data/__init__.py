"""Datasets (stage ``shard``): ``settings`` (the stage's typed settings), ``resample``
(fixed-size voxel resampling of a cloud), ``samples`` (one view → the canonicalised
segmentation and fitting samples), ``schema`` (the Parquet shard schema and its readers) and
``sharding`` (the stage driver)."""
