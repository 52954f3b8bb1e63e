"""The handful of array operations the shape maths needs, for numpy and for torch.

The DSQ formulas are written once against this small namespace, so the numpy and the torch
(differentiable, batched) versions are the same code and cannot drift apart.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np


class NumpyOps:
    """numpy implementations (float64 by default)."""

    abs = staticmethod(np.abs)
    log = staticmethod(np.log)
    exp = staticmethod(np.exp)
    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sign = staticmethod(np.sign)
    atan2 = staticmethod(np.arctan2)
    logaddexp = staticmethod(np.logaddexp)
    where = staticmethod(np.where)
    cross = staticmethod(np.cross)

    @staticmethod
    def clamp_min(x: Any, lo: float) -> Any:
        return np.maximum(x, lo)

    @staticmethod
    def stack(xs: list[Any], axis: int = -1) -> Any:
        return np.stack(np.broadcast_arrays(*xs), axis=axis)

    @staticmethod
    def sinc(x: Any) -> Any:
        """Unnormalised sinc, sin(x)/x."""
        return np.sinc(x / math.pi)


@functools.cache
def torch_ops() -> type:
    """The torch namespace; torch is imported on first use so numpy-only stages start fast."""
    import torch

    class TorchOps:
        """torch implementations; every op has finite gradients where it is used."""

        abs = staticmethod(torch.abs)
        log = staticmethod(torch.log)
        exp = staticmethod(torch.exp)
        sqrt = staticmethod(torch.sqrt)
        sin = staticmethod(torch.sin)
        cos = staticmethod(torch.cos)
        sign = staticmethod(torch.sign)
        atan2 = staticmethod(torch.atan2)
        logaddexp = staticmethod(torch.logaddexp)
        where = staticmethod(torch.where)

        @staticmethod
        def cross(a: Any, b: Any) -> Any:
            a, b = torch.broadcast_tensors(a, b)
            return torch.linalg.cross(a, b, dim=-1)

        @staticmethod
        def clamp_min(x: Any, lo: float) -> Any:
            return torch.clamp_min(x, lo)

        @staticmethod
        def stack(xs: list[Any], axis: int = -1) -> Any:
            return torch.stack(torch.broadcast_tensors(*xs), dim=axis)

        @staticmethod
        def sinc(x: Any) -> Any:
            return torch.sinc(x / math.pi)

    return TorchOps


def ops_for(x: Any) -> type:
    """The namespace matching the array type of ``x`` (numpy array or torch tensor)."""
    return torch_ops() if type(x).__module__.startswith("torch") else NumpyOps


def param(params: Any, index: int) -> Any:
    """Component ``index`` of ``params`` (*batch, 8) shaped (*batch, 1) to broadcast over points."""
    return params[..., index, None]
