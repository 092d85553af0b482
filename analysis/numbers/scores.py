"""Per-run scores: one row per (variant, env, seed) from the tidy evaluation table, and the
milestones of the walker report's long runs (one row per seed, in training episodes)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from algos.components import logged_columns
from algos.schema import RUN_KEYS, TIDY_OPTIONAL, TIDY_REQUIRED, run_name

from .errors import AnalysisError
from .formats import missing
from .load import Study
from .walker_claims import STUDY_SCORE, STUDY_STREAK

TRAIN_WINDOW = 100  # BipedalWalker counts as solved at a 100-episode mean of 300
# Columns that vary within a run, so they are never carried to the per-run table: the
# evaluation's keys, and the training logs' actor terms (the declared components' columns
# too) and discard count (constant in a run that never used them, e.g. no episode
# discarded, yet no factor of it).
LOGGED_PER_EVALUATION = ("td3_term", "fork_term", *logged_columns(), "episodes_discarded")
PER_EVALUATION = set(TIDY_REQUIRED) | set(TIDY_OPTIONAL) | set(LOGGED_PER_EVALUATION)
SCORE_METRICS = ("final_return", "auc", "best_return")


def _check_options(k_final: int, at_step: int | None, threshold: float) -> None:
    if isinstance(k_final, bool) or not isinstance(k_final, (int, np.integer)) or k_final < 1:
        raise AnalysisError(f"k_final must be a positive integer, got {k_final!r}")
    if at_step is not None and (
        isinstance(at_step, bool) or not isinstance(at_step, (int, np.integer)) or at_step < 0
    ):
        raise AnalysisError(f"at_step must be a non-negative integer step, got {at_step!r}")
    if not isinstance(threshold, (int, float, np.number)) or not math.isfinite(threshold):
        raise AnalysisError(f"threshold must be a finite number, got {threshold!r}")


def check_threshold(threshold) -> float:
    """The long-run reports' threshold, checked: a non-negative finite return."""
    if (
        isinstance(threshold, bool)
        or not isinstance(threshold, (int, float, np.number))
        or not math.isfinite(threshold)
        or threshold < 0
    ):
        raise AnalysisError(
            f"threshold must be a non-negative finite return (e.g. {STUDY_SCORE:g}), got {threshold!r}"
        )
    return float(threshold)


def run_constant_columns(df: pd.DataFrame) -> list[str]:
    """Extra columns with one value per run (the study's factors, e.g. ``fork``, ``bc``,
    ``init``): carried into the per-run table."""
    extra = [c for c in df.columns if c not in PER_EVALUATION]
    if not extra:
        return []
    distinct = df.groupby(RUN_KEYS, sort=False)[extra].nunique(dropna=False)
    return [c for c in extra if (distinct[c] <= 1).all()]


def _threshold_scores(
    steps: np.ndarray, episodes: np.ndarray, returns: np.ndarray, threshold: float
) -> dict:
    above = np.flatnonzero(returns >= threshold)
    if len(above) == 0:
        # Censored: the run never got there within its steps; kept, with reached=False.
        return {
            "reached_threshold": False,
            "steps_to_threshold": pd.NA,
            "episodes_to_threshold": pd.NA,
            "frac_above_after": np.nan,
            "max_drop_after": np.nan,
        }
    first = above[0]
    later = returns[first + 1 :]
    since = returns[first:]
    episode = episodes[first]
    return {
        "reached_threshold": True,
        "steps_to_threshold": int(steps[first]),
        "episodes_to_threshold": pd.NA if np.isnan(episode) else int(episode),
        # Runs can collapse after solving: how much of the rest stays solved, and the
        # deepest fall from the best return seen so far.
        "frac_above_after": float(np.mean(later >= threshold)) if len(later) else np.nan,
        "max_drop_after": float(np.max(np.maximum.accumulate(since) - since)),
    }


def _train_mean_scores(returns: np.ndarray | None, threshold: float) -> dict:
    if returns is None:
        return {
            "train_episodes": pd.NA,
            "train_mean_reached": pd.NA,
            "episodes_to_train_mean": pd.NA,
        }
    # Full windows only: a mean over fewer than 100 episodes is not the solved criterion.
    window = pd.Series(returns).rolling(TRAIN_WINDOW, min_periods=TRAIN_WINDOW).mean()
    hits = np.flatnonzero(window.to_numpy() >= threshold)
    return {
        "train_episodes": len(returns),
        "train_mean_reached": bool(len(hits)),
        "episodes_to_train_mean": int(hits[0] + 1) if len(hits) else pd.NA,
    }


