"""Class-agnostic shape completion of one partial view: an occupancy network
(:mod:`~dsq.completion.net`) trained on meshes of every kind, queried in a frame of the view
(:mod:`~dsq.completion.frame`).

Stage ``train_complete`` (:mod:`~dsq.completion.training`) trains it on meshes evaluation never
sees (:mod:`~dsq.completion.meshes`, :mod:`~dsq.completion.data`);
:mod:`~dsq.completion.completer` completes a cloud with it, carved by the view's free space
(:mod:`~dsq.completion.carving`). The package root imports only what training needs, so that
the stage's dependencies stay the training code (dvc.yaml).
"""

from dsq.completion.frame import ViewFrame, view_frame
from dsq.completion.meshes import TRAINING_URDFS, EvaluationMeshError
from dsq.completion.net import CompletionNet

__all__ = ["CompletionNet", "EvaluationMeshError", "TRAINING_URDFS", "ViewFrame", "view_frame"]
