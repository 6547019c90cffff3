"""The paired comparison's statistics against hand-computed cases."""
import numpy as np
import pytest

from irl.evaluation.significance import (bootstrap_interval, holm, paired_comparisons, pool_by_demonstration,
                                         wilcoxon_p)


def test_holm_matches_a_worked_example():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> monotone 0.06
    assert np.allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    assert np.allclose(holm([0.6, 0.9]), [1.0, 1.0])      # capped at 1
    assert np.allclose(holm([0.2]), [0.2])                 # one test: no correction


def test_wilcoxon_matches_the_exact_distribution_by_hand():
    # all five differences positive: W- = 0, P(W- <= 0) = 1/32, two-sided 2/32
    assert wilcoxon_p(np.array([1.0, 2, 3, 4, 5])) == pytest.approx(2 / 32)
    # ranks 1..5, the one negative has rank 2: W = 2; subsets of {1..5} with sum <= 2: {}, {1}, {2}
    assert wilcoxon_p(np.array([1.0, -2, 3, 4, 5])) == pytest.approx(6 / 32)
    assert wilcoxon_p(np.zeros(7)) == 1.0


def test_bootstrap_interval_covers_a_known_mean_with_the_normal_width():
    values = np.tile([0.0, 1.0], 200)   # mean 0.5, standard error sqrt(0.25 / 400) = 0.025
    lo, hi = bootstrap_interval(values, seed=3)
    assert lo < 0.5 < hi
    assert hi - lo == pytest.approx(2 * 1.96 * 0.025, rel=0.1)
    assert bootstrap_interval(values, seed=3) == (lo, hi)          # seeded
    assert bootstrap_interval(np.full(9, 2.5)) == (2.5, 2.5)        # nothing varies
    with pytest.raises(ValueError, match="finite"):
        bootstrap_interval(np.array([1.0, np.nan]))


def test_seeds_pool_by_demonstration():
    keys, v = pool_by_demonstration([(["a", "b"], np.array([1.0, 4.0])), (["b", "c"], np.array([2.0, 5.0]))])
    assert keys == ["a", "b", "c"] and np.allclose(v, [1.0, 3.0, 5.0])


def test_paired_comparisons_on_a_constructed_case():
    keys = [f"d{i}" for i in range(12)]
    rng = np.random.default_rng(0)
    base = rng.uniform(0.1, 0.5, 12)
    values = {"A": [(keys, base - 0.1)],             # A ahead by 0.1 on every demonstration
              "B": [(keys, base)],
              "C": [(keys, base - 0.1 + rng.normal(0, 1e-3, 12))],   # as good as A up to noise
              "Oracle": [(keys, np.full(12, np.nan))]}               # no value: left out
    rows = {r.other: r for r in paired_comparisons("A", values, "med", n_resamples=2000)}
    assert set(rows) == {"B", "C"}
    b = rows["B"]
    assert b.n_demonstrations == 12 and b.mean == pytest.approx(-0.1)
    assert b.low == pytest.approx(-0.1) and b.high == pytest.approx(-0.1)
    assert b.p == pytest.approx(2 / 2 ** 12)                     # every difference negative
    assert abs(rows["C"].mean) < 2e-3 and rows["C"].p > 0.05
    assert b.p_holm == pytest.approx(min(1.0, 2 * b.p))         # the smaller of two p-values, times 2
    with pytest.raises(ValueError, match="same demonstrations"):
        paired_comparisons("A", {"A": [(keys, base)], "B": [(keys[::-1], base)]}, "med")