def score_runs(
    df: pd.DataFrame,
    k_final: int = 3,
    at_step: int | None = None,
    threshold: float = 300.0,
    episodes_df: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Score every run of a validated tidy table (see :func:`analysis.load_results`).

    Returns one row per (variant, env, seed) with the run's factor columns and:

    - ``final_return``: mean of the run's last ``k_final`` evaluations, or, with
      ``at_step``, its evaluation at exactly that step (NaN, with a warning, for a run
      without one; an error when no run has it);
    - ``auc``: mean evaluation return over all evaluations (area under the learning
      curve divided by its length, for evenly spaced evaluations); with ``at_step``, over
      the evaluations up to that step (NaN for a run without one);
    - ``best_return``: the best evaluation;
    - ``reached_threshold``, ``steps_to_threshold``, ``episodes_to_threshold``: first
      evaluation >= ``threshold``. A run that never gets there keeps
      ``reached_threshold=False`` and NA steps: censored at ``last_step``, not dropped;
    - ``frac_above_after``: fraction of the evaluations after that first one still
      >= ``threshold``; ``max_drop_after``: the largest drop below the running best from
      then on;
    - ``train_mean_reached``, ``episodes_to_train_mean``: from ``episodes_df`` (the
      training episodes), the number of episodes until the mean of the last 100 training
      returns first reaches ``threshold``, censored at ``train_episodes`` likewise.

    ``at_step`` changes ``final_return`` and ``auc``; the other scores use the whole run.
    Warnings are in ``result.attrs["warnings"]``.
    """
    _check_options(k_final, at_step, threshold)
    missing = [c for c in ("variant", "env", "seed", "step", "eval_return_mean") if c not in df]
    if missing:
        raise AnalysisError(
            f"score_runs needs column(s) {', '.join(missing)}; pass load_results() output"
        )
    if at_step is not None and not (df["step"] == at_step).any():
        steps = np.sort(df["step"].unique())
        spacing = np.unique(np.diff(steps))
        every = f" every {spacing[0]:,}" if len(spacing) == 1 else ""
        raise AnalysisError(
            f"no run has an evaluation at step {at_step:,}; evaluations run from "
            f"step {steps[0]:,} to {steps[-1]:,}{every}"
        )

    carried = run_constant_columns(df)
    train_returns: dict[tuple, np.ndarray] = {}
    if episodes_df is not None:
        for key, group in episodes_df.groupby(RUN_KEYS, sort=False):
            train_returns[key] = group.sort_values("episode")["return"].to_numpy(float)

    rows = []
    lacking_step = []
    for key, run in df.groupby(RUN_KEYS, sort=False):
        row = _score_run(key, run.sort_values("step"), k_final, at_step, threshold, carried)
        row.update(_train_mean_scores(train_returns.get(key), threshold))
        rows.append(row)
        if at_step is not None and not (run["step"] == at_step).any():
            lacking_step.append(run_name(*key))  # its final_return and auc are NaN
    warnings = _scoring_warnings(lacking_step, at_step, train_returns)
    return _score_table(rows, warnings, k_final, at_step, threshold)


def _score_run(key: tuple, run: pd.DataFrame, k_final: int, at_step: int | None,
               threshold: float, carried: list[str]) -> dict:
    """One run's row: its identity, factor columns and evaluation scores (``run`` sorted
    by step)."""
    steps = run["step"].to_numpy()
    returns = run["eval_return_mean"].to_numpy(float)
    episodes = run["episode"].to_numpy(float) if "episode" in run else np.full(len(run), np.nan)
    auc = float(np.mean(returns))
    if at_step is None:
        final = float(np.mean(returns[-k_final:]))
    elif (steps == at_step).any():
        final = float(returns[steps == at_step][0])
        auc = float(np.mean(returns[steps <= at_step]))  # the same stretch of the run
    else:
        final = auc = np.nan
    row = {"study": run["study"].iloc[0] if "study" in run else pd.NA}
    row.update(dict(zip(RUN_KEYS, key, strict=True)))
    row["trial_id"] = run["trial_id"].iloc[0] if "trial_id" in run else pd.NA
    row.update({c: run[c].iloc[0] for c in carried})
    row.update(
        {
            "n_evals": len(run),
            "last_step": int(steps[-1]),
            "final_return": final,
            "auc": auc,
            "best_return": float(np.max(returns)),
        }
    )
    row.update(_threshold_scores(steps, episodes, returns, threshold))
    return row


def _scoring_warnings(lacking_step: list[str], at_step: int | None,
                      train_returns: dict[tuple, np.ndarray]) -> list[str]:
    """What the scores lack: runs without the ``at_step`` evaluation, runs too short for a
    100-episode training mean."""
    warnings = []
    if lacking_step:
        warnings.append(
            f"{len(lacking_step)} run(s) have no evaluation at step {at_step:,} and no "
            f"final_return or auc: {', '.join(lacking_step[:8])}"
            + (f" and {len(lacking_step) - 8} more" if len(lacking_step) > 8 else "")
        )
    if train_returns:
        short = [
            run_name(*k) for k, r in train_returns.items() if len(r) < TRAIN_WINDOW
        ]
        if short:
            warnings.append(
                f"{len(short)} run(s) have fewer than {TRAIN_WINDOW} training episodes, so no "
                "100-episode training mean: " + ", ".join(short[:8])
            )
    return warnings


def _score_table(rows: list[dict], warnings: list[str], k_final: int, at_step: int | None,
                 threshold: float) -> pd.DataFrame:
    """The per-run rows as a table: whole numbers as Int64 (NA when censored), the
    definitions and warnings in ``attrs``."""
    scores = pd.DataFrame(rows)
    for column in (
        "steps_to_threshold",
        "episodes_to_threshold",
        "train_episodes",
        "episodes_to_train_mean",
    ):
        scores[column] = scores[column].astype("Int64")  # whole numbers, NA when censored
    scores["train_mean_reached"] = scores["train_mean_reached"].astype("boolean")
    scores["reached_threshold"] = scores["reached_threshold"].astype(bool)
    scores.attrs["warnings"] = warnings
    scores.attrs["final_definition"] = (
        f"evaluation at step {at_step:,}"
        if at_step is not None
        else f"mean of the last {k_final} evaluation{'s' if k_final > 1 else ''}"
    )
    scores.attrs["threshold"] = float(threshold)
    return scores


# --- the walker report's milestones ---------------------------------------------------------


def streaks(above: np.ndarray) -> list[tuple[int, int]]:
    """(start index, length) of every run of consecutive True values, in order."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], above.astype(int), [0]])))
    return [(int(s), int(e - s)) for s, e in zip(edges[::2], edges[1::2])]


