"""Per-class train/val/test split of object instances (never of views).

Counts: largest-remainder rounding of ``n × fraction`` (ties go to the earlier split in
train, val, test order); then, when n >= number of splits with a positive fraction, every
such split is raised to at least one object by taking one from the currently largest split.
Assignment: a seeded permutation of the object indices, cut into consecutive runs.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

SPLIT_NAMES: tuple[str, ...] = ("train", "val", "test")


def split_counts(n: int, fractions: Mapping[str, float]) -> dict[str, int]:
    """Objects per split for ``n`` objects; the counts sum to ``n``."""
    names = list(SPLIT_NAMES)
    exact = np.array([n * float(fractions[s]) for s in names])
    counts = np.floor(exact + 1e-9).astype(int)
    remainder = exact - counts
    order = sorted(range(len(names)), key=lambda i: (-remainder[i], i))  # stable on ties
    for i in order[: max(0, n - int(counts.sum()))]:
        counts[i] += 1
    positive = [i for i, s in enumerate(names) if fractions[s] > 0]
    if n >= len(positive):
        for i in positive:
            if counts[i] == 0:
                counts[int(np.argmax(counts))] -= 1
                counts[i] = 1
    return {s: int(c) for s, c in zip(names, counts)}


def assign_splits(n: int, fractions: Mapping[str, float], rng: np.random.Generator) -> list[str]:
    """The split name of each object index 0 … n−1 (list of length n)."""
    counts = split_counts(n, fractions)
    order = rng.permutation(n)
    labels = np.repeat(np.array(SPLIT_NAMES), [counts[s] for s in SPLIT_NAMES])
    out = np.empty(n, dtype=object)
    out[order] = labels
    return [str(s) for s in out]
