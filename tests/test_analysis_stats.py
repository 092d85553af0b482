"""Statistics on synthetic data with known truth: IQM, bootstrap CIs, tests, Holm, effect
sizes, power, aggregates, comparisons, 2x2 effects, curves and profiles."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis import (
    AnalysisError,
    aggregate,
    bootstrap_ci,
    compare,
    factorial_effects,
    hedges_g,
    holm_bonferroni,
    iqm,
    learning_curve,
    mann_whitney_p,
    performance_profile,
    probability_of_improvement,
    seeds_needed,
    welch_p,
)

from .conftest_analysis import scores_frame


def test_iqm_is_scipy_trim_mean_on_the_pooled_array():
    rng = np.random.default_rng(0)
    per_env = {"env-a": rng.normal(0, 1, 7), "env-b": rng.normal(100, 30, 5)}
    scores = pd.concat([scores_frame({"algo": x}, env=env) for env, x in per_env.items()])
    table = aggregate(scores).set_index("env")
    pooled = np.concatenate(list(per_env.values()))
    assert table.loc["all envs", "iqm"] == pytest.approx(sps.trim_mean(pooled, 0.25), rel=1e-12)
    assert table.loc["all envs", "n"] == 12
    for env, x in per_env.items():
        assert table.loc[env, "iqm"] == pytest.approx(sps.trim_mean(x, 0.25), rel=1e-12)
        assert table.loc[env, "median"] == pytest.approx(np.median(x))
    assert iqm(np.arange(8.0)) == pytest.approx(3.5)  # mean of 2, 3, 4, 5


def test_across_env_mean_ci_is_stratified():
    # Two envs on very different scales: the pooled mean's error comes from each env's own
    # spread (sd 1.58 each: se 0.5, t(8) -> half-width 1.15); an unstratified bootstrap would
    # swing by hundreds as the number of runs from the high env varies.
    low, high = np.arange(5.0), 1000 + np.arange(5.0)
    scores = pd.concat(
        [scores_frame({"algo": low}, env="a"), scores_frame({"algo": high}, env="b")]
    )
    row = aggregate(scores).set_index("env").loc["all envs"]
    assert row["mean_ci_high"] - row["mean_ci_low"] == pytest.approx(
        2 * sps.t.ppf(0.975, 8) * 0.5
    )
    unstratified = bootstrap_ci([np.concatenate([low, high])], np.mean, n_resamples=2000)
    assert unstratified[1] - unstratified[0] > 300


def test_bootstrap_ci_covers_the_true_iqm_in_at_least_90_percent_of_studies():
    # The population IQM of N(mu, s) is mu (symmetric distribution).
    rng = np.random.default_rng(123)
    mu, covered = 5.0, 0
    for study in range(200):
        x = rng.normal(mu, 2.0, size=10)
        low, high = bootstrap_ci([x], iqm, n_resamples=2000, seed=study)
        covered += low <= mu <= high
    assert covered / 200 >= 0.90


def test_bootstrap_is_deterministic_and_undefined_for_one_seed():
    x = np.array([1.0, 4.0, 2.0, 8.0, 5.0])
    assert bootstrap_ci([x], iqm) == bootstrap_ci([x], iqm)
    assert all(np.isnan(bootstrap_ci([x[:1]], iqm)))


def test_welch_and_mann_whitney_p_values_equal_scipys():
    rng = np.random.default_rng(7)
    for _ in range(5):
        x, y = rng.normal(1, 2, 6), rng.normal(0, 1, 8)
        assert welch_p(x, y) == pytest.approx(
            sps.ttest_ind(x, y, equal_var=False).pvalue, rel=1e-12
        )
        assert mann_whitney_p(x, y) == pytest.approx(
            sps.mannwhitneyu(x, y, alternative="two-sided").pvalue, rel=1e-12
        )
    assert np.isnan(welch_p(x[:1], y))


def test_holm_matches_a_hand_worked_example():
    # m = 4. Sorted: 0.005, 0.01, 0.03, 0.04 -> times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04;
    # running maximum -> 0.02, 0.03, 0.06, 0.06; back in the input order:
    p = [0.01, 0.04, 0.03, 0.005]
    np.testing.assert_allclose(holm_bonferroni(p), [0.03, 0.06, 0.06, 0.02])
    # Capped at 1; NaNs stay NaN and are not counted as tests (m = 2 here).
    np.testing.assert_allclose(holm_bonferroni([0.6, np.nan, 0.02]), [0.6, np.nan, 0.04])
    np.testing.assert_allclose(holm_bonferroni([0.5, 0.7]), [1.0, 1.0])


def test_hedges_g_by_hand():
    x, y = np.array([2.0, 4.0, 6.0]), np.array([1.0, 2.0, 3.0])
    # means 4 and 2; variances 4 and 1; pooled sd sqrt((2*4 + 2*1) / 4) = sqrt(2.5);
    # J = 1 - 3 / (4 * 6 - 9) = 0.8
    assert hedges_g(x, y) == pytest.approx(0.8 * 2 / np.sqrt(2.5))
    assert hedges_g(y, x) == pytest.approx(-0.8 * 2 / np.sqrt(2.5))


def test_probability_of_improvement_counts_ties_as_half():
    x, y = np.array([1.0, 2.0]), np.array([1.0, 1.0])
    assert probability_of_improvement(x, y) == pytest.approx(0.75)  # (0.5 + 0.5 + 1 + 1) / 4
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 4, 7).astype(float), rng.integers(0, 4, 5).astype(float)
    u = sps.mannwhitneyu(x, y, alternative="two-sided").statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / (7 * 5))


def test_seeds_needed_matches_cohens_power_table():
    # Two-sided alpha 0.05, power 0.8 (Cohen 1988): d = 0.5 -> 64, 0.8 -> 26, 1.0 -> 17.
    assert seeds_needed(0.5) == 64
    assert seeds_needed(0.8) == 26
    assert seeds_needed(-1.0) == 17
    assert seeds_needed(0.0) == np.inf
    assert seeds_needed(0.01) == np.inf  # more than 1000
    assert np.isnan(seeds_needed(np.nan))


def test_a_two_sd_effect_with_10_seeds_is_significant_and_a_null_one_rarely():
    rng = np.random.default_rng(2024)
    hits = [welch_p(rng.normal(2, 1, 10), rng.normal(0, 1, 10)) < 0.05 for _ in range(100)]
    assert np.mean(hits) >= 0.95
    studies = 200
    null_welch = [welch_p(rng.normal(0, 1, 10), rng.normal(0, 1, 10)) for _ in range(studies)]
    null_mwu = [mann_whitney_p(rng.normal(0, 1, 10), rng.normal(0, 1, 10)) for _ in range(studies)]
    tolerance = 2.5 * np.sqrt(0.05 * 0.95 / studies)  # Monte Carlo error of a 5% rate
    assert np.mean(np.array(null_welch) < 0.05) <= 0.05 + tolerance
    assert np.mean(np.array(null_mwu) < 0.05) <= 0.05 + tolerance


def test_compare_calls_a_two_sd_effect_significant_with_its_numbers():
    rng = np.random.default_rng(11)
    base, better = rng.normal(0, 1, 10), rng.normal(2, 1, 10)
    scores = scores_frame({"base": base, "better": better})
    row = compare(scores, metrics=["final_return"]).iloc[0]
    assert (row["variant"], row["baseline"], row["n"], row["n_baseline"]) == (
        "better",
        "base",
        10,
        10,
    )
    assert row["diff"] == pytest.approx(iqm(better) - iqm(base))
    assert row["diff_ci_low"] > 0  # the interval excludes no-difference
    assert row["p_welch"] == pytest.approx(sps.ttest_ind(better, base, equal_var=False).pvalue)
    assert row["p_holm"] == pytest.approx(row["p_welch"])  # a single comparison
    assert row["p_holm"] < 0.05
    assert row["hedges_g"] == pytest.approx(hedges_g(better, base))
    assert row["seeds_needed"] == seeds_needed(row["hedges_g"]) <= 10  # one test: alpha itself
    assert row["poi_ci_low"] <= row["prob_improvement"] <= row["poi_ci_high"]


def test_compare_holm_corrects_across_every_comparison():
    rng = np.random.default_rng(5)
    scores = scores_frame(
        {"a": rng.normal(0, 1, 6), "b": rng.normal(1, 1, 6), "c": rng.normal(0.5, 1, 6)}
    )
    scores["auc"] = scores["final_return"] + rng.normal(0, 0.1, len(scores))
    table = compare(scores, metrics=["final_return", "auc"])
    assert len(table) == 4
    np.testing.assert_allclose(table["p_holm"], holm_bonferroni(table["p_welch"]))
    assert (table["p_holm"] >= table["p_welch"]).all()


def test_compare_rejects_a_baseline_that_is_not_in_the_data():
    scores = scores_frame({"td3": [1.0, 2.0], "td3-fork": [2.0, 3.0]})
    with pytest.raises(AnalysisError, match=r"baseline 'sac' is not a variant.*td3, td3-fork"):
        compare(scores, baseline="sac")
    with pytest.raises(AnalysisError, match="unknown metric 'nope'"):
        compare(scores, metrics=["nope"])


def test_factorial_effects_recover_known_main_effects_and_interaction():
    # Cell IQMs 0, 10, 5, 25 (td3, fork, bc, fork-bc): FORK main ((10-0)+(25-5))/2 = 15,
    # BC main ((5-0)+(25-10))/2 = 10, interaction on the same scale ((25-5)-(10-0))/2 = 5:
    # FORK's gain is 15 + 5 = 20 with BC on and 15 - 5 = 10 with BC off.
    cells = {
        "td3": (False, False, 0.0),
        "td3-fork": (True, False, 10.0),
        "td3-bc": (False, True, 5.0),
        "td3-fork-bc": (True, True, 25.0),
    }
    jitter = np.array([-0.2, -0.1, 0.0, 0.1, 0.2])
    rows = [
        {"variant": v, "env": "e", "seed": i, "fork": f, "bc": b, "final_return": c + j}
        for v, (f, b, c) in cells.items()
        for i, j in enumerate(jitter)
    ]
    effects = factorial_effects(pd.DataFrame(rows)).set_index("effect")
    truth = {"FORK main effect": 15.0, "BC main effect": 10.0, "FORK x BC interaction": 5.0}
    for name, value in truth.items():
        assert effects.loc[name, "estimate"] == pytest.approx(value)
        assert effects.loc[name, "ci_low"] <= value <= effects.loc[name, "ci_high"]
    # Every contrast has the same standard error here (weights +-1/2 on four cells with the
    # same spread): the winsorized sd of the jitter is 0.158, so se = sqrt(4 * 0.25 * se_cell^2).
    jitter_se = np.sqrt(4 * np.var(np.clip(jitter, -0.1, 0.1), ddof=1) / (3 * 2))
    se = np.sqrt(4 * 0.25 * jitter_se**2)
    df = (4 * (0.25 * jitter_se**2)) ** 2 / (4 * (0.25 * jitter_se**2) ** 2 / 2)  # 8
    half = sps.t.ppf(0.975, df) * se
    for name, value in truth.items():
        assert effects.loc[name, "ci_high"] - effects.loc[name, "ci_low"] == pytest.approx(2 * half)
        p = 2 * sps.t.sf(value / se, df)
        assert effects.loc[name, "p"] == pytest.approx(p)
    np.testing.assert_allclose(effects["p_holm"], holm_bonferroni(effects["p"]))
    # Not a 2x2 (no bc column): no effects.
    assert factorial_effects(pd.DataFrame(rows).drop(columns="bc")).empty


def test_learning_curve_is_the_iqm_across_seeds_at_each_step():
    rng = np.random.default_rng(9)
    rows = [
        {
            "variant": "v",
            "env": "e",
            "seed": s,
            "step": t,
            "episode": t // 10,
            "eval_return_mean": rng.normal(t, 5),
        }
        for s in range(6)
        for t in (0, 100, 200)
    ]
    tidy = pd.DataFrame(rows)
    curve = learning_curve(tidy).set_index("step")
    for t in (0, 100, 200):
        at = tidy.loc[tidy["step"] == t, "eval_return_mean"]
        assert curve.loc[t, "iqm"] == pytest.approx(sps.trim_mean(at, 0.25))
        assert curve.loc[t, "ci_low"] <= curve.loc[t, "iqm"] <= curve.loc[t, "ci_high"]
        assert curve.loc[t, "n"] == 6
    by_episode = learning_curve(tidy, "episode", grid_points=3)
    assert by_episode["episode"].tolist() == [0, 10, 20]


def test_performance_profile_is_the_fraction_of_runs_above_tau():
    scores = scores_frame({"v": [1.0, 2.0, 3.0, 4.0]})
    profile = performance_profile(scores, n_taus=23)
    assert profile["tau"].min() < 1 and profile["tau"].max() > 4  # spans every score
    by_tau = profile.set_index("tau")["fraction"]
    assert by_tau.iloc[0] == 1.0 and by_tau.iloc[-1] == 0.0
    assert by_tau[(by_tau.index > 2) & (by_tau.index < 3)].eq(0.5).all()
    expected = [np.mean(np.array([1.0, 2, 3, 4]) > t) for t in profile["tau"]]
    np.testing.assert_allclose(profile["fraction"], expected)
    assert (profile["ci_low"] <= profile["fraction"]).all()
    assert (profile["fraction"] <= profile["ci_high"]).all()
