"""The small-sample intervals of analysis.numbers.intervals against hand-worked numbers and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from analysis.numbers import intervals
from analysis.numbers.stats import mann_whitney_min_p


def test_mean_interval_is_students_t():
    x = np.array([1.0, 2.0, 6.0])  # mean 3, sd sqrt(7), se sqrt(7/3)
    low, high = intervals.location_ci(x, "mean")
    half = sps.t.ppf(0.975, 2) * np.sqrt(7 / 3)
    assert (low, high) == pytest.approx((3 - half, 3 + half))
    assert (low, high) == pytest.approx(sps.t.interval(0.95, 2, loc=3, scale=sps.sem(x)))


def test_iqm_below_four_runs_is_the_mean_and_gets_the_t_interval():
    x = np.array([1.0, 2.0, 60.0])
    assert intervals.iqm_is_mean(3) and not intervals.iqm_is_mean(4)
    assert intervals.location_ci(x, "iqm") == pytest.approx(intervals.location_ci(x, "mean"))


def test_iqm_interval_is_tukey_mclaughlin_by_hand():
    # n = 5: one run cut from each end, h = 3 kept; IQM = mean(2, 3, 4) = 3. Winsorized:
    # (2, 2, 3, 4, 4), variance 1.0; se^2 = (n-1) s_w^2 / (h (h-1)) = 4 / 6; df = h - 1 = 2.
    x = np.array([0.0, 2.0, 3.0, 4.0, 100.0])
    estimate, se, df = intervals.estimate_and_se(x, "iqm")
    assert (estimate, se, df) == pytest.approx((3.0, np.sqrt(4 / 6), 2.0))
    assert estimate == pytest.approx(sps.trim_mean(x, 0.25))
    low, high = intervals.location_ci(x, "iqm")
    assert high - 3 == pytest.approx(sps.t.ppf(0.975, 2) * np.sqrt(4 / 6))


def test_iqm_difference_is_yuens_as_in_scipy():
    rng = np.random.default_rng(4)
    for nx, ny in [(5, 8), (10, 10), (3, 6)]:
        x, y = rng.normal(1, 2, nx), rng.normal(0, 1, ny)
        parts = [intervals.estimate_and_se(x, "iqm"), intervals.estimate_and_se(y, "iqm")]
        estimate, se, df = intervals.contrast(parts, (1.0, -1.0))
        yuen = sps.ttest_ind(x, y, equal_var=False, trim=0.25)
        assert estimate / se == pytest.approx(yuen.statistic, rel=1e-10)
        assert intervals.contrast_p(estimate, se, df) == pytest.approx(yuen.pvalue, rel=1e-8)


def test_mean_difference_is_welchs():
    x, y = np.array([1.0, 4.0, 5.0]), np.array([0.0, 0.5, 1.0, 1.5])
    low, high = intervals.difference_ci(x, y, "mean")
    welch = sps.ttest_ind(x, y, equal_var=False)
    ci = welch.confidence_interval(0.95)
    assert (low, high) == pytest.approx((ci.low, ci.high))


def test_median_interval_needs_six_runs():
    assert intervals.median_rank(5) is None  # even the range covers only 1 - 2/32 = 0.94
    assert intervals.median_rank(6) == 1  # the range: 1 - 2/64 = 0.969
    assert intervals.median_rank(10) == 2  # [x(2), x(9)]: 1 - 2 * 11/1024 = 0.979
    low, high = intervals.median_ci(np.arange(10.0)[::-1])
    assert (low, high) == (1.0, 8.0)
    assert all(np.isnan(intervals.median_ci(np.arange(5.0))))


def test_fraction_interval_is_clopper_pearson():
    for k, n in [(0, 3), (1, 3), (3, 3), (4, 10)]:
        exact = sps.binomtest(k, n).proportion_ci(0.95, method="exact")
        low, high = intervals.fraction_ci(np.array([k]), n)
        assert (low[0], high[0]) == pytest.approx((exact.low, exact.high))


def test_no_spread_gives_the_point_and_one_run_no_interval():
    assert intervals.location_ci(np.full(4, 2.0), "iqm") == (2.0, 2.0)
    assert all(np.isnan(intervals.location_ci(np.array([1.0]), "mean")))


def test_mann_whitney_smallest_p():
    # 3 vs 3: the two extreme orderings out of C(6, 3) = 20, so p >= 0.1: never below 0.05.
    assert mann_whitney_min_p(3, 3) == pytest.approx(0.1)
    extreme = sps.mannwhitneyu([4.0, 5, 6], [1.0, 2, 3], alternative="two-sided", method="exact")
    assert extreme.pvalue == pytest.approx(mann_whitney_min_p(3, 3))
    assert mann_whitney_min_p(4, 4) == pytest.approx(2 / 70)
    assert mann_whitney_min_p(1, 1) == 1.0
