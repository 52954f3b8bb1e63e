"""Statistics of the pick-and-place trials: Wilson intervals of success rates and McNemar's
exact test of two methods on paired trials.

Every method meets the same placements (the same object instance, pose and seed), so two
methods' outcomes are paired per placement. McNemar's exact test looks only at the discordant
pairs: b placements where the first method succeeded and the second failed, c the reverse.
Under the null hypothesis that both methods succeed equally often, b ~ Binomial(b + c, ½),
and the two-sided exact p-value is

    p = min(1, 2 · Σ_{i ≤ min(b, c)} C(b + c, i) / 2^(b + c)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

__all__ = ["PairedComparison", "mcnemar_exact", "paired_comparison", "wilson_interval"]


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a success rate: (low, high) in [0, 1]."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    # The interval always holds p; rounding can put an end a hair past it when p is 0 or 1.
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts ``b`` and ``c`` (1.0 when
    there are none)."""
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1))
    return min(1.0, 2.0 * tail / 2.0**n)


@dataclass(frozen=True)
class PairedComparison:
    """``method`` against ``other`` on ``pairs`` shared placements: ``only_method`` (b)
    placements where only ``method`` succeeded, ``only_other`` (c) where only ``other`` did,
    and McNemar's exact two-sided ``p``."""

    method: str
    other: str
    pairs: int
    only_method: int
    only_other: int
    p: float

    def to_json(self) -> dict[str, Any]:
        return {"method": self.method, "other": self.other, "pairs": self.pairs, "only_method": self.only_method,
                "only_other": self.only_other, "p": self.p}


def _outcomes(rows: Sequence[dict[str, Any]], method: str) -> dict[tuple, bool]:
    """Success by placement (set, object, seed) of ``method``'s rows."""
    return {(r["set"], r["object"], r["seed"]): bool(r["success"]) for r in rows if r["method"] == method}


def paired_comparison(rows: Sequence[dict[str, Any]], method: str, other: str) -> PairedComparison:
    """McNemar's exact test of ``method`` against ``other`` over the placements both ran
    (trial rows with ``set, object, seed, method, success``)."""
    a, b = _outcomes(rows, method), _outcomes(rows, other)
    shared = sorted(set(a) & set(b))
    only_a = sum(a[k] and not b[k] for k in shared)
    only_b = sum(b[k] and not a[k] for k in shared)
    return PairedComparison(method, other, len(shared), only_a, only_b, mcnemar_exact(only_a, only_b))
