"""The report of long "learn to walk" runs: one variant on BipedalWalker, a few seeds, each
trained until its 100-episode training mean reaches a target (or a step limit).

The component reports (:mod:`analysis.report`) ask which variant scores higher; this one
asks when each seed learned to walk, in the study's own terms (training episodes, the
100-episode mean, streaks of 300+ episodes), and how that compares with what the study
("Learning to walk with TD3-FORK+BC") and the FORK authors report. Every number in the
README comes from the data; the only typed-in numbers are the study's claims below.

Like the other reports it is self-contained and deterministic: the folder holds copies of
its inputs, and README.md and ``milestones.csv`` regenerate byte for byte
(:func:`check_walker_report`).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import markdown as md
from . import report_files as files
from .errors import AnalysisError
from .load import (
    FORK_AUTHORS_STUDY,
    RUN_KEYS,
    Study,
    load_reference_curves,
    load_study,
    read_meta,
    validate_tidy,
)
from .report import ReportOptions, resolve_reference
from .same_config import SameConfig, load_same_config
from .same_config import section as same_config_section
from .scores import TRAIN_WINDOW, score_runs

# What the study reports for BipedalWalker-v3 (the claims this report checks).
STUDY_NAME = "Learning to walk with TD3-FORK+BC"
STUDY_ENV = "BipedalWalker-v3"
STUDY_SCORE = 300.0
STUDY_FIRST_EPISODES = (300, 400)  # a score of 300 first reached between these episodes
STUDY_STREAK = 100  # ... and 300+ for this many consecutive episodes
STUDY_STREAK_FROM = 645  # ... from this episode on
REFERENCE_VARIANT = "td3-fork"  # the FORK authors' curves we compare with
# Their curves are drawn up to our last step, never past the data they are compared with.
WALKER_FILES = ("README.md", "milestones.csv")  # what check compares byte for byte
FIGURES = ("training_episodes.png", "evaluations.png")
GIF_META = "gif.json"


@dataclass
class Walker:
    """Everything the report shows, computed (and validated) before anything is written."""

    study: Study
    threshold: float
    reference_option: str | None  # as given: "auto", a path or None
    reference: str | None  # resolved path, None when there is none
    milestones: pd.DataFrame
    fork_curves: pd.DataFrame | None  # the FORK authors' TD3-FORK evaluations on our env
    fork_scores: pd.DataFrame | None  # their first evaluation >= threshold, per seed
    has_wall_time: bool
    warnings: list[str]
    same_config_option: str | None = None  # as given
    same_config: SameConfig | None = None

    @property
    def variant(self) -> str:
        return str(self.milestones["variant"].iloc[0])

    @property
    def env(self) -> str:
        return str(self.milestones["env"].iloc[0])


# --- milestones ----------------------------------------------------------------------------


def _check_threshold(threshold) -> float:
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
    status_text = "" if md.missing(status) else f"; trial status {status}"
    limit_text = f" of {int(step_limit):,}" if step_limit is not None else ""
    return "early", f"ended at step {steps:,}, before the step limit{limit_text}{status_text}"


def _int_or_na(x):
    return pd.NA if md.missing(x) else int(x)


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
    mean_reached = not md.missing(score["train_mean_reached"]) and bool(score["train_mean_reached"])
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
        "steps_to_train_mean": pd.NA if md.missing(mean_hit) else _int_or_na(ends[int(mean_hit) - 1]),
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


def fork_reference(reference: str | None, env: str, threshold: float):
    """The FORK authors' TD3-FORK curves on ``env`` and, per seed, their first evaluation
    >= ``threshold`` (scored by :func:`analysis.score_runs`, as ours are); (None, None)
    when the reference holds none."""
    if reference is None:
        return None, None
    try:
        curves = load_reference_curves(reference, env)
    except KeyError as exc:  # a table, but not of curves
        raise AnalysisError(f"reference {reference} is not a tidy table of curves: no column {exc}") from None
    curves = curves[curves["variant"] == REFERENCE_VARIANT]
    if curves.empty:
        return None, None
    tidy, _ = validate_tidy(curves.assign(study=FORK_AUTHORS_STUDY), source=str(reference))
    scores = score_runs(tidy, threshold=threshold)
    return tidy, scores[["seed", "reached_threshold", "steps_to_threshold", "last_step"]]


def censored_median(steps: pd.Series) -> float:
    """Median steps to the threshold, a seed that never got there counting as later than
    any that did: inf when the median falls on such a seed."""
    return float(np.median(pd.to_numeric(steps, errors="coerce").astype(float).fillna(np.inf)))


def analyse_walker(
    results: str | Path,
    threshold: float = 300.0,
    reference: str | None = "auto",
    same_config: str | None = None,
) -> Walker:
    """Load and check a walker study and compute its milestones. Raises
    :class:`AnalysisError` for input this report cannot use (before anything is written)."""
    threshold = _check_threshold(threshold)
    resolved = resolve_reference(reference)
    study = load_study(results)
    tidy = study.tidy
    for column in ("variant", "env"):
        values = list(pd.unique(tidy[column]))
        if len(values) > 1:
            raise AnalysisError(
                f"the walker report covers one variant on one env; {study.source} holds "
                f"{column}s {', '.join(values)} (use python -m analysis report for a comparison)"
            )
    if study.episodes is None:
        problem = [w for w in study.warnings if "episodes" in w and "missing column" in w]
        raise AnalysisError(
            problem[0]
            if problem
            else f"the walker report needs the training episodes: no episodes.csv beside {study.source}"
        )
    have = set(study.episodes[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))
    lacking = [f"seed {s}" for v, e, s in tidy[RUN_KEYS].drop_duplicates().itertuples(index=False)
               if (v, e, s) not in have]
    if lacking:
        raise AnalysisError(f"episodes.csv has no training episodes for {', '.join(lacking)}")
    table = milestones(study, threshold)
    fork_curves, fork_scores = fork_reference(resolved, table["env"].iloc[0], threshold)
    same = None
    if same_config is not None:
        same = load_same_config(
            same_config, str(table["variant"].iloc[0]), str(table["env"].iloc[0]), tidy, threshold
        )
    return Walker(
        study=study,
        threshold=threshold,
        reference_option=reference,
        reference=resolved,
        milestones=table,
        fork_curves=fork_curves,
        fork_scores=fork_scores,
        has_wall_time="wall_time_s" in tidy,
        # Runs that stop at the target end early by design (the milestones say why each
        # stopped), so the loader's warning about runs shorter than others is left out.
        warnings=[x for x in study.warnings if "stop before step" not in x]
        + list(table.attrs["warnings"]),
        same_config_option=same_config,
        same_config=same,
    )


# --- README --------------------------------------------------------------------------------


def _meta_value(meta: dict, key: str, render=str) -> str:
    value = meta.get(key)
    return "unknown" if value is None or value == "" else render(value)


def _setup_section(w: Walker) -> str:
    meta = w.study.meta or {}
    machine = meta.get("machine") if isinstance(meta.get("machine"), dict) else {}
    overrides = meta.get("overrides") or {}
    evaluation = meta.get("eval") if isinstance(meta.get("eval"), dict) else {}
    target = overrides.get("target_return")
    cadence = "unknown"
    if evaluation.get("every"):
        cadence = f"every {int(evaluation['every']):,} steps"
        if evaluation.get("episodes"):
            cadence += f", {int(evaluation['episodes'])} episodes each"
    tidy, episodes = w.study.tidy, w.study.episodes
    rows = [
        ["Study", f"`{tidy['study'].iloc[0]}`: {w.variant} on {w.env}"],
        ["Command (that made the data)", _meta_value(meta, "command", lambda c: f"`{c}`")],
        ["Budget", _meta_value(meta, "budget")],
        ["Seeds", _meta_value(meta, "seeds", lambda s: ", ".join(map(str, s)) + f" ({len(s)})")],
        ["Step limit", _meta_value(meta, "steps", md.per_env(md.steps))],
        [
            "Target return (stops a run)",
            "none" if target is None else f"{float(target):g}, the mean of the last "
            f"{int(overrides.get('target_window') or TRAIN_WINDOW)} training episodes",
        ],
        [
            "Overrides",
            ", ".join(f"{k}={v}" for k, v in overrides.items()) or ("none" if meta else "unknown"),
        ],
        ["Evaluation", cadence],
        [
            "Machine",
            "; ".join(f"{k}: {machine.get(k, 'unknown')}" for k in ("cpu", "cores", "torch", "commit"))
            if machine
            else "unknown",
        ],
        ["Started", _meta_value(meta, "started")],
        ["Finished", _meta_value(meta, "finished")],
        ["Wall time", _meta_value(meta, "wall_time_s", lambda s: f"{float(s):,.0f} s")],
        [
            "Data",
            f"{len(w.milestones)} run(s), {len(tidy):,} evaluations, {len(episodes):,} training episodes",
        ],
    ]
    if w.study.meta is None:
        rows.insert(0, ["meta.json", "absent: setup fields are unknown"])
    return "## Setup\n\n" + md.table(["field", "value"], rows)


def _at(step) -> str:
    return "" if md.missing(step) else f" (step {md.steps(step)})"


def _milestone_cells(r: pd.Series, w: Walker) -> list[str]:
    first = (
        f"episode {r['first_episode_at_threshold']}{_at(r['first_episode_step'])}"
        if not md.missing(r["first_episode_at_threshold"])
        else f"never (best episode {md.num(r['best_episode_return'])})"
    )
    mean = (
        f"after {md.steps(r['episodes_to_train_mean'])} episodes{_at(r['steps_to_train_mean'])}"
        if r["train_mean_reached"]
        else f"not reached (censored at {r['episodes']:,} episodes; best {md.num(r['best_train_mean'])})"
    )
    streak100 = r[f"streak_{STUDY_STREAK}_from"]
    stopped = r["stop_reason"] == "target"
    if not md.missing(streak100):
        streak100_text = f"from episode {streak100}"
    elif stopped:
        streak100_text = f"censored: stopped at episode {r['episodes']:,}"
    else:
        streak100_text = "none"
    cells = [
        md.steps(r["steps"]),
        md.steps(r["episodes"]),
        r["stop_detail"],
        first,
        mean,
        f"{r['longest_streak']} episode{'s' if r['longest_streak'] != 1 else ''}"
        + ("" if md.missing(r["longest_streak_from"]) else f", from episode {r['longest_streak_from']}"),
        streak100_text,
        f"step {md.steps(r['first_eval_at_threshold_step'])}"
        if not md.missing(r["first_eval_at_threshold_step"])
        else f"not reached (censored at step {r['last_eval_step']:,})",
        f"{md.num(r['best_eval'])} at step {r['best_eval_step']:,}",
        f"{md.num(r['last_eval'])} at step {r['last_eval_step']:,}",
    ]
    if w.has_wall_time:
        cells.append(
            "n/a"
            if md.missing(r["steps_per_sec"])
            else f"{md.num(r['steps_per_sec'])} ({r['wall_time_s']:,.0f} s)"
        )
    return cells


def _milestones_section(w: Walker) -> str:
    thr = f"{w.threshold:g}"
    labels = [
        "Env steps run",
        "Training episodes run",
        "Why it stopped",
        f"First training episode >= {thr}",
        f"{TRAIN_WINDOW}-episode training mean >= {thr}",
        f"Longest streak of training episodes >= {thr}",
        f"First {STUDY_STREAK} consecutive training episodes >= {thr}",
        f"First evaluation >= {thr}",
        "Best evaluation",
        "Last evaluation",
    ]
    if w.has_wall_time:
        labels.append("Env steps/s (wall time of the run)")
    columns = [_milestone_cells(r, w) for _, r in w.milestones.iterrows()]
    rows = [[label] + [c[i] for c in columns] for i, label in enumerate(labels)]
    header = ["milestone"] + [f"seed {s}" for s in w.milestones["seed"]]
    return (
        f"## Milestones per seed\n\nTraining episodes: raw env returns, numbered from 1; an "
        f"episode's step is the env step at its end. The {TRAIN_WINDOW}-episode mean counts full "
        "windows only; a run that never gets there is censored at its last episode (or step). "
        "Also in `milestones.csv`." + _stop_text(w) + "\n\n" + md.table(header, rows)
    )


def _stop_text(w: Walker) -> str:
    """Which runs the target rule stopped, and what that leaves unobserved."""
    stopped = w.milestones[w.milestones["stop_reason"] == "target"]
    if stopped.empty:
        return ""
    seeds = " and ".join(", ".join(f"{s}" for s in stopped["seed"]).rsplit(", ", 1))
    overrides = (w.study.meta or {}).get("overrides") or {}
    window = int(overrides.get("target_window") or TRAIN_WINDOW)
    target = float(overrides.get("target_return"))
    return (
        f"\n\n**Seed{'s' if len(stopped) > 1 else ''} {seeds} "
        f"{'were' if len(stopped) > 1 else 'was'} stopped by the target rule**: a run ends at "
        f"the first training episode at which its {window}-episode training mean reaches "
        f"{target:g}. Nothing after the stop was observed, so every milestone that needs later "
        f"episodes is censored at the stop: a streak still running then, {STUDY_STREAK} "
        f"consecutive episodes of {w.threshold:g}+ (the study reports them from episode "
        f"{STUDY_STREAK_FROM}), and any collapse after solving."
    )


def _compare_episode(episode) -> str:
    low, high = STUDY_FIRST_EPISODES
    if episode < low:
        return f"earlier than the study's episodes {low}-{high}"
    if episode > high:
        return f"later than the study's episodes {low}-{high}"
    return f"within the study's episodes {low}-{high}"


def _fork_sentence(r: pd.Series, w: Walker) -> str:
    if w.fork_scores is None:
        return ""
    median = censored_median(w.fork_scores["steps_to_threshold"])
    thr = f"{w.threshold:g}"
    if math.isinf(median):
        return f" The FORK authors' median TD3-FORK seed never evaluated at {thr} or more."
    median_text = f"{median:,.0f}"
    first = r["first_eval_at_threshold_step"]
    if not md.missing(first):
        relation = (
            "fewer steps than" if first < median else "more steps than" if first > median else "as many as"
        )
        return (
            f" Its first evaluation >= {thr} came at step {int(first):,}: {relation} the FORK "
            f"authors' TD3-FORK median of {median_text}."
        )
    last = int(r["last_eval_step"])
    if last >= median:
        return (
            f" No evaluation reached {thr} within its {last:,} steps, longer than the FORK "
            f"authors' TD3-FORK median of {median_text} steps: slower than their median seed."
        )
    return (
        f" No evaluation reached {thr} within its {last:,} steps; the FORK authors' TD3-FORK "
        f"median is {median_text}, so this run stopped too early to tell whether it is slower."
    )


def seed_comparison(r: pd.Series, w: Walker) -> str:
    """One seed against the study's claims and the FORK authors' TD3-FORK, in words that
    hold whether or not the seed reached the threshold."""
    thr = f"{w.threshold:g}"
    name = f"**Seed {r['seed']}**"
    if md.missing(r["first_episode_at_threshold"]):
        text = (
            f"{name} never had a training episode of {thr} or more in its {r['episodes']:,} "
            f"episodes ({r['steps']:,} steps)"
        )
    else:
        first = int(r["first_episode_at_threshold"])
        text = f"{name} first had a training episode of {thr} or more at episode {first:,}, " + (
            _compare_episode(first)
        )
    if r["train_mean_reached"]:
        text += (
            f". Its {TRAIN_WINDOW}-episode training mean reached {thr} after "
            f"{int(r['episodes_to_train_mean']):,} episodes{_at(r['steps_to_train_mean'])}"
        )
    else:
        text += (
            f". Its {TRAIN_WINDOW}-episode training mean did not reach {thr} (censored at "
            f"{r['episodes']:,} episodes; best {md.num(r['best_train_mean'])})"
        )
    streak_from = r[f"streak_{STUDY_STREAK}_from"]
    if md.missing(streak_from) and r["stop_reason"] == "target":
        text += (
            f", and the target rule stopped it at episode {r['episodes']:,}, before "
            f"{STUDY_STREAK} consecutive episodes of {thr}+ could be seen (longest streak "
            f"{r['longest_streak']} by then; censored); the study reports them from episode "
            f"{STUDY_STREAK_FROM}."
        )
    elif md.missing(streak_from):
        text += (
            f", and it never had {STUDY_STREAK} consecutive episodes of {thr}+ (longest streak "
            f"{r['longest_streak']}); the study reports them from episode {STUDY_STREAK_FROM}."
        )
    else:
        relation = (
            "earlier than" if streak_from < STUDY_STREAK_FROM
            else "later than" if streak_from > STUDY_STREAK_FROM
            else "as in"
        )
        text += (
            f", and it had {STUDY_STREAK} consecutive episodes of {thr}+ from episode "
            f"{int(streak_from):,}, {relation} the study (from episode {STUDY_STREAK_FROM})."
        )
    return text + _fork_sentence(r, w)


def _comparison_section(w: Walker) -> str:
    low, high = STUDY_FIRST_EPISODES
    intro = (
        f'The study ("{STUDY_NAME}") reports for {STUDY_ENV} a score of {STUDY_SCORE:g} first '
        f"reached between training episodes {low} and {high}, and {STUDY_SCORE:g}+ for "
        f"{STUDY_STREAK} consecutive episodes from episode {STUDY_STREAK_FROM}."
    )
    if w.threshold != STUDY_SCORE:
        intro += f" This report's threshold is {w.threshold:g}, so the comparison is only indicative."
    if w.env != STUDY_ENV:
        intro += f" These runs are on {w.env}, not {STUDY_ENV}: not directly comparable."
    if w.fork_scores is not None:
        fork = w.fork_scores
        per_seed = ", ".join(
            f"{int(t):,} (seed {s})" if ok else f"not reached by {last:,} (seed {s})"
            for s, ok, t, last in fork.itertuples(index=False)
        )
        median = censored_median(fork["steps_to_threshold"])
        intro += (
            f" The FORK authors' TD3-FORK ({len(fork)} seeds, `{md.display_path(w.reference)}`) first "
            f"evaluated at {w.threshold:g} or more at step {per_seed}; median "
            + ("not reached" if math.isinf(median) else f"{median:,.0f}")
            + "."
        )
    elif w.reference is not None:
        intro += f" The reference `{md.display_path(w.reference)}` has no TD3-FORK runs on {w.env}."
    else:
        intro += " No FORK-authors reference (none given, or the default file is absent)."
    lines = [f"- {seed_comparison(r, w)}" for _, r in w.milestones.iterrows()]
    return "## Against the study and the FORK authors\n\n" + intro + "\n\n" + "\n".join(lines)


def read_gif_meta(folder: Path) -> dict | None:
    """``gif.json`` in the report folder (written by whoever rendered the walker), or None."""
    return read_meta(folder, GIF_META)


def _gif_section(folder: Path, gif: dict | None) -> str:
    if gif is None:
        return ""
    name = str(gif.get("gif") or "walker.gif")
    shown = f"![walker]({name})" if (folder / name).is_file() else f"(`{name}` is not in this folder)"
    ret = gif.get("return")
    length = gif.get("length")
    facts = [
        f"seed {gif['seed']}" if gif.get("seed") is not None else "seed unknown",
        f"actor `{gif['actor']}`" if gif.get("actor") else "actor unknown",
        f"return {float(ret):.1f}" if isinstance(ret, (int, float)) else "return unknown",
        f"{int(length):,} steps" if isinstance(length, (int, float)) else "length unknown",
    ]
    command = f"`{gif['command']}`" if gif.get("command") else "unknown"
    actors = sorted(p.name for p in folder.glob("actor_seed*.pt"))
    return (
        f"## The walker\n\n{shown}\n\nOne episode: {', '.join(facts)}. Made with {command}.\n\n"
        "Actors in this folder: " + (", ".join(f"`{a}`" for a in actors) if actors else "none") + "."
    )


def _figures_section(w: Walker) -> str:
    low, high = STUDY_FIRST_EPISODES
    if w.fork_curves is not None:
        reach = w.milestones["last_eval_step"].max()
        fork = (
            f" Dashed, with a band: the FORK authors' TD3-FORK ({w.fork_curves['seed'].nunique()} "
            f"seeds), median and min-max, up to step {reach:,}, the last step of these runs."
        )
    else:
        fork = ""
    last_episode = int(w.milestones["episodes"].max())
    if STUDY_STREAK_FROM <= last_episode:
        streak_mark = (
            f"; dashed: episode {STUDY_STREAK_FROM}, from which the study has {STUDY_STREAK} "
            "consecutive 300+ episodes"
        )
    else:
        streak_mark = (
            f". The study's {STUDY_STREAK} consecutive 300+ episodes from episode "
            f"{STUDY_STREAK_FROM} lie past these runs' last episode ({last_episode:,}), so "
            "that mark is not drawn"
        )
    return "\n\n".join(
        [
            "## Figures",
            "### Training episodes",
            f"Each training episode's return (faint) and the {TRAIN_WINDOW}-episode moving mean "
            f"(solid, full windows only), one colour per seed; dotted: {w.threshold:g}. Shaded: "
            f"the study's episodes {low}-{high} (300 first reached){streak_mark}.",
            "![Training episodes](figures/training_episodes.png)",
            "### Evaluations",
            "Evaluation return (mean over the evaluation episodes) against env steps, one colour "
            f"per seed; dotted: {w.threshold:g}." + fork,
            "![Evaluations](figures/evaluations.png)",
        ]
    )


def render_walker_readme(w: Walker, out: str | Path) -> str:
    """README.md of the report folder ``out`` (its gif.json and actor files included)."""
    out_text = md.display_path(out)
    flags = ReportOptions(threshold=w.threshold, reference=w.reference_option).flags()
    if w.same_config_option is not None:
        flags = (flags + " " if flags else "") + f"--same-config {md.display_path(w.same_config_option)}"
    args = f"{out_text}/tidy.csv --out {out_text}" + (f" {flags}" if flags else "")
    warnings = "\n".join(f"- {x}" for x in w.warnings) if w.warnings else "None."
    sections = [
        f"# Learning to walk: `{w.variant}` on {w.env}",
        "Generated by `python -m analysis walker` from the tables in this folder (`tidy.csv`, "
        "`episodes.csv`, `meta.json`). Regenerate (README.md and `milestones.csv` come out byte "
        f"for byte the same):\n\n```\npython -m analysis walker {args}\n```\n\n"
        f"Check that this folder is up to date: `python -m analysis walker-check {args}`",
        _setup_section(w),
        "## Warnings\n\n" + warnings,
        _milestones_section(w),
        _comparison_section(w),
        same_config_section(w.same_config, w.variant, w.env, w.threshold),
        _gif_section(Path(out), read_gif_meta(Path(out))),
        _figures_section(w),
        "## Files\n\n`milestones.csv` (one row per seed; floats to 6 significant digits), the "
        "inputs `tidy.csv`, `episodes.csv`, `meta.json`, and `figures/`.",
    ]
    return "\n\n".join(s for s in sections if s) + "\n"


# --- figures -------------------------------------------------------------------------------


def _seed_colors(seeds) -> dict:
    """One colour per seed, the same in both figures (and as in figures.plot_training_episodes)."""
    import seaborn as sns

    seeds = sorted(seeds)
    return dict(zip(seeds, sns.color_palette("husl", n_colors=len(seeds))))


def _finish(fig, ax, threshold: float, low: float, high: float, path: Path) -> Path:
    from . import figures

    # Always drawn: reaching it is what this report is about, even for a run far below it.
    figures.threshold_line(ax, threshold, min(low, threshold), max(high, threshold))
    figures.legend_below(fig, ax)
    return figures.save_figure(fig, path)


def plot_walker_training(episodes: pd.DataFrame, path: Path, threshold: float) -> Path:
    """Training returns (faint) and their 100-episode moving mean (solid, full windows only,
    so it crosses the threshold where the milestone says) per seed, with the study's
    milestones: the episodes where it first scored 300 and where its 100-episode streak began."""
    from . import figures

    plt = figures.plt
    colors = _seed_colors(episodes["seed"].unique())
    with figures.figure_style():
        fig, ax = plt.subplots(figsize=(8.0, 4.4))
        low, high = STUDY_FIRST_EPISODES
        ax.axvspan(low, high, color="0.6", alpha=0.18, lw=0, label=f"study: {STUDY_SCORE:g} reached")
        last = int(episodes.groupby("seed")["episode"].max().max())
        if STUDY_STREAK_FROM <= last:  # a study mark past our data would compare with nothing
            ax.axvline(
                STUDY_STREAK_FROM,
                color="0.3",
                lw=1.0,
                ls="--",
                label=f"study: {STUDY_STREAK} × {STUDY_SCORE:g}+ from here",
            )
        for seed, run in episodes.groupby("seed", sort=True):
            run = run.sort_values("episode")
            moving = run["return"].rolling(TRAIN_WINDOW, min_periods=TRAIN_WINDOW).mean()
            ax.plot(run["episode"], run["return"], color=colors[seed], lw=0.5, alpha=0.25)
            ax.plot(run["episode"], moving, color=colors[seed], lw=1.6, label=f"seed {seed}")
        ax.set_xlim(0, 1.02 * last)
        ax.set_xlabel("training episode")
        figures.episode_axis(ax)
        ax.set_ylabel("episode return")
        return _finish(fig, ax, threshold, episodes["return"].min(), episodes["return"].max(), path)


def plot_walker_evaluations(
    tidy: pd.DataFrame, path: Path, threshold: float, fork_curves: pd.DataFrame | None
) -> Path:
    """Evaluation return per seed against env steps; the FORK authors' TD3-FORK dashed
    (median and min-max band over their seeds) up to our last step, not past it."""
    from . import figures

    plt = figures.plt
    colors = _seed_colors(tidy["seed"].unique())
    low, high = tidy["eval_return_mean"].min(), tidy["eval_return_mean"].max()
    with figures.figure_style():
        fig, ax = plt.subplots(figsize=(8.0, 4.4))
        if fork_curves is not None:
            shown = fork_curves[fork_curves["step"] <= tidy["step"].max()]
            matrix = shown.pivot(index="step", columns="seed", values="eval_return_mean")
            lowest, highest = matrix.min(axis=1), matrix.max(axis=1)
            ax.fill_between(matrix.index, lowest, highest, color="0.5", alpha=0.15, lw=0)
            ax.plot(
                matrix.index,
                matrix.median(axis=1),
                color="0.3",
                lw=1.2,
                ls="--",
                label=f"{figures.REFERENCE_LABEL}: TD3-FORK (median, min-max of {matrix.shape[1]} seeds)",
            )
            low, high = min(low, lowest.min()), max(high, highest.max())
        for seed, run in tidy.groupby("seed", sort=True):
            ax.plot(run["step"], run["eval_return_mean"], color=colors[seed], lw=1.6, label=f"seed {seed}")
        figures.steps_axis(ax)
        ax.set_xlim(0, tidy["step"].max())
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        return _finish(fig, ax, threshold, low, high, path)


# --- writing and checking ------------------------------------------------------------------


def write_walker_report(
    results: str | Path,
    out: str | Path,
    threshold: float = 300.0,
    reference: str | None = "auto",
    *,
    same_config: str | None = None,
    render_figures: bool = True,
    write_to: str | Path | None = None,
) -> Path:
    """Write the walker report of ``results`` (a results folder or tidy file) to ``out``:
    copies of the inputs, ``milestones.csv``, ``figures/`` and README.md.

    ``gif.json`` and the ``actor_seed*.pt`` files are read from ``out`` (someone else puts
    them there). ``write_to`` writes elsewhere while README.md still describes ``out`` (used
    by :func:`check_walker_report`). Returns the folder written."""
    w = analyse_walker(results, threshold, reference, same_config)
    out = Path(out)
    read_gif_meta(out)  # a broken gif.json is bad input too: fail before writing
    target = Path(write_to) if write_to is not None else out
    target.mkdir(parents=True, exist_ok=True)
    if write_to is None:
        files.copy_inputs(w.study, target)
    if render_figures:
        plot_walker_training(w.study.episodes, target / "figures" / FIGURES[0], w.threshold)
        plot_walker_evaluations(w.study.tidy, target / "figures" / FIGURES[1], w.threshold, w.fork_curves)
    md.write_csv(w.milestones, target / "milestones.csv")
    readme = render_walker_readme(w, out)
    (target / "README.md").write_text(readme, encoding="utf-8", newline="\n")
    return target


def check_walker_report(
    results: str | Path,
    out: str | Path,
    threshold: float = 300.0,
    reference: str | None = "auto",
    *,
    same_config: str | None = None,
) -> list[str]:
    """Regenerate the report in a temporary folder (with ``out``'s gif.json) and compare
    README.md and ``milestones.csv`` with ``out``'s byte for byte, and that the figures
    exist. One entry per problem; empty when up to date."""
    out = Path(out)
    problems = []
    with tempfile.TemporaryDirectory(prefix="analysis-walker-check-") as tmp:
        fresh = write_walker_report(
            results, out, threshold, reference, same_config=same_config, render_figures=False,
            write_to=tmp,
        )
        for name in WALKER_FILES:
            old_path = out / name
            if not old_path.is_file():
                problems.append(f"{name} missing")
                continue
            old, new = old_path.read_bytes(), (fresh / name).read_bytes()
            if old != new:
                problems.append(f"{name} differs (first at line {files.first_difference(old, new)})")
    problems += [f"figures/{f} missing" for f in FIGURES if not (out / "figures" / f).is_file()]
    return problems
