"""Deterministic random generators keyed by the params seed and a stable path of names."""

from __future__ import annotations

import zlib

import numpy as np


def _key(part: int | str) -> int:
    if isinstance(part, str):
        return zlib.crc32(part.encode("utf-8"))
    return int(part)


def rng_for(seed: int, *keys: int | str) -> np.random.Generator:
    """A generator that depends only on ``seed`` and ``keys`` (strings hashed stably).

    Used so that, e.g., object 17 of class ``mug`` gets the same draws whatever other objects
    or worker processes exist.
    """
    return np.random.default_rng(np.random.SeedSequence([int(seed), *(_key(k) for k in keys)]))