def _limit(meta: dict, key: str, env: str):
    """A budget limit from meta.json: one value, or one per env (``steps_by_env``)."""
    value = meta.get(key)
    if isinstance(value, dict):
        return value.get(env)
    return value


def stop_reason(meta: dict | None, env: str, steps: int, returns: np.ndarray, status=None) -> tuple:
    """Why a run ended, from meta.json's target and limits: (code, words).

    The harness stops a run after the first training episode at which the mean raw return
    of the last ``target_window`` episodes is at least ``target_return``; else at the step
    (or episode) limit. Anything else (an error, an interrupted run) is said as such."""
    meta = meta or {}
    overrides = meta.get("overrides") or {}
    target = overrides.get("target_return")
    window = int(overrides.get("target_window") or TRAIN_WINDOW)  # TD3Config's default: 100
    step_limit = _limit(meta, "steps", env)
    episode_limit = _limit(meta, "episodes", env)
    if target is not None and len(returns) >= window and returns[-window:].mean() >= target:
        return "target", f"target: the {window}-episode training mean reached {float(target):g}"
    if step_limit is not None and steps >= step_limit:
        return "step_limit", f"step limit ({int(step_limit):,} steps)"
    if episode_limit is not None and len(returns) >= episode_limit:
        return "episode_limit", f"episode limit ({int(episode_limit):,} episodes)"
    if not meta:
        return "unknown", "unknown (no meta.json)"
    status_text = "" if missing(status) else f"; trial status {status}"
    limit_text = f" of {int(step_limit):,}" if step_limit is not None else ""
    return "early", f"ended at step {steps:,}, before the step limit{limit_text}{status_text}"


def _int_or_na(x):
    return pd.NA if missing(x) else int(x)


