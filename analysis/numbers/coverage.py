"""How often the report's 95% intervals cover the truth, by simulation with a known truth.

``python -m analysis coverage`` prints the table in ``analysis/README.md``: for scores drawn
from a normal, a skewed and a bimodal distribution (one run in five collapsing, as RL runs
do), at 3, 5 and 10 seeds per group, the fraction of simulated studies whose interval
contains the true value, for the intervals of :mod:`analysis.numbers.intervals` and, for contrast,
the percentile bootstrap the reports used before. ``tests/test_analysis_coverage.py`` asserts
the normal rows. Everything is vectorised over the simulated studies and seeded, so the
table is the same on every machine.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from . import intervals, stats

SEEDS = (3, 5, 10)
REPLICATIONS = 4000
RESAMPLES = 1000  # of the percentile bootstrap shown for contrast
SHIFT = 1.0  # the variant's scores are the baseline's plus SHIFT standard deviations
TRUTH_SAMPLE = 2_000_000  # draws that give each distribution's true IQM and median


def _normal(rng, shape):
    return rng.normal(0.0, 1.0, shape)


def _skewed(rng, shape):
    return rng.exponential(1.0, shape)  # skewness 2


def _bimodal(rng, shape):
    # A run learns (return about 300) or, one time in five, collapses (about 50).
    collapsed = rng.random(shape) < 0.2
    return np.where(collapsed, rng.normal(50.0, 20.0, shape), rng.normal(300.0, 20.0, shape))


DISTRIBUTIONS: dict[str, tuple[str, Callable]] = {
    "normal": ("normal N(0, 1)", _normal),
    "skewed": ("skewed: exponential(1)", _skewed),
    "bimodal": ("bimodal: N(300, 20) with one run in five collapsing to N(50, 20)", _bimodal),
}
COLUMNS = {
    "mean": "mean (t)",
    "iqm": "IQM (Tukey-McLaughlin; t below 4)",
    "median": "median (order statistics)",
    "mean_diff": "mean difference (Welch)",
    "iqm_diff": "IQM difference (Yuen; Welch below 4)",
    "effect": "2x2 effect on IQMs",
    "boot_mean": "mean, percentile bootstrap",
    "boot_iqm": "IQM, percentile bootstrap",
    "boot_iqm_diff": "IQM difference, percentile bootstrap",
    "boot_poi": "P(improvement), percentile bootstrap",
}


@functools.cache
def truths(distribution: str, seed: int = 0) -> dict[str, float]:
    """Mean, IQM (25% trimmed mean), median, sd and P(a run + SHIFT sd > another run) of a
    distribution, from a large sample."""
    _, draw = DISTRIBUTIONS[distribution]
    rng = np.random.default_rng(seed)
    x = np.sort(draw(rng, TRUTH_SAMPLE))
    quarter = TRUTH_SAMPLE // 4
    sd = float(x.std())
    other = draw(rng, TRUTH_SAMPLE)
    return {
        "mean": float(x.mean()),
        "iqm": float(x[quarter : TRUTH_SAMPLE - quarter].mean()),
        "median": float(np.median(x)),
        "sd": sd,
        "poi": float(np.mean(rng.permutation(x) + SHIFT * sd > other)),
    }


def _covers(low, high, truth) -> float:
    return float(np.mean((low <= truth) & (truth <= high)))


def coverage(
    distribution: str,
    n: int,
    replications: int = REPLICATIONS,
    seed: int = 0,
    bootstrap: bool = True,
) -> dict[str, float]:
    """Coverage of each interval in ``COLUMNS`` for ``replications`` studies of ``n`` seeds
    per group drawn from ``distribution``; NaN where the interval is not defined (the median
    below 6 runs, the IQM below 4 where it is the mean)."""
    _, draw = DISTRIBUTIONS[distribution]
    truth = truths(distribution)
    rng = np.random.default_rng([seed, n])
    shift = SHIFT * truth["sd"]
    x = draw(rng, (replications, n))
    y = draw(rng, (replications, n)) + shift  # the variant; the true difference is -shift
    cells = [draw(rng, (replications, n)) for _ in range(4)]  # a 2x2 with no effect
    iqm_truth = truth["mean"] if intervals.iqm_is_mean(n) else truth["iqm"]
    result = {
        "mean": _covers(*intervals.location_ci(x, "mean"), truth["mean"]),
        "iqm": np.nan if intervals.iqm_is_mean(n) else
        _covers(*intervals.location_ci(x, "iqm"), iqm_truth),
        "median": _covers(*intervals.median_ci(x), truth["median"])
        if intervals.median_rank(n) else np.nan,
        "mean_diff": _covers(*intervals.difference_ci(y, x, "mean"), shift),
        "iqm_diff": _covers(*intervals.difference_ci(y, x, "iqm"), shift),
    }
    parts = [intervals.estimate_and_se(c, "iqm") for c in cells]
    effect = intervals.contrast(parts, (-0.5, 0.5, -0.5, 0.5))
    result["effect"] = _covers(*intervals.t_interval(*effect), 0.0)
    if bootstrap:
        options = {"n_resamples": RESAMPLES, "seed": seed}
        result["boot_mean"] = _covers(*stats.bootstrap_ci([x], stats.mean, **options), truth["mean"])
        result["boot_iqm"] = _covers(*stats.bootstrap_ci([x], stats.iqm, **options), iqm_truth)
        difference = stats.bootstrap_ci([y, x], _iqm_difference, **options)
        result["boot_iqm_diff"] = _covers(*difference, shift)
        poi = stats.bootstrap_ci([y, x], stats.probability_of_improvement, **options)
        result["boot_poi"] = _covers(*poi, truth["poi"])
    return result


def _iqm_difference(a, b, axis=-1):
    return stats.iqm(a, axis=axis) - stats.iqm(b, axis=axis)


def coverage_table(replications: int = REPLICATIONS, seed: int = 0) -> str:
    """The Markdown table of ``analysis/README.md``."""
    header = ["scores", "seeds per group", *COLUMNS.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, (label, _) in DISTRIBUTIONS.items():
        for n in SEEDS:
            c = coverage(name, n, replications, seed)
            cells = ["n/a" if np.isnan(c[k]) else f"{c[k]:.3f}" for k in COLUMNS]
            if intervals.iqm_is_mean(n):
                cells[list(COLUMNS).index("iqm")] = "= mean"
            lines.append("| " + " | ".join([label, str(n), *cells]) + " |")
    return "\n".join(lines)


def main() -> int:
    print(
        f"Coverage of nominal 95% intervals, {REPLICATIONS} simulated studies per row, seed 0 "
        f"(python -m analysis coverage); differences: variant = baseline + {SHIFT:g} sd.\n"
    )
    print(coverage_table())
    return 0
