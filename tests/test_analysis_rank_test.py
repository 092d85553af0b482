"""The Mann-Whitney test of the reports: exact at small n with ties, never below its
smallest attainable p, the normal approximation only where it is accurate, and one
implementation behind every table."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.numbers import claims, stats, tables

INF = math.inf


def permutation_p(x: np.ndarray, y: np.ndarray) -> float:
    """scipy's exact permutation test on the U statistic (every split enumerated)."""
    def u(a, b, axis=-1):
        return sps.mannwhitneyu(a, b, axis=axis).statistic

    return sps.permutation_test((x, y), u, permutation_type="independent", n_resamples=np.inf,
                                vectorized=True, alternative="two-sided").pvalue


def test_the_exact_p_is_scipys_permutation_test_with_ties():
    rng = np.random.default_rng(0)
    for _ in range(150):
        n1, n2 = rng.integers(2, 7, size=2)
        levels = rng.integers(2, 6)  # few distinct values: many ties
        x = rng.integers(0, levels, n1).astype(float)
        y = rng.integers(0, levels, n2).astype(float)
        assert stats.mann_whitney_p(x, y) == pytest.approx(permutation_p(x, y), abs=1e-12)


def test_without_ties_the_exact_p_is_scipys_exact_mann_whitney():
    rng = np.random.default_rng(1)
    for n1, n2 in [(3, 3), (2, 5), (5, 5), (4, 9), (10, 10)]:
        x, y = rng.normal(0.5, 1, n1), rng.normal(0, 1, n2)
        exact = sps.mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
        assert stats.mann_whitney_p(x, y) == pytest.approx(exact, rel=1e-12)


@pytest.mark.parametrize(("arm", "baseline"), [
    # warmup=20000, fraction of later evaluations >= 300 (two arm runs tie at 1.00)
    ([1.0, 0.666667, 1.0], [0.5, 0.5, 0.25]),
    # reward_shaping=off, steps to 300: no arm run reached it (censored, tied last)
    ([INF, INF, INF], [70000.0, 110000.0, 130000.0]),
])
def test_the_committed_cases_that_printed_a_p_below_the_floor_give_exactly_the_floor(arm, baseline):
    x, y = np.array(arm), np.array(baseline)
    # The normal approximation gave 0.072 and 0.064 here, below the 0.100 the test can reach.
    assert stats.mann_whitney_normal_p(x, y) < 0.1
    assert stats.mann_whitney_p(x, y) == pytest.approx(0.1)
    assert stats.mann_whitney_min_p(3, 3) == pytest.approx(0.1)


def test_no_outcome_of_small_groups_gives_a_p_below_the_smallest_attainable():
    # Every outcome on three levels (ties included) for 1 to 3 runs a side, two levels at 4.
    sizes = [(n1, n2, 3) for n1, n2 in itertools.product(range(1, 4), repeat=2)] + [(4, 4, 2)]
    for n1, n2, levels in sizes:
        floor = stats.mann_whitney_min_p(n1, n2)
        for values in itertools.product(range(levels), repeat=n1 + n2):
            p = stats.mann_whitney_p(np.array(values[:n1], float), np.array(values[n1:], float))
            assert floor - 1e-12 <= p <= 1.0
        # the floor itself is reached by a complete separation
        low = stats.mann_whitney_p(np.arange(n1, dtype=float), np.arange(n1, n1 + n2, dtype=float))
        assert low == pytest.approx(floor)


def test_censored_runs_tie_with_each_other_and_rank_last_nans_are_dropped():
    reached = np.array([50000.0, 60000.0, 70000.0])
    never = np.array([INF, INF, INF])
    assert stats.mann_whitney_p(reached, never) == pytest.approx(
        stats.mann_whitney_p(reached, np.array([1e9, 1e9, 1e9])))
    assert stats.mann_whitney_p(never, never) == 1.0
    assert stats.mann_whitney_p(np.array([1.0, np.nan, 2.0]), reached) == pytest.approx(
        stats.mann_whitney_p(np.array([1.0, 2.0]), reached))
    assert math.isnan(stats.mann_whitney_p(np.array([np.nan]), reached))
    # inf in the large-sample path too: it ranks after every finite value
    big = np.arange(60.0)
    assert stats.mann_whitney_normal_p(big, np.full(60, INF)) == pytest.approx(
        stats.mann_whitney_normal_p(big, np.full(60, 1e9)))


def _worst_normal_error(n1: int, n2: int, studies: int, seed: int) -> float:
    """The largest |normal - exact| over simulated studies: a shift from 0 to 0.8 sd, scores
    rounded to 0 to 2 decimals (ties, as evaluation returns and fractions have)."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(studies):
        digits = int(rng.integers(0, 3))
        x = rng.normal(0.8 * rng.random(), 1, n1).round(digits)
        y = rng.normal(0, 1, n2).round(1)
        worst = max(worst, abs(stats.mann_whitney_normal_p(x, y) - stats.mann_whitney_exact_p(x, y)))
    return worst


def test_the_normal_approximation_is_used_only_where_it_is_accurate():
    """Where mann_whitney_p switches to the normal approximation (both groups above
    NORMAL_MIN_RUNS, more than EXACT_MAX_RUNS in all) its p is within 0.003 of the exact p;
    with a small group it is not, however large the other, which is why those stay exact."""
    assert (stats.NORMAL_MIN_RUNS, stats.EXACT_MAX_RUNS) == (20, 100)
    for n1, n2 in [(21, 80), (50, 51)]:
        assert _worst_normal_error(n1, n2, studies=30, seed=n1) < 0.003
    for n1, n2 in [(3, 97), (5, 5)]:
        assert _worst_normal_error(n1, n2, studies=30, seed=n1) > 0.01
    # and the dispatch: exact at the boundary, the approximation past it
    x, y = np.arange(21.0), np.arange(10.0, 90.0)
    assert stats.mann_whitney_p(x, y) == stats.mann_whitney_normal_p(x, y)
    assert stats.mann_whitney_p(x[:20], y) == stats.mann_whitney_exact_p(x[:20], y)
    assert stats.mann_whitney_p(x, y[:79]) == stats.mann_whitney_exact_p(x, y[:79])


def test_the_comparisons_and_the_arms_table_give_one_p_per_rank_test():
    """Both tables that print a Mann-Whitney p (comparisons.csv and arms.csv) compute it the
    same way, tied scores included."""
    rows = []
    for variant, finals in {"base": [300.0, 300.0, 250.0], "arm": [300.0, 310.0, 310.0]}.items():
        for seed, final in enumerate(finals):
            rows.append({"variant": variant, "env": "e", "seed": seed, "final_return": final,
                         "auc": final / 2, "steps_to_threshold": 1000.0 * (seed + 1),
                         "frac_above_after": 0.5, "last_step": 5000})
    scores = pd.DataFrame(rows)
    compared = tables.compare(scores, "base")
    arms = claims.arm_rows(scores, "base")
    for metric in ("final_return", "auc"):
        left = compared.loc[compared["metric"] == metric, "p_mwu"].iloc[0]
        right = arms.loc[arms["score"] == metric, "p_mwu"].iloc[0]
        assert left == right == pytest.approx(permutation_p(
            np.array([300.0, 310.0, 310.0]), np.array([300.0, 300.0, 250.0])))
