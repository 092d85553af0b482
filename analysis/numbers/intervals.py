"""Confidence intervals that keep their nominal coverage with 3 to 10 seeds.

The percentile bootstrap is too narrow with a handful of runs (with 3 seeds its interval is
the range of the seeds, and covers a normal mean about 77% of the time for a nominal 95%).
The intervals here are the classical small-sample ones, exact or close to it for normal
scores and vectorised over leading axes:

- **mean**: Student's t, ``mean +- t(n-1) s / sqrt(n)``;
- **IQM** (25% trimmed mean, ``floor(n/4)`` runs cut from each end): the Tukey-McLaughlin
  interval, ``IQM +- t(h-1) se`` with ``h = n - 2 floor(n/4)`` runs kept and ``se`` from the
  winsorized variance, ``se^2 = (n-1) s_w^2 / (h (h-1))`` (Wilcox, "Introduction to Robust
  Estimation and Hypothesis Testing", ch. 4). Below 4 runs nothing is trimmed, the IQM is
  the mean and this is exactly the t interval;
- **median**: the distribution-free interval between two order statistics (binomial), with
  coverage >= 95% for any continuous distribution; undefined (NaN) below 6 runs, where even
  the seed range covers the median less than 95% of the time;
- **differences and contrasts** of independent groups (a variant minus the baseline, the
  2x2 effects): the estimate's standard error from each group's own, and Welch-Satterthwaite
  degrees of freedom. For means this is Welch's interval; for IQMs, Yuen's (the interval of
  ``scipy.stats.ttest_ind(..., equal_var=False, trim=0.25)``).
- **a fraction of runs** (performance profiles): Clopper-Pearson, exact for a binomial.

``analysis/README.md`` has the coverage these keep on normal, skewed and bimodal scores
(``python -m analysis coverage``); ``tests/test_analysis_coverage.py`` asserts it on normal ones.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
IQM_MIN_RUNS = 4  # below this the IQM trims nothing: it is the mean


def trimmed_per_end(n: int) -> int:
    """Runs the IQM cuts from each end of ``n`` (as ``scipy.stats.trim_mean(x, 0.25)``)."""
    return int(n) // 4


def iqm_is_mean(n: int) -> bool:
    """True when the IQM of ``n`` runs trims nothing, so it is the plain mean."""
    return int(n) < IQM_MIN_RUNS


def estimate_and_se(x: np.ndarray, statistic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(estimate, standard error, degrees of freedom) of the ``"mean"`` or ``"iqm"`` of ``x``
    along its last axis (leading axes are batches). NaN standard errors below 2 runs."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    g = trimmed_per_end(n) if statistic == "iqm" else 0
    if statistic not in ("mean", "iqm"):
        raise ValueError(f"no standard error for statistic {statistic!r}; use 'mean' or 'iqm'")
    kept = n - 2 * g
    ordered = np.sort(x, axis=-1)
    estimate = ordered[..., g : n - g].mean(axis=-1) if n else np.full(x.shape[:-1], np.nan)
    if kept < 2:
        nan = np.full(x.shape[:-1], np.nan)
        return estimate, nan, nan
    # Winsorize: the g lowest runs become the (g+1)-th lowest, likewise at the top.
    winsorized = np.clip(x, ordered[..., g : g + 1], ordered[..., n - g - 1 : n - g])
    variance = np.var(winsorized, axis=-1, ddof=1)
    se = np.sqrt((n - 1) * variance / (kept * (kept - 1)))
    return estimate, se, np.full(x.shape[:-1], float(kept - 1))


def t_interval(estimate, se, df, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """``estimate +- t(df) se``; a zero standard error gives the point itself."""
    estimate, se, df = (np.asarray(a, dtype=float) for a in (estimate, se, df))
    with np.errstate(invalid="ignore"):
        half = np.where(se == 0, 0.0, stats.t.ppf(0.5 + confidence / 2, df) * se)
    return estimate - half, estimate + half


def location_ci(x: np.ndarray, statistic: str, confidence: float = CONFIDENCE):
    """CI of the ``"mean"``, ``"iqm"`` or ``"median"`` of ``x`` along its last axis."""
    if statistic == "median":
        return median_ci(x, confidence)
    estimate, se, df = estimate_and_se(x, statistic)
    return t_interval(estimate, se, df, confidence)


def median_ci(x: np.ndarray, confidence: float = CONFIDENCE):
    """Distribution-free CI of the median: ``[x_(k), x_(n-k+1)]`` with the largest ``k`` whose
    coverage ``1 - 2 P(Binomial(n, 1/2) < k)`` is at least ``confidence``; NaN when even
    ``k = 1`` (the range) falls short, i.e. below 6 runs at 95%."""
    x = np.sort(np.asarray(x, dtype=float), axis=-1)
    k = median_rank(x.shape[-1], confidence)
    if k is None:
        nan = np.full(x.shape[:-1], np.nan)
        return nan, nan
    return x[..., k - 1], x[..., x.shape[-1] - k]


def median_rank(n: int, confidence: float = CONFIDENCE) -> int | None:
    """The order statistic ``k`` (1-based) of :func:`median_ci`, or None."""
    ranks = np.arange(1, n // 2 + 1)
    ok = ranks[1 - 2 * stats.binom.cdf(ranks - 1, n, 0.5) >= confidence]
    return int(ok[-1]) if len(ok) else None


def contrast(parts, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(estimate, se, Welch-Satterthwaite df) of ``sum w_k theta_k`` over independent
    groups, from each group's ``(estimate, se, df)`` in ``parts``."""
    estimate = sum(w * p[0] for w, p in zip(weights, parts))
    pieces = [(w * p[1]) ** 2 for w, p in zip(weights, parts)]
    variance = sum(pieces)
    with np.errstate(invalid="ignore", divide="ignore"):
        df = variance**2 / sum(v**2 / p[2] for v, p in zip(pieces, parts))
    return estimate, np.sqrt(variance), df


