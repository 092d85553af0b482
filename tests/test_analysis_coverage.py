"""The report's 95% intervals keep their coverage at 3, 5 and 10 seeds on normal scores with
a known truth (simulated, vectorised, seeded); the percentile bootstrap the reports used
before does not, so this test would fail for it. The skewed and bimodal rows of the same
simulation are reported, not asserted, in analysis/README.md (python -m analysis coverage)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.numbers import coverage, intervals, stats

REPLICATIONS = 3000  # Monte Carlo error of a 95% rate: 0.004
NOMINAL_FLOOR = 0.92


@pytest.mark.parametrize("n", [3, 5, 10])
def test_intervals_cover_a_normal_truth_at_nominal_level(n):
    c = coverage.coverage("normal", n, replications=REPLICATIONS, seed=1, bootstrap=False)
    checked = ["mean", "mean_diff", "iqm_diff", "effect"]
    if not intervals.iqm_is_mean(n):
        checked.append("iqm")  # below 4 runs the IQM is the mean (checked as the mean)
    if intervals.median_rank(n):
        checked.append("median")
    else:
        assert np.isnan(c["median"])  # no distribution-free 95% interval below 6 runs
    for name in checked:
        assert c[name] >= NOMINAL_FLOOR, (name, n, c[name])
    assert set(checked) >= {"mean", "iqm_diff"}


def test_the_old_percentile_bootstrap_fails_the_same_check_at_3_seeds():
    # The same normal studies: with 3 seeds the percentile bootstrap interval is about the
    # range of the seeds, which covers the mean about 77% of the time.
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 1.0, (REPLICATIONS, 3))
    low, high = stats.bootstrap_ci([x], stats.iqm, n_resamples=500)
    old = np.mean((low <= 0) & (0 <= high))
    assert old < NOMINAL_FLOOR - 0.1
    new_low, new_high = intervals.location_ci(x, "iqm")
    assert np.mean((new_low <= 0) & (0 <= new_high)) >= NOMINAL_FLOOR
