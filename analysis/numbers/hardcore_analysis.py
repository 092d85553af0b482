"""What the Hardcore report shows, computed (and validated) before anything is written: the
progress of every planned run, the milestones of each run, the fall evaluation and what two
runs per arm can tell."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from algos.schema import RUN_KEYS

from . import stats
from .errors import AnalysisError
from .hardcore_falls import Falls, load_falls
from .hardcore_references import ENV, STUDY_EPISODES
from .load import Study, load_study
from .scores import TRAIN_WINDOW, check_threshold, milestones

K_FINAL = 3  # final return: the mean of the last 3 evaluations, as in the study reports
EVIDENCE_ALPHA = 0.05  # one comparison per score: no correction
MILESTONE_COLUMNS = [
    "variant", "env", "seed", "status", "steps", "episodes", "stop_reason", "stop_detail",
    "first_episode_at_threshold", "first_episode_step", "best_episode_return",
    "best_train_mean", "best_train_mean_episode", "best_train_mean_step",
    "train_mean_at_study_episodes", "step_at_study_episodes", "frac_last_100_at_threshold",
    "train_mean_last_100", "train_mean_reached", "episodes_to_train_mean", "steps_to_train_mean",
    "first_eval_at_threshold_step", "best_eval", "best_eval_step", "last_eval", "last_eval_std",
    "last_eval_step", "final_return", "wall_time_s", "steps_per_sec",
]


@dataclass
class Hardcore:
    """Everything the report shows."""

    study: Study
    threshold: float
    variants: list[str]  # the study's order: the baseline first
    milestones: pd.DataFrame
    progress: pd.DataFrame
    falls: Falls | None
    evidence: pd.DataFrame
    warnings: list[str]


def run_extras(episodes: pd.DataFrame, evaluations: pd.DataFrame, threshold: float) -> dict:
    """The milestones :func:`analysis.numbers.scores.milestones` leaves out: where the best
    100-episode training mean ended, the mean at the study's 1800 episodes, the fraction of
    the last 100 training episodes at the threshold, the last evaluation's spread."""
    episodes = episodes.sort_values("episode")
    returns = episodes["return"].to_numpy(float)
    numbers = episodes["episode"].to_numpy(int)
    ends = pd.to_numeric(episodes["step"], errors="coerce").to_numpy(float)
    window = pd.Series(returns).rolling(TRAIN_WINDOW, min_periods=TRAIN_WINDOW).mean()
    full = len(returns) >= TRAIN_WINDOW
    best = int(np.nanargmax(window.to_numpy())) if full else None  # first of equal maxima
    at_study = STUDY_EPISODES - 1 if len(returns) >= STUDY_EPISODES else None
    evaluations = evaluations.sort_values("step")
    return {
        "best_train_mean_episode": pd.NA if best is None else int(numbers[best]),
        "best_train_mean_step": pd.NA if best is None else int(ends[best]),
        "train_mean_at_study_episodes": np.nan if at_study is None else float(window[at_study]),
        "step_at_study_episodes": pd.NA if at_study is None else int(ends[at_study]),
        "frac_last_100_at_threshold": (float(np.mean(returns[-TRAIN_WINDOW:] >= threshold))
                                       if full else np.nan),
        "train_mean_last_100": float(returns[-TRAIN_WINDOW:].mean()) if full else np.nan,
        "last_eval_std": float(evaluations["eval_return_std"].iloc[-1]),
        "final_return": float(evaluations["eval_return_mean"].iloc[-K_FINAL:].mean()),
        "status": (str(evaluations["status"].iloc[-1]) if "status" in evaluations
                   else "unknown"),
    }


def hardcore_milestones(study: Study, threshold: float) -> pd.DataFrame:
    """One row per run: the walker report's milestones and :func:`run_extras`."""
    table = milestones(study, threshold)
    warnings = list(table.attrs.get("warnings", []))
    evaluations = dict(list(study.tidy.groupby(RUN_KEYS, sort=False)))
    episodes = dict(list(study.episodes.groupby(RUN_KEYS, sort=False)))
    extras = pd.DataFrame([run_extras(episodes[key], evaluations[key], threshold)
                           for key in table[RUN_KEYS].itertuples(index=False, name=None)])
    table = pd.concat([table.reset_index(drop=True), extras], axis=1)
    for column in ("best_train_mean_episode", "best_train_mean_step", "step_at_study_episodes"):
        table[column] = table[column].astype("Int64")
    for column in ("wall_time_s", "steps_per_sec"):
        if column not in table:
            table[column] = np.nan
    table = table[MILESTONE_COLUMNS].copy()
    table.attrs["warnings"] = warnings
    return table


def planned_runs(study: Study) -> list[tuple]:
    """(variant, env, seed) of every run meta.json plans, else of every run in the data."""
    meta = study.meta or {}
    if all(meta.get(k) for k in ("variants", "envs", "seeds")):
        return [(v, e, int(s)) for v in meta["variants"] for e in meta["envs"]
                for s in meta["seeds"]]
    return list(study.tidy[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))