def run_milestones(
    run: pd.DataFrame, episodes: pd.DataFrame, score: pd.Series, meta: dict | None, threshold: float
) -> dict:
    """The milestones of one run from its evaluations (``run``), its training episodes and
    its :func:`analysis.score_runs` row (which gives the evaluation threshold and the
    100-episode mean, so they are defined exactly as in the other reports)."""
    run = run.sort_values("step")
    episodes = episodes.sort_values("episode")
    returns = episodes["return"].to_numpy(float)
    numbers = episodes["episode"].to_numpy(int)
    if "step" in episodes:
        ends = pd.to_numeric(episodes["step"], errors="coerce").to_numpy(float)
    else:
        ends = np.full(len(episodes), np.nan)
    above = returns >= threshold
    hits = np.flatnonzero(above)
    runs_above = streaks(above)
    longest = max(runs_above, key=lambda s: s[1], default=(None, 0))
    long_enough = [s for s in runs_above if s[1] >= STUDY_STREAK]
    window = pd.Series(returns).rolling(TRAIN_WINDOW, min_periods=TRAIN_WINDOW).mean()
    mean_hit = score["episodes_to_train_mean"]
    best = int(np.argmax(run["eval_return_mean"].to_numpy(float)))
    steps = int(score["last_step"])
    status = run["status"].iloc[-1] if "status" in run else None
    code, detail = stop_reason(meta, str(score["env"]), steps, returns, status)
    mean_reached = not missing(score["train_mean_reached"]) and bool(score["train_mean_reached"])
    row = {
        "variant": score["variant"],
        "env": score["env"],
        "seed": int(score["seed"]),
        "threshold": threshold,
        "steps": steps,
        "episodes": len(returns),
        "stop_reason": code,
        "stop_detail": detail,
        "first_episode_at_threshold": int(numbers[hits[0]]) if len(hits) else pd.NA,
        "first_episode_step": _int_or_na(ends[hits[0]]) if len(hits) else pd.NA,
        "best_episode_return": float(returns.max()),
        "train_mean_reached": mean_reached,
        "episodes_to_train_mean": mean_hit,
        "steps_to_train_mean": pd.NA if missing(mean_hit) else _int_or_na(ends[int(mean_hit) - 1]),
        "best_train_mean": float(window.max()) if window.notna().any() else np.nan,
        "longest_streak": longest[1],
        "longest_streak_from": pd.NA if longest[0] is None else int(numbers[longest[0]]),
        f"streak_{STUDY_STREAK}_from": int(numbers[long_enough[0][0]]) if long_enough else pd.NA,
        "first_eval_at_threshold_step": score["steps_to_threshold"],
        "best_eval": float(run["eval_return_mean"].iloc[best]),
        "best_eval_step": int(run["step"].iloc[best]),
        "last_eval": float(run["eval_return_mean"].iloc[-1]),
        "last_eval_step": int(run["step"].iloc[-1]),
    }
    if "wall_time_s" in run:
        wall = pd.to_numeric(run["wall_time_s"], errors="coerce").iloc[-1]
        row["wall_time_s"] = float(wall) if wall > 0 else np.nan
        row["steps_per_sec"] = steps / wall if wall > 0 else np.nan
    return row


def milestones(study: Study, threshold: float) -> pd.DataFrame:
    """One row per seed (see ``analysis/README.md`` for the columns)."""
    scores = score_runs(study.tidy, threshold=threshold, episodes_df=study.episodes)
    evaluations = dict(list(study.tidy.groupby(RUN_KEYS, sort=False)))
    episodes = dict(list(study.episodes.groupby(RUN_KEYS, sort=False)))
    rows = []
    for _, score in scores.iterrows():
        key = tuple(score[k] for k in RUN_KEYS)
        rows.append(run_milestones(evaluations[key], episodes[key], score, study.meta, threshold))
    table = pd.DataFrame(rows)
    for column in (
        "first_episode_at_threshold",
        "first_episode_step",
        "episodes_to_train_mean",
        "steps_to_train_mean",
        "longest_streak_from",
        f"streak_{STUDY_STREAK}_from",
        "first_eval_at_threshold_step",
    ):
        table[column] = table[column].astype("Int64")  # whole numbers, NA when not reached
    table.attrs["warnings"] = scores.attrs.get("warnings", [])
    return table


def censored_median(steps: pd.Series) -> float:
    """Median steps to the threshold, a seed that never got there counting as later than
    any that did: inf when the median falls on such a seed."""
    return float(np.median(pd.to_numeric(steps, errors="coerce").astype(float).fillna(np.inf)))


def run_times(tidy: pd.DataFrame) -> pd.Series:
    """Each run's own training and evaluation seconds (its last ``wall_time_s``, summed over
    resumes by the loop), by (variant, env, seed) in the table's order; NaN where unknown,
    empty when the table has no timings."""
    if "wall_time_s" not in tidy:
        return pd.Series(dtype=float)
    return tidy.groupby(["variant", "env", "seed"], sort=False)["wall_time_s"].max()
