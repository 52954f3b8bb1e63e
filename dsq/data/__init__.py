"""Datasets: canonical frames, fixed-size resampling and the Parquet shards (stage ``shard``)."""
