"""McNemar's exact test and the Wilson interval against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsq.trials.trial_stats import mcnemar_exact, paired_comparison, wilson_interval


def test_mcnemar_exact_matches_the_binomial_closed_form() -> None:
    # b = 0, c = n: p = 2 / 2^n (one tail of Binomial(n, 1/2) is (1/2)^n).
    for n in range(1, 12):
        assert mcnemar_exact(0, n) == pytest.approx(2.0 / 2**n)
        assert mcnemar_exact(n, 0) == mcnemar_exact(0, n)  # symmetric
    # b = 1, c = 9: p = 2 · (C(10,0) + C(10,1)) / 2^10 = 22 / 1024.
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024)
    # b = 3, c = 12 (a textbook case): 2 · Σ_{i≤3} C(15, i) / 2^15.
    assert mcnemar_exact(3, 12) == pytest.approx(2 * sum(math.comb(15, i) for i in range(4)) / 2**15)
    # Balanced discordance is no evidence at all; no discordant pair gives p = 1.
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(0, 0) == 1.0
    with pytest.raises(ValueError, match="discordant"):
        mcnemar_exact(-1, 2)


def test_a_significant_difference_needs_six_discordant_pairs_all_one_way() -> None:
    assert mcnemar_exact(0, 5) > 0.05 and mcnemar_exact(0, 6) < 0.05


def test_paired_comparison_pairs_by_placement_not_by_order() -> None:
    rows = [{"set": "s", "object": "o", "seed": seed, "method": m, "success": ok}
            for m, seq in (("a", [(1, True), (2, True), (3, False)]), ("b", [(3, True), (1, False), (2, True), (4, True)]))
            for seed, ok in seq]
    cmp = paired_comparison(rows, "a", "b")
    # Shared placements 1, 2, 3: a alone at seed 1, b alone at seed 3; seed 4 has no pair.
    assert (cmp.pairs, cmp.only_method, cmp.only_other, cmp.p) == (3, 1, 1, 1.0)


def test_wilson_interval_matches_the_closed_form() -> None:
    low, high = wilson_interval(8, 10)
    assert np.isclose(low, 0.4902, atol=1e-4) and np.isclose(high, 0.9433, atol=1e-4)
    assert wilson_interval(0, 5)[0] == 0.0 and wilson_interval(5, 5)[1] == 1.0
    low, high = wilson_interval(59, 70)
    assert low < 59 / 70 < high
    for n in range(1, 60):  # the interval holds the rate, even at 0 and n successes
        for k in range(n + 1):
            low, high = wilson_interval(k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0
