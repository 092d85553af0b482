"""The walker report's sections: the milestones per seed, each seed against the study and the
FORK authors, the walker's GIF and the figures' captions."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ..numbers.load import read_meta
from ..numbers.same_config import SameConfig, collapsed
from ..numbers.scores import TRAIN_WINDOW, censored_median
from ..numbers.walker_analysis import Walker
from ..numbers.walker_claims import (
    STUDY_ENV,
    STUDY_FIRST_EPISODES,
    STUDY_NAME,
    STUDY_SCORE,
    STUDY_STREAK,
    STUDY_STREAK_FROM,
)
from . import markdown as md

GIF_META = "gif.json"


def _milestone_cells(r: pd.Series, w: Walker) -> list[str]:
    first = (
        f"episode {r['first_episode_at_threshold']}{md.at_step(r['first_episode_step'])}"
        if not md.missing(r["first_episode_at_threshold"])
        else f"never (best episode {md.num(r['best_episode_return'])})"
    )
    mean = (
        f"after {md.steps(r['episodes_to_train_mean'])} episodes{md.at_step(r['steps_to_train_mean'])}"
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


def milestones_section(w: Walker) -> str:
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
    header = ["milestone"] + [f"seed {s}" for s in w.milestones["seed"]]
    return (
        f"## Milestones per seed\n\nTraining episodes: raw env returns, numbered from 1; an "
        f"episode's step is the env step at its end. The {TRAIN_WINDOW}-episode mean counts full "
        "windows only; a run that never gets there is censored at its last episode (or step). "
        "Also in `milestones.csv`." + _stop_text(w) + "\n\n" + md.transposed(labels, columns, header)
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
            f"{int(r['episodes_to_train_mean']):,} episodes{md.at_step(r['steps_to_train_mean'])}"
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


def comparison_section(w: Walker) -> str:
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


def gif_section(folder: Path, gif: dict | None) -> str:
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


def figures_section(w: Walker) -> str:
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


def same_config_section(same: SameConfig | None, variant: str, env: str, threshold: float) -> str:
    """The section on the same config in another study (empty without one)."""
    if same is None:
        return ""
    thr = f"{threshold:g}"
    s = same.scores
    seeds = ", ".join(str(int(x)) for x in s["seed"])
    steps = ", ".join(sorted({f"{int(x):,}" for x in s["last_step"]}))
    text = [
        f"`{same.source}` (study `{same.study}`) ran {variant} on {env} with the same "
        f"configuration for {steps} steps, seeds {seeds}."
    ]
    for seed, (agrees, step) in same.agreement.items():
        text.append(
            f"Seed {seed} is in both: its evaluations agree exactly up to step {step:,}."
            if agrees
            else f"Seed {seed} is in both, but its evaluations differ from step {step:,}: "
            "not the same configuration or code."
        )
    falls = []
    for _, r in s.iterrows():
        seed = int(r["seed"])
        if collapsed(r, threshold):
            here = " (also a seed of this report)" if seed in same.agreement else " (not run in this report)"
            low_step, low = same.lowest_after[seed]
            last_step, last = same.last_evals[seed]
            falls.append(
                f"seed {seed}{here} reached {thr} at step {int(r['steps_to_threshold']):,} "
                f"(best evaluation {md.num(r['best_return'])}) and then collapsed to "
                f"{md.num(low)} at step {low_step:,} (a drop of {md.num(r['max_drop_after'])} "
                f"from its best); its last evaluation was {md.num(last)} at step {last_step:,}"
            )
    if falls:
        text.append(
            "There, " + "; ".join(falls) + ". This report's runs stopped at their target, so "
            "they cannot show whether they would have collapsed too."
        )
    else:
        text.append(
            f"None of its seeds collapsed (lost more than {thr} from its best) after reaching {thr}."
        )
    return (
        "## The same config in another study\n\n" + " ".join(text) + " (Collapsed: after first "
        f"reaching {thr}, lost more than {thr} from its best evaluation.)"
    )
