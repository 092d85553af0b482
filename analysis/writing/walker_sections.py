"""The walker report's own sections: each seed against the study and the FORK authors, the
same config in another study, the walker's GIF and the figures."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ..numbers.load import read_meta
from ..numbers.same_config import collapsed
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
from .report_kind import Figure

GIF_META = "gif.json"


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


def figures(w: Walker) -> list[Figure]:
    """The training episodes against the study's milestones, the evaluations against the
    FORK authors' TD3-FORK."""
    from . import long_run_figures as plot  # matplotlib only when drawn

    low, high = STUDY_FIRST_EPISODES
    fork = "" if w.fork_curves is None else (
        f" Dashed, with a band: the FORK authors' TD3-FORK ({w.fork_curves['seed'].nunique()} "
        "seeds), median and min-max, up to step "
        f"{w.milestones['last_eval_step'].max():,}, the last step of these runs.")
    last_episode = int(w.milestones["episodes"].max())
    streak_mark = (f"; dashed: episode {STUDY_STREAK_FROM}, from which the study has "
                   f"{STUDY_STREAK} consecutive 300+ episodes" if STUDY_STREAK_FROM <= last_episode
                   else f". The study's {STUDY_STREAK} consecutive 300+ episodes from episode "
                   f"{STUDY_STREAK_FROM} lie past these runs' last episode ({last_episode:,}), "
                   "so that mark is not drawn")
    return [
        Figure("training_episodes.png", "Training episodes",
               f"Each training episode's return (faint) and the {TRAIN_WINDOW}-episode moving "
               f"mean (solid, full windows only), one colour per seed; dotted: "
               f"{w.threshold:g}. Shaded: the study's episodes {low}-{high} (300 first "
               f"reached){streak_mark}.",
               lambda p: plot.plot_walker_training(w.study.episodes, p, w.threshold)),
        Figure("evaluations.png", "Evaluations",
               "Evaluation return (mean over the evaluation episodes) against env steps, one "
               f"colour per seed; dotted: {w.threshold:g}." + fork,
               lambda p: plot.plot_walker_evaluations(w.study.tidy, p, w.threshold,
                                                      w.fork_curves)),
    ]


def same_config_section(w: Walker) -> str:
    """The section on the same config in another study (empty without one)."""
    same, variant, env, threshold = w.same_config, w.variant, w.env, w.threshold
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
