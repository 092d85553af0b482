"""Statistics on arrays of per-run scores: IQM, tests, effect sizes, power, the bootstrap.

Following Agarwal et al. 2021 ("Deep RL at the edge of the statistical precipice"): the
interquartile mean (IQM) as the robust aggregate (from 4 runs on; below that it is the
mean) and the probability of improvement. Following Colas et al. 2019 ("A hitchhiker's
guide to statistical comparisons of RL algorithms"): Welch's t-test, which does not assume
equal variances, and a power analysis for the number of seeds. The confidence intervals of
the reports are in :mod:`analysis.numbers.intervals`; the percentile bootstrap here is kept for the
probability of improvement (from 10 runs per group, where it keeps its coverage) and for
the coverage comparison of :mod:`analysis.numbers.coverage`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 5000  # per score statistic; curves and profiles use CURVE_RESAMPLES
CURVE_RESAMPLES = 2000
BOOTSTRAP_SEED = 0  # fixed so that a report regenerates byte for byte
ALPHA = 0.05
POWER = 0.8
MAX_SEEDS = 1000  # seeds_needed gives inf beyond this


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``).
    Robust to outlier runs yet, unlike the median, uses half of them (Agarwal et al.)."""
    return stats.trim_mean(x, 0.25, axis=axis)


def mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def median(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.median(x, axis=axis)


STATISTICS: dict[str, Callable] = {"mean": mean, "median": median, "iqm": iqm}


def pooled(statistic: Callable) -> Callable:
    """``statistic`` of the strata pooled together, as a function of the strata: the
    statistic for a stratified bootstrap (each stratum, e.g. an env, is resampled on its
    own and then the runs are pooled, Agarwal et al.)."""

    def of_strata(*strata: np.ndarray, axis: int = -1) -> np.ndarray:
        return statistic(np.concatenate(strata, axis=axis), axis=axis)

    return of_strata


def bootstrap_ci(
    samples: Sequence[np.ndarray],
    statistic: Callable,
    *,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap CI of ``statistic(*samples, axis=-1)``, each sample resampled
    independently along its last axis (leading axes are batch axes that share the resample
    indices: resampling whole runs, e.g. every step of a learning curve at once).

    ``statistic`` must be vectorized (take ``axis``). Returns ``(low, high)`` with the batch
    shape; NaN when a sample has fewer than two observations. The percentile method, as in
    Agarwal et al.: BCa is unstable with a handful of seeds."""
    samples = [np.asarray(s, dtype=float) for s in samples]
    batch = np.broadcast_shapes(*(s.shape[:-1] for s in samples))
    if any(s.shape[-1] < 2 for s in samples):
        return np.full(batch, np.nan)[()], np.full(batch, np.nan)[()]
    result = stats.bootstrap(
        samples,
        statistic,
        n_resamples=n_resamples,
        vectorized=True,
        axis=-1,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return result.confidence_interval.low, result.confidence_interval.high


def welch_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Welch's t-test p-value (Colas et al. 2019: unequal variances are the
    norm between RL algorithms). NaN with fewer than two runs in a group."""
    if len(x) < 2 or len(y) < 2:
        return np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # zero variance -> NaN, reported as n/a
        return float(stats.ttest_ind(x, y, equal_var=False).pvalue)


# Mann-Whitney U: exact at every group size this project runs. The normal approximation
# (tie and continuity corrected, scipy's "asymptotic") is used only when both groups have
# more than NORMAL_MIN_RUNS runs and together more than EXACT_MAX_RUNS: there its p is within
# 0.003 of the exact p (simulated in tests/test_analysis_stats.py); with a small group it is
# not (off by 0.02 at 3 vs 97 runs, 0.05 at 5 vs 5), however many runs the other has.
NORMAL_MIN_RUNS = 20
EXACT_MAX_RUNS = 100


def mann_whitney_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Mann-Whitney U p-value of the runs ``x`` against ``y``: NaNs are dropped,
    ``inf`` (a run censored at its last evaluation) ties with ``inf`` and ranks after every
    finite value. Exact (:func:`mann_whitney_exact_p`), so never below
    :func:`mann_whitney_min_p`; the normal approximation only for large groups (see
    ``NORMAL_MIN_RUNS``). NaN with an empty group; 1 when every run ties."""
    x, y = (np.asarray(v, dtype=float) for v in (x, y))
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if len(x) < 1 or len(y) < 1:
        return np.nan
    if min(len(x), len(y)) > NORMAL_MIN_RUNS and len(x) + len(y) > EXACT_MAX_RUNS:
        return mann_whitney_normal_p(x, y)
    return mann_whitney_exact_p(x, y)


def mann_whitney_exact_p(x: np.ndarray, y: np.ndarray) -> float:
    """The exact two-sided Mann-Whitney p of two groups without NaNs: the permutation
    distribution of the rank sum over every split of the pooled runs into groups of these
    sizes, ties at their midranks, and p = 2 min(P(R <= r), P(R >= r)) capped at 1
    (scipy.stats.permutation_test's two-sided p on the U statistic). Counting splits by rank
    sum takes (k + 1) x (rank sums) x (n1 + n2) steps, k the smaller group: about 40 ms at
    50 vs 50 runs."""
    # Twice the midranks are whole numbers: count the splits by their (doubled) rank sum.
    doubled = np.rint(2 * stats.rankdata(np.concatenate([x, y]))).astype(np.int64)
    small = doubled[: len(x)] if len(x) <= len(y) else doubled[len(x):]
    counts = _rank_sum_counts(doubled, len(small))
    observed = int(small.sum())
    lower, upper = counts[: observed + 1].sum(), counts[observed:].sum()
    return float(min(1.0, 2 * min(lower, upper) / counts.sum()))


def mann_whitney_normal_p(x: np.ndarray, y: np.ndarray) -> float:
    """The normal approximation to the two-sided Mann-Whitney p (tie and continuity
    corrected, scipy's ``method="asymptotic"``); ``inf`` ranks last."""
    both = np.concatenate([x, y])
    finite = both[np.isfinite(both)]
    big = float(finite.max()) + 1.0 if len(finite) else 0.0  # only the ranks matter
    x, y = (np.where(np.isposinf(v), big, v) for v in (x, y))
    return float(stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic").pvalue)


def _rank_sum_counts(doubled: np.ndarray, k: int) -> np.ndarray:
    """counts[s]: how many k-subsets of the runs have doubled ranks summing to s (a 0/1
    knapsack count over the runs; float64 holds the counts' size at every n used)."""
    top = int(np.sort(doubled)[len(doubled) - k:].sum())
    counts = np.zeros((k + 1, top + 1))
    counts[0, 0] = 1.0
    for r in doubled:
        # The right side is read before the write (numpy buffers overlapping operands), so
        # each run joins a subset at most once.
        counts[1:, r:] += counts[:-1, : top + 1 - r]
    return counts[k]


def mann_whitney_min_p(n_x: int, n_y: int) -> float:
    """The smallest two-sided p-value the exact Mann-Whitney U test can give with ``n_x`` and
    ``n_y`` runs: both extreme orderings out of C(n_x + n_y, n_x), 2 / C(...) (capped at 1).
    With 3 vs 3 runs it is 0.1: the test can never reach 0.05."""
    if n_x < 1 or n_y < 1:
        return np.nan
    return float(min(1.0, 2.0 / math.comb(n_x + n_y, n_x)))


def holm_bonferroni(p_values: Sequence[float]) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values, in the input order. NaNs stay NaN and do not
    count as tests. Controls the family-wise error rate without assuming independence:
    the i-th smallest of m p-values is multiplied by (m - i + 1), then made monotone."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full(p.shape, np.nan)
    valid = np.flatnonzero(~np.isnan(p))
    m = len(valid)
    if m == 0:
        return adjusted
    order = valid[np.argsort(p[valid], kind="mergesort")]
    scaled = (m - np.arange(m)) * p[order]
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return adjusted


def hedges_g(x: np.ndarray, y: np.ndarray) -> float:
    """Hedges' g of x over y: the difference of means over the pooled standard deviation,
    times the small-sample correction J = 1 - 3 / (4 (n_x + n_y) - 9)."""
    nx, ny = len(x), len(y)
    if nx < 2 or ny < 2:
        return np.nan
    pooled_var = ((nx - 1) * np.var(x, ddof=1) + (ny - 1) * np.var(y, ddof=1)) / (nx + ny - 2)
    diff = np.mean(x) - np.mean(y)
    if pooled_var == 0:
        return np.nan if diff == 0 else float(np.sign(diff) * np.inf)
    correction = 1 - 3 / (4 * (nx + ny) - 9)
    return float(correction * diff / np.sqrt(pooled_var))


def probability_of_improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X > Y) for a random run X of ``x`` and Y of ``y``, ties counting 1/2 (the
    Mann-Whitney U statistic over n_x n_y; Agarwal et al.). Vectorized over leading axes."""
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)[..., :, None]
    y = np.moveaxis(np.asarray(y, dtype=float), axis, -1)[..., None, :]
    return np.mean((x > y) + 0.5 * (x == y), axis=(-2, -1))


def t_test_power(effect_size: float, n: np.ndarray | int, alpha: float = ALPHA) -> np.ndarray:
    """Power of a two-sided two-sample t-test with ``n`` runs per group to detect a true
    standardized effect ``effect_size``, from the noncentral t distribution (exact for
    normal scores with equal variances)."""
    n = np.asarray(n, dtype=float)
    df = 2 * n - 2
    noncentrality = abs(effect_size) * np.sqrt(n / 2)
    critical = stats.t.ppf(1 - alpha / 2, df)
    return stats.nct.sf(critical, df, noncentrality) + stats.nct.cdf(-critical, df, noncentrality)


def seeds_needed(
    effect_size: float, alpha: float = ALPHA, power: float = POWER, max_n: int = MAX_SEEDS
) -> float:
    """Smallest number of seeds per group for which a two-sided two-sample t-test at
    ``alpha`` has at least ``power`` to detect ``effect_size`` (a standardized difference,
    e.g. Hedges' g; Colas et al. 2019). ``inf`` when it would take more than ``max_n``
    (effect about 0), NaN when the effect size is undefined."""
    if effect_size is None or np.isnan(effect_size):
        return np.nan
    if np.isinf(effect_size):
        return 2.0
    if effect_size == 0:
        return np.inf
    n = np.arange(2, max_n + 1)
    enough = np.flatnonzero(t_test_power(effect_size, n, alpha) >= power)
    return float(n[enough[0]]) if len(enough) else np.inf
