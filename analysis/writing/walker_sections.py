"""The walker report's own sections: each seed against the study and the FORK authors, the
same config in another study, the walker's GIF and the figures."""

from __future__ import annotations

import math
from pathlib import Path

from ..numbers import verdict_records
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
from . import long_run_figures as plot
from . import markdown as md
from .report_kind import Figure
from .verdicts import records, sentence


def comparison_section(w: Walker) -> str:
    low, high = STUDY_FIRST_EPISODES
    intro = (f'The study ("{STUDY_NAME}") reports for {STUDY_ENV} a score of {STUDY_SCORE:g} '
             f"first reached between training episodes {low} and {high}, and {STUDY_SCORE:g}+ "
             f"for {STUDY_STREAK} consecutive episodes from episode {STUDY_STREAK_FROM}.")
    if w.threshold != STUDY_SCORE:
        intro += (f" This report's threshold is {w.threshold:g}, so the comparison is only "
                  "indicative.")
    if w.env != STUDY_ENV:
        intro += f" These runs are on {w.env}, not {STUDY_ENV}: not directly comparable."
    if w.fork_scores is not None:
        fork = w.fork_scores
        per_seed = ", ".join(
            f"{int(t):,} (seed {s})" if ok else f"not reached by {last:,} (seed {s})"
            for s, ok, t, last in fork.itertuples(index=False))
        median = censored_median(fork["steps_to_threshold"])
        intro += (f" The FORK authors' TD3-FORK ({len(fork)} seeds, "
                  f"`{md.display_path(w.reference)}`) first evaluated at {w.threshold:g} or more "
                  f"at step {per_seed}; median "
                  + ("not reached" if math.isinf(median) else f"{median:,.0f}") + ".")
    elif w.reference is not None:
        intro += (f" The reference `{md.display_path(w.reference)}` has no TD3-FORK runs on "
                  f"{w.env}.")
    else:
        intro += " No FORK-authors reference (none given, or the default file is absent)."
    lines = [f"- {sentence(r)}" for r in records(verdict_records.walker(w))]
    return "## Against the study and the FORK authors\n\n" + intro + "\n\n" + "\n".join(lines)


def gif_section(folder: Path) -> str:
    """The walker's GIF, as ``gif.json`` in the report folder describes it (written by
    whoever rendered the walker); empty without one."""
    gif = read_meta(folder, "gif.json")
    if gif is None:
        return ""
    name = str(gif.get("gif") or "walker.gif")
    shown = (f"![walker]({name})" if (folder / name).is_file()
             else f"(`{name}` is not in this folder)")
    ret, length = gif.get("return"), gif.get("length")
    facts = [
        f"seed {gif['seed']}" if gif.get("seed") is not None else "seed unknown",
        f"actor `{gif['actor']}`" if gif.get("actor") else "actor unknown",
        f"return {float(ret):.1f}" if isinstance(ret, (int, float)) else "return unknown",
        f"{int(length):,} steps" if isinstance(length, (int, float)) else "length unknown",
    ]
    command = f"`{gif['command']}`" if gif.get("command") else "unknown"
    actors = ", ".join(f"`{p.name}`" for p in sorted(folder.glob("actor_seed*.pt"))) or "none"
    return (f"## The walker\n\n{shown}\n\nOne episode: {', '.join(facts)}. Made with "
            f"{command}.\n\nActors in this folder: {actors}.")


def figures(w: Walker) -> list[Figure]:
    """The training episodes against the study's milestones, the evaluations against the
    FORK authors' TD3-FORK."""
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
    same, thr = w.same_config, f"{w.threshold:g}"
    if same is None:
        return ""
    s = same.scores
    seeds = ", ".join(str(int(x)) for x in s["seed"])
    steps = ", ".join(sorted({f"{int(x):,}" for x in s["last_step"]}))
    text = [f"`{same.source}` (study `{same.study}`) ran {w.variant} on {w.env} with the same "
            f"configuration for {steps} steps, seeds {seeds}."]
    for seed, (agrees, step) in same.agreement.items():
        text.append(f"Seed {seed} is in both: its evaluations agree exactly up to step {step:,}."
                    if agrees else f"Seed {seed} is in both, but its evaluations differ from "
                    f"step {step:,}: not the same configuration or code.")
    falls = []
    for _, r in s.iterrows():
        if not collapsed(r, w.threshold):
            continue
        seed = int(r["seed"])
        here = (" (also a seed of this report)" if seed in same.agreement
                else " (not run in this report)")
        (low_step, low), (last_step, last) = same.lowest_after[seed], same.last_evals[seed]
        falls.append(f"seed {seed}{here} reached {thr} at step {int(r['steps_to_threshold']):,} "
                     f"(best evaluation {md.num(r['best_return'])}) and then collapsed to "
                     f"{md.num(low)} at step {low_step:,} (a drop of "
                     f"{md.num(r['max_drop_after'])} from its best); its last evaluation was "
                     f"{md.num(last)} at step {last_step:,}")
    text.append("There, " + "; ".join(falls) + ". This report's runs stopped at their target, "
                "so they cannot show whether they would have collapsed too." if falls else
                f"None of its seeds collapsed (lost more than {thr} from its best) after "
                f"reaching {thr}.")
    return ("## The same config in another study\n\n" + " ".join(text) + " (Collapsed: after "
            f"first reaching {thr}, lost more than {thr} from its best evaluation.)")
