"""Per-run scores on hand-made runs: final return, AUC, thresholds (censored), stability,
episodes to a 100-episode training mean."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import AnalysisError, score_runs
from analysis.numbers.load import validate_tidy

THRESHOLD = 300.0


def _tidy(runs: dict[tuple[str, int], list[float]], every: int = 1000) -> pd.DataFrame:
    rows = []
    for (variant, seed), returns in runs.items():
        for i, value in enumerate(returns):
            rows.append(
                {
                    "study": "s",
                    "variant": variant,
                    "env": "BipedalWalker-v3",
                    "seed": seed,
                    "step": i * every,
                    "episode": i * 3,
                    "eval_return_mean": value,
                    "trial_id": f"{variant}-{seed}",
                    "fork": variant == "fork",
                    "actor_loss": np.random.rand(),
                }
            )
    tidy, _ = validate_tidy(pd.DataFrame(rows))
    return tidy


def _by_run(scores: pd.DataFrame) -> pd.DataFrame:
    return scores.set_index(["variant", "seed"])


def test_final_return_auc_and_best():
    tidy = _tidy({("base", 0): [0, 100, 200, 310, 320, 250, 305]})
    row = _by_run(score_runs(tidy)).loc[("base", 0)]
    assert row["final_return"] == pytest.approx((320 + 250 + 305) / 3)
    assert row["auc"] == pytest.approx(np.mean([0, 100, 200, 310, 320, 250, 305]))
    assert row["best_return"] == 320
    assert _by_run(score_runs(tidy, k_final=1)).loc[("base", 0), "final_return"] == 305
    assert row["n_evals"] == 7 and row["last_step"] == 6000


def test_threshold_steps_and_stability_after_first_reaching_it():
    tidy = _tidy({("base", 0): [0, 100, 200, 310, 320, 250, 305]})
    row = _by_run(score_runs(tidy, threshold=THRESHOLD)).loc[("base", 0)]
    assert bool(row["reached_threshold"])
    assert row["steps_to_threshold"] == 3000
    assert row["episodes_to_threshold"] == 9
    # After the first 310: later evaluations 320, 250, 305 -> 2 of 3 still >= 300;
    # running best 310, 320, 320, 320 -> largest drop 320 - 250 = 70.
    assert row["frac_above_after"] == pytest.approx(2 / 3)
    assert row["max_drop_after"] == pytest.approx(70)


def test_a_run_that_never_reaches_the_threshold_is_kept_as_censored():
    tidy = _tidy({("base", 0): [0, 100, 200, 310], ("base", 1): [0, 50, 120, 290]})
    scores = _by_run(score_runs(tidy, threshold=THRESHOLD))
    censored = scores.loc[("base", 1)]
    assert len(scores) == 2  # not dropped
    assert not bool(censored["reached_threshold"])
    assert censored["steps_to_threshold"] is pd.NA
    assert censored["last_step"] == 3000  # the censoring point
    assert np.isnan(censored["frac_above_after"])
    assert scores["steps_to_threshold"].dtype == "Int64"


def test_at_step_takes_exactly_that_evaluation_or_fails_clearly():
    tidy = _tidy({("base", 0): [0, 100, 200, 310], ("base", 1): [5, 50, 120]})
    scores = _by_run(score_runs(tidy, at_step=2000))
    assert scores.loc[("base", 0), "final_return"] == 200
    assert scores.loc[("base", 1), "final_return"] == 120
    lacking = score_runs(tidy, at_step=3000)
    assert np.isnan(_by_run(lacking).loc[("base", 1), "final_return"])
    assert any("no evaluation at step 3,000" in w for w in lacking.attrs["warnings"])
    with pytest.raises(AnalysisError, match=r"no run has an evaluation at step 2,500.*every 1,000"):
        score_runs(tidy, at_step=2500)
    with pytest.raises(AnalysisError, match="k_final must be a positive integer"):
        score_runs(tidy, k_final=0)


def test_factor_columns_are_carried_and_per_evaluation_columns_are_not():
    tidy = _tidy({("base", 0): [0, 1], ("fork", 0): [0, 2]})
    scores = score_runs(tidy)
    assert "fork" in scores and "actor_loss" not in scores
    assert _by_run(scores).loc[("fork", 0), "fork"]
    assert list(scores["variant"]) == ["base", "fork"]  # order of appearance

    # the training logs' actor terms and discard count are per evaluation even where a run
    # never used them (no FORK term, nothing discarded: one value throughout)
    logged = tidy.assign(td3_term=tidy["step"] * -0.5, fork_term=np.nan, bc_term=0.1,
                         episodes_discarded=0)
    with_logs = score_runs(logged)
    assert not {"td3_term", "fork_term", "bc_term", "episodes_discarded"} & set(with_logs)
    pd.testing.assert_frame_equal(with_logs, scores)


def _episodes(returns_per_run: dict[tuple[str, int], np.ndarray]) -> pd.DataFrame:
    rows = [
        {"variant": v, "env": "BipedalWalker-v3", "seed": s, "episode": i + 1, "return": r}
        for (v, s), returns in returns_per_run.items()
        for i, r in enumerate(returns)
    ]
    return pd.DataFrame(rows)


def test_episodes_until_the_100_episode_training_mean_reaches_the_threshold():
    tidy = _tidy({("base", 0): [0, 100], ("base", 1): [0, 100]})
    # Run 0: 100 episodes at 250 then 350s: the mean of the last 100 reaches 300 when 50 of
    # them are 350s, i.e. after episode 150. Run 1 stays at 299: censored at 400 episodes.
    solved = np.concatenate([np.full(100, 250.0), np.full(100, 350.0)])
    episodes = _episodes({("base", 0): solved, ("base", 1): np.full(400, 299.0)})
    scores = _by_run(score_runs(tidy, threshold=THRESHOLD, episodes_df=episodes))
    assert scores.loc[("base", 0), "episodes_to_train_mean"] == 150
    assert bool(scores.loc[("base", 0), "train_mean_reached"])
    assert not bool(scores.loc[("base", 1), "train_mean_reached"])
    assert scores.loc[("base", 1), "episodes_to_train_mean"] is pd.NA
    assert scores.loc[("base", 1), "train_episodes"] == 400
    without = score_runs(tidy)
    assert without["train_mean_reached"].isna().all()
