"""Training (stages ``train_seg`` and ``train_fit``): ``settings`` (the stages' typed
settings), ``runtime`` (threads and seeds), ``datasets`` (shards → tensors, batching), ``loop``
(the resumable epoch loop and curves), ``distributed`` (data-parallel training under
torchrun), ``segmentation`` and ``fitting`` (the two stage drivers)."""
