"""Label-permutation-invariant segmentation loss and accuracy by Hungarian matching.

A segmentation network's output channels have no fixed meaning: for every sample the ground-
truth parts are matched one-to-one to output channels (scipy's ``linear_sum_assignment``),
then the loss is the cross-entropy against the matched labels.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment


def _match(cost: np.ndarray) -> np.ndarray:
    """For a cost (B, P, M) with P ≤ M, the channel (B, P) assigned to every ground-truth part."""
    assignment = np.zeros(cost.shape[:2], dtype=np.int64)
    for i, c in enumerate(cost):
        rows, cols = linear_sum_assignment(c)
        assignment[i, rows] = cols
    return assignment


def _one_hot(labels: torch.Tensor, parts: int) -> torch.Tensor:
    return F.one_hot(labels.long(), parts).to(torch.float32)


def matched_targets(log_probs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Ground-truth ``labels`` (B, N) re-indexed to the output channels of ``log_probs``
    (B, N, M) that minimise the cross-entropy; returns (B, N) int64."""
    m = log_probs.shape[-1]
    onehot = _one_hot(labels, m)  # (B, N, M) with ground-truth parts < M
    cost = -(onehot.transpose(1, 2) @ log_probs.detach().float())  # (B, P=M, M)
    assignment = torch.as_tensor(_match(cost.cpu().numpy()), device=labels.device)
    return assignment.gather(1, labels.long())


def matched_cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean per-point cross-entropy after Hungarian matching: ``logits`` (B, N, M),
    ``labels`` (B, N) part indices < M. Invariant to any permutation of the labels."""
    log_probs = F.log_softmax(logits, dim=-1)
    targets = matched_targets(log_probs, labels)
    return F.nll_loss(log_probs.reshape(-1, log_probs.shape[-1]), targets.reshape(-1))


def matched_accuracy(predicted: torch.Tensor, labels: torch.Tensor, parts: int) -> torch.Tensor:
    """Per-sample point accuracy (B,) after matching predicted labels (B, N) to ground-truth
    labels (B, N) one-to-one so as to maximise the number of agreeing points."""
    overlap = _one_hot(labels, parts).transpose(1, 2) @ _one_hot(predicted, parts)  # (B, P, M)
    assignment = torch.as_tensor(_match(-overlap.cpu().numpy()), device=labels.device)
    agree = overlap.gather(2, assignment.unsqueeze(-1)).squeeze(-1).sum(-1)
    return agree / labels.shape[1]
