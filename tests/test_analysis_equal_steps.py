"""Runs compared at equal env steps: the common step, each run's score there, the test."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from analysis.numbers.equal_steps import common_steps, equal_step_comparison, scores_at
from analysis.numbers.errors import AnalysisError


def _run(variant, seed, returns, every=100, env="E"):
    return pd.DataFrame({"study": "s", "variant": variant, "env": env, "seed": seed,
                         "step": [every * (i + 1) for i in range(len(returns))],
                         "eval_return_mean": returns})


def _tidy():
    # the baseline runs 6 evaluations; one arm's seed 1 stops at step 400
    return pd.concat([
        _run("base", 0, [0, 10, 20, 30, 40, 50]),
        _run("base", 1, [0, 0, 30, 60, 90, 120]),
        _run("arm", 0, [5, 5, 5, 5, 500, 500]),
        _run("arm", 1, [1, 2, 3, 4]),
    ], ignore_index=True)


def test_the_common_step_is_the_shortest_run_s_last_evaluation():
    assert common_steps(_tidy()) == {"E": 400}
    two_envs = pd.concat([_tidy(), _run("base", 0, [1, 2], env="F")])
    assert common_steps(two_envs) == {"E": 400, "F": 200}


def test_each_run_is_scored_by_its_last_evaluations_up_to_that_step():
    runs = scores_at(_tidy(), {"E": 400}).set_index(["variant", "seed"])
    # steps 200, 300, 400: base s0 10, 20, 30 -> 20; base s1 0, 30, 60 -> 30; arm s0 5;
    # arm s1 2, 3, 4 -> 3. arm s0's later 500s are not counted.
    assert runs["final_return_at_step"].to_dict() == {
        ("base", 0): 20.0, ("base", 1): 30.0, ("arm", 0): 5.0, ("arm", 1): 3.0}
    assert (runs["last_eval_step"] == 400).all() and (runs["evaluations"] == 3).all()
    assert scores_at(_tidy(), {"E": 150}, k=3)["evaluations"].tolist() == [1, 1, 1, 1]


def test_the_comparison_is_welch_s_on_the_scores_at_the_common_step():
    [row] = equal_step_comparison(_tidy(), "base").to_dict("records")
    x, y = np.array([5.0, 3.0]), np.array([20.0, 30.0])
    assert row["at_step"] == 400 and row["n_variant"] == row["n_baseline"] == 2
    assert row["mean_diff"] == pytest.approx(4.0 - 25.0)
    assert row["welch_p"] == pytest.approx(scipy_stats.ttest_ind(x, y, equal_var=False).pvalue)
    # Welch's interval by hand: se^2 = 2/2 + 50/2 = 26, df by Welch-Satterthwaite
    se2x, se2y = x.var(ddof=1) / 2, y.var(ddof=1) / 2
    df = (se2x + se2y) ** 2 / (se2x**2 + se2y**2)
    half = scipy_stats.t.ppf(0.975, df) * math.sqrt(se2x + se2y)
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((-21.0 - half, -21.0 + half))


def test_a_missing_baseline_or_a_bad_k_is_one_line():
    with pytest.raises(AnalysisError, match="no 'td3-fork' runs on E.*arms: base, arm"):
        equal_step_comparison(_tidy(), "td3-fork")
    with pytest.raises(AnalysisError, match="k must be a positive integer, got 0"):
        scores_at(_tidy(), {"E": 400}, k=0)