def progress_table(study: Study, table: pd.DataFrame) -> pd.DataFrame:
    """Every planned run: its status and the steps and episodes it has reached, against
    the budget's limits (a planned run without data is ``pending``)."""
    meta = study.meta or {}
    step_limits = meta.get("steps_by_env") or {}
    episode_limits = meta.get("episodes_by_env") or {}
    have = {tuple(r[k] for k in RUN_KEYS): r for _, r in table.iterrows()}
    rows = []
    for key in planned_runs(study):
        r = have.get(key)
        env = key[1]
        rows.append({
            "variant": key[0], "env": env, "seed": key[2],
            "status": "pending" if r is None else r["status"],
            "steps": pd.NA if r is None else int(r["steps"]),
            "step_limit": step_limits.get(env, pd.NA),
            "episodes": pd.NA if r is None else int(r["episodes"]),
            "episode_limit": episode_limits.get(env, pd.NA),
            "last_eval": np.nan if r is None else r["last_eval"],
            "last_eval_step": pd.NA if r is None else int(r["last_eval_step"]),
        })
    return pd.DataFrame(rows)


def _evidence_row(metric: str, label: str, values: dict, variant: str, baseline: str) -> dict:
    x, y = np.asarray(values.get(variant, []), float), np.asarray(values.get(baseline, []), float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    g = stats.hedges_g(x, y)
    return {"metric": metric, "label": label, "variant": variant, "baseline": baseline,
            "n_variant": len(x), "n_baseline": len(y),
            "values_variant": " ".join(f"{v:.6g}" for v in x),
            "values_baseline": " ".join(f"{v:.6g}" for v in y),
            "mean_diff": x.mean() - y.mean() if len(x) and len(y) else np.nan,
            "hedges_g": g, "alpha": EVIDENCE_ALPHA,
            "seeds_needed": stats.seeds_needed(g, alpha=EVIDENCE_ALPHA)}


def evidence_table(table: pd.DataFrame, falls: Falls | None, variants: list[str]) -> pd.DataFrame:
    """Per score and arm against the baseline: the runs' values, Hedges' g and the seeds
    per arm a two-sided t-test at 0.05 would need for 80% power against that g."""
    scores = {"final_return": (f"final return (mean of the last {K_FINAL} evaluations)",
                               table.set_index(["variant", "seed"])["final_return"]),
              "train_mean_last_100": ("mean of the last 100 training episodes",
                                      table.set_index(["variant", "seed"])["train_mean_last_100"])}
    if falls is not None:
        for actor in ("final", "best"):
            runs = falls.by_run[falls.by_run["actor"] == actor]
            if len(runs):
                scores[f"finish_rate_{actor}"] = (
                    f"fraction of the fall courses finished by the {actor} actor",
                    runs.set_index(["variant", "seed"])["finished_rate"])
    rows = []
    for metric, (label, series) in scores.items():
        values = {v: series[series.index.get_level_values(0) == v].tolist() for v in variants}
        rows += [_evidence_row(metric, label, values, v, variants[0]) for v in variants[1:]]
    return pd.DataFrame(rows)


def _check_study(study: Study) -> list[str]:
    envs = list(pd.unique(study.tidy["env"]))
    if envs != [ENV]:
        raise AnalysisError(f"the hardcore report covers {ENV}; {study.source} holds "
                            f"{', '.join(envs)} (use python -m analysis report or walker)")
    if study.episodes is None:
        raise AnalysisError(f"the hardcore report needs the training episodes: no "
                            f"episodes.csv beside {study.source}")
    have = set(study.episodes[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))
    lacking = [f"{v} seed {s}" for v, e, s in
               study.tidy[RUN_KEYS].drop_duplicates().itertuples(index=False) if (v, e, s) not in have]
    if lacking:
        raise AnalysisError(f"episodes.csv has no training episodes for {', '.join(lacking)}")
    # Runs end at the episode budget, before the step budget, by design: the progress table
    # says where each did.
    return [w for w in study.warnings if "stop before step" not in w]


def analyse_hardcore(results: str | Path, out: str | Path, threshold: float = 300.0) -> Hardcore:
    """Load and check the study and the fall evaluation in ``out``; compute every table.
    Raises :class:`AnalysisError` for input the report cannot use (before writing)."""
    threshold = check_threshold(threshold)
    study = load_study(results)
    warnings = _check_study(study)
    variants = list(pd.unique(study.tidy["variant"]))
    table = hardcore_milestones(study, threshold)
    progress = progress_table(study, table)
    if not (open_runs := progress[progress["status"] != "finished"]).empty:
        raise AnalysisError(
            f"{len(open_runs)} of {len(progress)} planned runs in {study.source} have not "
            "finished (" + ", ".join(f"{r.variant} seed {r.seed}: {r.status}"
                                     for r in open_runs.itertuples()) + "); the Hardcore report "
            "is of finished runs, and python -m ablations.progress EXPERIMENT shows them meanwhile")
    falls = load_falls(out, variants)
    if falls is not None:
        ours = set(table[["variant", "seed"]].itertuples(index=False, name=None))
        theirs = set(falls.episodes[["variant", "seed"]].drop_duplicates()
                     .itertuples(index=False, name=None))
        if theirs - ours:
            raise AnalysisError(f"falls.csv in {out} has runs the study does not: "
                                + ", ".join(f"{v} seed {s}" for v, s in sorted(theirs - ours)))
    return Hardcore(study=study, threshold=threshold, variants=variants, milestones=table,
                    progress=progress, falls=falls,
                    evidence=evidence_table(table, falls, variants),
                    warnings=warnings + list(table.attrs.get("warnings", [])))
