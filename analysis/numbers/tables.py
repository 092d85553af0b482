"""Tables per variant x env built from per-run scores: aggregates with CIs, learning curves,
comparisons against a baseline and performance profiles (a factorial study's effects are in
:mod:`analysis.numbers.factorial`). The
intervals come from :mod:`analysis.numbers.intervals` (they keep their coverage at 3 to 10 seeds)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from . import intervals, stats
from .errors import AnalysisError

ALL_ENVS = "all envs"  # the env label of aggregates stratified over envs
COMPARED_METRICS = ("final_return", "auc")


def _order(values: pd.Series) -> list:
    return list(pd.unique(values))


def _values(scores: pd.DataFrame, metric: str, variant: str, env: str) -> np.ndarray:
    cell = scores.loc[(scores["variant"] == variant) & (scores["env"] == env), metric]
    return pd.to_numeric(cell, errors="coerce").dropna().to_numpy(float)


def _check_metric(scores: pd.DataFrame, metric: str) -> None:
    if metric not in scores.columns:
        numeric = [c for c in ("final_return", "auc", "best_return") if c in scores.columns]
        raise AnalysisError(
            f"unknown metric {metric!r}; choose one of: {', '.join(numeric) or 'final_return'}"
        )


def aggregate(scores: pd.DataFrame, metric: str = "final_return") -> pd.DataFrame:
    """Mean, median and IQM of ``metric`` per variant x env, each with a 95% CI over seeds
    (:mod:`analysis.numbers.intervals`: t for the mean, Tukey-McLaughlin for the IQM, which is the
    mean below 4 runs, order statistics for the median, NaN below 6 runs); with several envs
    also a row per variant with env ``"all envs"``: the statistic of all runs pooled, the
    mean's CI stratified over envs (raw returns, so it is only meaningful when the envs'
    scales are comparable; the IQM's and median's CIs treat the pooled runs as one sample)."""
    _check_metric(scores, metric)
    envs, variants = _order(scores["env"]), _order(scores["variant"])
    rows = []
    for env_label in envs + ([ALL_ENVS] if len(envs) > 1 else []):
        for variant in variants:
            in_envs = envs if env_label == ALL_ENVS else [env_label]
            strata = [_values(scores, metric, variant, env) for env in in_envs]
            if env_label == ALL_ENVS and any(len(s) == 0 for s in strata):
                continue  # the variant is missing an env: a pooled value would mislead
            strata = [s for s in strata if len(s)]
            if not strata:
                continue
            pooled = np.concatenate(strata)
            row = {"env": env_label, "variant": variant, "metric": metric, "n": len(pooled)}
            for name, statistic in stats.STATISTICS.items():
                row[name] = float(statistic(pooled))
                if name == "mean" and len(strata) > 1:
                    low, high = intervals.pooled_mean_ci(strata)
                else:
                    low, high = intervals.location_ci(pooled, name)
                row[f"{name}_ci_low"], row[f"{name}_ci_high"] = float(low), float(high)
            rows.append(row)
    return pd.DataFrame(rows)


def _episode_grid(runs: list[pd.DataFrame], points: int) -> np.ndarray:
    # Seeds finish different numbers of episodes by a given step, so curves against
    # episodes are interpolated onto a shared grid up to the longest run's last episode;
    # past a run's last episode it is not behind the curve (``n`` counts who is).
    last = max(run["episode"].max() for run in runs)
    return np.unique(np.round(np.linspace(0, last, points)))


def learning_curve(
    tidy: pd.DataFrame,
    x: str = "step",
    *,
    grid_points: int = 101,
) -> pd.DataFrame:
    """IQM of the evaluation return across seeds (the mean below 4 seeds), with its 95% CI
    (:func:`analysis.numbers.intervals.location_ci`), per variant x env at each evaluation step
    (``x="step"``) or on a grid of training-episode counts (``x="episode"``; each run is
    interpolated linearly between its evaluations, up to the last episode the longest run of
    the env reached; ``n`` is the number of runs still going at each point).

    Columns: env, variant, ``x``, n, iqm, ci_low, ci_high. Empty for ``x="episode"`` when
    the table has no episode counts (e.g. imported data)."""
    if x not in ("step", "episode"):
        raise AnalysisError(f"learning curves are against 'step' or 'episode', not {x!r}")
    rows = []
    for env in _order(tidy["env"]):
        in_env = tidy[tidy["env"] == env]
        if x == "episode":
            in_env = in_env.dropna(subset=["episode"])
            runs = [g for _, g in in_env.groupby(["variant", "seed"], sort=False)]
            if not runs:
                continue
            grid = _episode_grid(runs, grid_points)
        for variant in _order(in_env["variant"]):
            cell = in_env[in_env["variant"] == variant]
            if x == "step":
                matrix = cell.pivot(index="step", columns="seed", values="eval_return_mean")
            else:
                columns = {}
                for seed_value, run in cell.groupby("seed", sort=True):
                    run = run.sort_values("step").drop_duplicates("episode", keep="last")
                    columns[seed_value] = np.interp(
                        grid, run["episode"], run["eval_return_mean"], right=np.nan
                    )
                matrix = pd.DataFrame(columns, index=pd.Index(grid, name="episode"))
            values = matrix.to_numpy(float)
            present = ~np.isnan(values)
            # Rows with the same set of seeds present are computed together (vectorised).
            patterns = {}
            for i, mask in enumerate(present):
                patterns.setdefault(mask.tobytes(), []).append(i)
            low = np.full(len(values), np.nan)
            high = np.full(len(values), np.nan)
            center = np.full(len(values), np.nan)
            for index in patterns.values():
                mask = present[index[0]]
                block = values[np.ix_(index, mask)]
                if block.shape[1] == 0:
                    continue
                center[index] = stats.iqm(block, axis=-1)
                low[index], high[index] = intervals.location_ci(block, "iqm")
            rows.append(
                pd.DataFrame(
                    {
                        "env": env,
                        "variant": variant,
                        x: matrix.index.to_numpy(),
                        "n": present.sum(axis=1),
                        "iqm": center,
                        "ci_low": low,
                        "ci_high": high,
                    }
                )
            )
    if not rows:
        return pd.DataFrame(columns=["env", "variant", x, "n", "iqm", "ci_low", "ci_high"])
    curves = pd.concat(rows, ignore_index=True)
    curves[x] = curves[x].astype("int64")
    return curves


def resolve_baseline(scores: pd.DataFrame, baseline: str | None) -> str:
    """``baseline`` checked against the variants, or the first variant when None."""
    variants = _order(scores["variant"])
    if baseline is None:
        return variants[0]
    if baseline not in variants:
        raise AnalysisError(
            f"baseline {baseline!r} is not a variant in the data; choose one of: "
            f"{', '.join(variants)}"
        )
    return baseline


# The columns of compare()'s table, in order.
COMPARISON_COLUMNS = [
    "metric",
    "env",
    "variant",
    "baseline",
    "n",
    "n_baseline",
    "iqm",
    "ci_low",
    "ci_high",
    "baseline_iqm",
    "baseline_ci_low",
    "baseline_ci_high",
    "diff",
    "diff_ci_low",
    "diff_ci_high",
    "mean_diff",
    "p_welch",
    "p_mwu",
    "p_mwu_min",
    "p_holm",
    "hedges_g",
    "prob_improvement",
    "poi_ci_low",
    "poi_ci_high",
    "seeds_needed",
    "seeds_needed_alpha",
]

POI_MIN_RUNS = 10  # the bootstrap CI of P(improvement) undercovers below this (analysis/README.md)


def compare(
    scores: pd.DataFrame,
    baseline: str | None = None,
    metrics: Sequence[str] | None = None,
    *,
    alpha: float = stats.ALPHA,
    power: float = stats.POWER,
    n_resamples: int = stats.N_RESAMPLES,
    seed: int = stats.BOOTSTRAP_SEED,
) -> pd.DataFrame:
    """Compare every variant with ``baseline`` (default: the first variant) on each env
    and metric (default: those of ``final_return`` and ``auc`` that the scores have). One
    row per (metric, env, variant) with:

    - ``iqm`` [``ci_low``, ``ci_high``] of the variant, ``baseline_iqm`` [...] (the IQM is
      the mean below 4 runs; CIs from :func:`analysis.numbers.intervals.location_ci`);
    - ``diff`` = IQM(variant) - IQM(baseline), CI from Yuen's interval for a difference of
      trimmed means (Welch's for means when neither group is trimmed); ``mean_diff``;
    - ``p_welch``, ``p_mwu``: two-sided Welch's t-test and Mann-Whitney U; ``p_mwu_min``:
      the smallest p the Mann-Whitney test can give with these group sizes (the test is exact
      at these sizes, so its p is never smaller); ``p_holm``: Welch's p, Holm-Bonferroni
      corrected over all rows of the table (a report corrects over its whole family of tests
      instead, :mod:`analysis.numbers.family`);
    - ``hedges_g``; ``prob_improvement`` = P(variant run > baseline run), with a percentile
      bootstrap CI from ``POI_MIN_RUNS`` runs per group on (NaN below: it undercovers);
    - ``seeds_needed``: seeds per group for a two-sample t-test to detect an effect of size
      |g| with ``power`` at ``seeds_needed_alpha`` = ``alpha`` / (number of tests), the level
      Holm's correction asks of the smallest p-value (inf: more than 1000).
    """
    baseline = resolve_baseline(scores, baseline)
    if metrics is None:
        metrics = [m for m in COMPARED_METRICS if m in scores.columns] or [COMPARED_METRICS[0]]
    for metric in metrics:
        _check_metric(scores, metric)
    rows = []
    warnings = []
    for metric in metrics:
        for env in _order(scores["env"]):
            y = _values(scores, metric, baseline, env)
            if len(y) == 0:
                warnings.append(
                    f"baseline {baseline} has no {metric} scores on {env}: no comparisons there"
                )
                continue
            in_env = scores.loc[scores["env"] == env, "variant"]
            for variant in [v for v in _order(in_env) if v != baseline]:
                x = _values(scores, metric, variant, env)
                if len(x) == 0:
                    continue
                rows.append(_comparison_row(x, y, metric, env, variant, baseline, n_resamples, seed))
    columns = COMPARISON_COLUMNS
    table = pd.DataFrame(rows, columns=[c for c in columns if c not in _AFTER_HOLM])
    # One family: every comparison in the study, so the chance of any false positive
    # among them stays under alpha.
    table["p_holm"] = stats.holm_bonferroni(table["p_welch"].to_numpy(float))
    # Plan seeds at the level the verdicts use: Holm's first step tests the smallest of the
    # m p-values at alpha / m, so a design with power there survives the correction.
    tests = max(int(table["p_welch"].notna().sum()), 1)
    corrected = alpha / tests
    table["seeds_needed_alpha"] = corrected
    table["seeds_needed"] = [
        stats.seeds_needed(g, alpha=corrected, power=power) for g in table["hedges_g"]
    ]
    table.attrs["warnings"] = warnings
    table.attrs["alpha"] = alpha
    table.attrs["power"] = power
    return table[columns]


_AFTER_HOLM = ("p_holm", "seeds_needed", "seeds_needed_alpha")


def _comparison_row(x, y, metric, env, variant, baseline, n_resamples, seed):
    iqm_low, iqm_high = intervals.location_ci(x, "iqm")
    base_low, base_high = intervals.location_ci(y, "iqm")
    diff_low, diff_high = intervals.difference_ci(x, y, "iqm")
    if min(len(x), len(y)) >= POI_MIN_RUNS:
        poi_low, poi_high = stats.bootstrap_ci(
            [x, y], stats.probability_of_improvement, n_resamples=n_resamples, seed=seed
        )
    else:
        poi_low = poi_high = np.nan
    return {
        "metric": metric,
        "env": env,
        "variant": variant,
        "baseline": baseline,
        "n": len(x),
        "n_baseline": len(y),
        "iqm": float(stats.iqm(x)),
        "ci_low": float(iqm_low),
        "ci_high": float(iqm_high),
        "baseline_iqm": float(stats.iqm(y)),
        "baseline_ci_low": float(base_low),
        "baseline_ci_high": float(base_high),
        "diff": float(stats.iqm(x) - stats.iqm(y)),
        "diff_ci_low": float(diff_low),
        "diff_ci_high": float(diff_high),
        "mean_diff": float(np.mean(x) - np.mean(y)),
        "p_welch": stats.welch_p(x, y),
        "p_mwu": stats.mann_whitney_p(x, y),
        "p_mwu_min": stats.mann_whitney_min_p(len(x), len(y)),
        "hedges_g": stats.hedges_g(x, y),
        "prob_improvement": float(stats.probability_of_improvement(x, y)),
        "poi_ci_low": float(poi_low),
        "poi_ci_high": float(poi_high),
    }


def performance_profile(
    scores: pd.DataFrame, metric: str = "final_return", *, n_taus: int = 101
) -> pd.DataFrame:
    """Performance profiles (Agarwal et al.): per env and variant, the fraction of runs with
    ``metric`` > tau over a grid of tau spanning the env's scores, with its exact 95%
    (Clopper-Pearson) band. Columns: env, variant, n, tau, fraction, ci_low, ci_high."""
    _check_metric(scores, metric)
    frames = []
    for env in _order(scores["env"]):
        in_env = pd.to_numeric(scores.loc[scores["env"] == env, metric], errors="coerce").dropna()
        if in_env.empty:
            continue
        # A margin either side so every profile is seen to start at 1 and end at 0.
        margin = 0.05 * (in_env.max() - in_env.min()) or 1.0
        taus = np.linspace(in_env.min() - margin, in_env.max() + margin, n_taus)
        for variant in _order(scores.loc[scores["env"] == env, "variant"]):
            x = _values(scores, metric, variant, env)
            if len(x) == 0:
                continue
            above = (x[None, :] > taus[:, None]).sum(axis=1)
            low, high = intervals.fraction_ci(above, len(x))
            frames.append(
                pd.DataFrame(
                    {
                        "env": env,
                        "variant": variant,
                        "n": len(x),
                        "tau": taus,
                        "fraction": above / len(x),
                        "ci_low": low,
                        "ci_high": high,
                    }
                )
            )
    columns = ["env", "variant", "n", "tau", "fraction", "ci_low", "ci_high"]
    return (
        pd.concat(frames, ignore_index=True)[columns] if frames else pd.DataFrame(columns=columns)
    )
