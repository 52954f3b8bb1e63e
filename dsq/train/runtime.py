"""Device, threads and seeding for training and inference."""

from __future__ import annotations

import os
import random

import numpy as np
import torch


class DeviceError(ValueError):
    """A device was asked for that this machine's torch cannot use; one line."""


def select_device(preference: str = "auto") -> torch.device:
    """``auto`` → CUDA when present, else CPU; ``cpu`` / ``cuda`` force one (:class:`DeviceError`
    when CUDA is asked for and this torch has none)."""
    if preference == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if preference == "cuda" and not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}, but no GPU is visible"
        raise DeviceError(f"device 'cuda' asked for, but this torch {torch.__version__} is {build}; use 'cpu' or 'auto'")
    return torch.device(preference)


def configure_threads() -> int:
    """Use every core the process may run on for intra-op parallelism; returns the count."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        cores = os.cpu_count() or 1
    torch.set_num_threads(cores)
    return cores


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CPU and CUDA) global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