def contrast_p(estimate, se, df) -> np.ndarray:
    """Two-sided p-value of the t test that a contrast is 0; NaN when undefined (no spread)."""
    estimate, se, df = (np.asarray(a, dtype=float) for a in (estimate, se, df))
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p = 2 * stats.t.sf(np.abs(estimate / se), df)
    return np.where(se > 0, p, np.nan)


def difference_ci(x: np.ndarray, y: np.ndarray, statistic: str, confidence: float = CONFIDENCE):
    """CI of ``statistic(x) - statistic(y)`` for independent groups (Welch for means, Yuen
    for IQMs)."""
    parts = [estimate_and_se(x, statistic), estimate_and_se(y, statistic)]
    estimate, se, df = contrast(parts, (1.0, -1.0))
    return t_interval(estimate, se, df, confidence)


def pooled_mean_ci(strata, confidence: float = CONFIDENCE):
    """CI of the mean of several strata's runs pooled (e.g. envs): the strata means weighted
    by their sizes, each stratum's sampling error on its own (stratified)."""
    sizes = np.array([s.shape[-1] for s in strata], dtype=float)
    parts = [estimate_and_se(s, "mean") for s in strata]
    return t_interval(*contrast(parts, sizes / sizes.sum()), confidence)


def fraction_ci(successes, n: int, confidence: float = CONFIDENCE):
    """Clopper-Pearson CI of a binomial fraction ``successes / n`` (vectorised)."""
    k = np.asarray(successes, dtype=float)
    alpha = 1 - confidence
    with np.errstate(invalid="ignore"):
        low = np.where(k > 0, stats.beta.ppf(alpha / 2, k, n - k + 1), 0.0)
        high = np.where(k < n, stats.beta.ppf(1 - alpha / 2, k + 1, n - k), 1.0)
    return low, high
