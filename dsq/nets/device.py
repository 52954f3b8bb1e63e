"""The torch device that training and inference run on."""

from __future__ import annotations

import torch

from dsq.errors import DsqError


class DeviceError(DsqError):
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
