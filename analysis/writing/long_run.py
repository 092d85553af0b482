"""The long-run reports, one kind of :mod:`analysis.writing.report_kind` for a few long runs,
their milestones and what they compare with: ``python -m analysis walker`` (when each seed
learned to walk, against the study and the FORK authors) and ``python -m analysis hardcore``
(does BC help TD3-FORK on Hardcore? with the fall evaluation found in the report folder).
The only typed-in numbers are the studies' claims and the published references."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from ..numbers import verdict_records
from ..numbers.hardcore_analysis import K_FINAL, Hardcore, analyse_hardcore
from ..numbers.hardcore_references import ENV, STUDY_CLAIM, STUDY_EPISODES
from ..numbers.load import read_meta
from ..numbers.same_config import collapsed
from ..numbers.scores import TRAIN_WINDOW, censored_median
from ..numbers.study_analysis import ReportOptions, default_threshold
from ..numbers.walker_analysis import Walker, analyse_walker
from ..numbers.walker_claims import (
    STUDY_ENV,
    STUDY_FIRST_EPISODES,
    STUDY_NAME,
    STUDY_SCORE,
    STUDY_STREAK,
    STUDY_STREAK_FROM,
)
from . import hardcore_sections as hardcore
from . import headline
from . import long_run_figures as plot
from . import markdown as md
from . import report_kind as kind
from .report_kind import Figure
from .setup_section import setup_section
from .verdicts import records, sentence

W = TRAIN_WINDOW


def _first_episode(r) -> str:
    if not md.missing(r["first_episode_at_threshold"]):
        return f"episode {r['first_episode_at_threshold']:,}{md.at_step(r['first_episode_step'])}"
    return f"never (best episode {md.num(r['best_episode_return'])})"


def _reached(r) -> bool:
    return bool(pd.notna(r["train_mean_reached"]) and r["train_mean_reached"])


def _streak(r) -> str:
    if not md.missing(r[f"streak_{STUDY_STREAK}_from"]):
        return f"from episode {r[f'streak_{STUDY_STREAK}_from']}"
    return f"censored: stopped at episode {r['episodes']:,}" if r["stop_reason"] == "target" \
        else "none"


def _rows(x, thr: str) -> list[tuple[str, str, Callable]]:
    """The milestone table's rows: (label, the column it needs, its cell of a run)."""
    return [
        ("Status", "stop_detail", lambda r: r["stop_detail"]),
        ("Env steps run", "steps", lambda r: md.steps(r["steps"])),
        ("Training episodes run", "episodes", lambda r: md.steps(r["episodes"])),
        (f"First training episode >= {thr}", "first_episode_at_threshold", _first_episode),
        (f"{W}-episode training mean >= {thr}", "train_mean_reached", lambda r: (
            f"after {md.steps(r['episodes_to_train_mean'])} episodes"
            f"{md.at_step(r['steps_to_train_mean'])}" if _reached(r) else
            f"not reached (censored at {r['episodes']:,} episodes; best "
            f"{md.num(r['best_train_mean'])})")),
        (f"Best {W}-episode training mean", "best_train_mean_episode", lambda r: (
            f"n/a: fewer than {W} episodes" if md.missing(r["best_train_mean"]) else
            f"{md.num(r['best_train_mean'])} at episode {r['best_train_mean_episode']:,}"
            f"{md.at_step(r['best_train_mean_step'])}")),
        (f"{W}-episode training mean at episode {STUDY_EPISODES:,}",
         "train_mean_at_study_episodes", lambda r: "not reached" if md.missing(
             r["train_mean_at_study_episodes"]) else
         f"{md.num(r['train_mean_at_study_episodes'])}{md.at_step(r['step_at_study_episodes'])}"),
        (f"Fraction of the last {W} training episodes >= {thr}", "frac_last_100_at_threshold",
         lambda r: f"n/a: fewer than {W} episodes" if md.missing(
             f := r["frac_last_100_at_threshold"]) else f"{f:.2f} ({round(f * W)} of {W})"),
        (f"Longest streak of training episodes >= {thr}", "longest_streak", lambda r: (
            f"{r['longest_streak']} episode{'s' if r['longest_streak'] != 1 else ''}" + (
                "" if md.missing(r["longest_streak_from"])
                else f", from episode {r['longest_streak_from']}"))),
        (f"First {STUDY_STREAK} consecutive training episodes >= {thr}",
         f"streak_{STUDY_STREAK}_from", _streak),
        (f"First evaluation >= {thr}", "first_eval_at_threshold_step", lambda r: (
            f"step {md.steps(r['first_eval_at_threshold_step'])}" if not md.missing(
                r["first_eval_at_threshold_step"]) else
            f"not reached (censored at step {r['last_eval_step']:,})")),
        ("Best evaluation", "best_eval",
         lambda r: f"{md.num(r['best_eval'])} at step {r['best_eval_step']:,}"),
        ("Last evaluation" + (" (mean ± std over its episodes)" if "last_eval_std" in
                              x.milestones else ""), "last_eval", lambda r: (
            md.num(r["last_eval"]) + (f" ± {md.num(r['last_eval_std'])}" if "last_eval_std"
                                      in r else "") + f" at step {r['last_eval_step']:,}")),
        (f"Final return (mean of the last {K_FINAL} evaluations)", "final_return",
         lambda r: md.num(r["final_return"])),
        ("Env steps/s (wall time of the run)", "steps_per_sec", lambda r: (
            "n/a" if md.missing(r["steps_per_sec"])
            else f"{md.num(r['steps_per_sec'])} ({r['wall_time_s']:,.0f} s)")),
    ]


def run_label(x, variant: str, seed) -> str:
    return f"seed {seed}" if x.milestones["variant"].nunique() == 1 else f"{variant} s{seed}"


def milestones_table(x: Walker | Hardcore, only: tuple[str, ...] | None = None) -> str:
    """The milestones of every run, a column each (``milestones.csv``); ``only``: the rows
    of those columns alone."""
    m = x.milestones
    rows = [[label] + [cell(r) for _, r in m.iterrows()]
            for label, column, cell in _rows(x, f"{x.threshold:g}")
            if column in m and (column != "steps_per_sec" or m[column].notna().any())
            and (only is None or column in only)]
    header = ["milestone"] + [run_label(x, v, s) for v, s in zip(m["variant"], m["seed"],
                                                                  strict=True)]
    return md.table(header, rows)


def milestones_section(x: Walker | Hardcore) -> str:
    evaluation = (x.study.meta or {}).get("eval") or {}
    cadence = ("" if not evaluation.get("every") else
               f"; evaluations run every {int(evaluation['every']):,} steps"
               + (f", {int(evaluation['episodes'])} episodes each" if evaluation.get("episodes")
                  else ""))
    return (md.text("milestones", window=W, cadence=cadence, stop=_stop_text(x)) + "\n\n"
            + milestones_table(x))


def _stop_text(x) -> str:
    """Which runs the target rule stopped, and what that leaves unobserved."""
    stopped = x.milestones[x.milestones["stop_reason"] == "target"]
    if stopped.empty:
        return ""
    seeds = " and ".join(", ".join(f"{s}" for s in stopped["seed"]).rsplit(", ", 1))
    overrides = (x.study.meta or {}).get("overrides") or {}
    window = int(overrides.get("target_window") or W)
    target = float(overrides.get("target_return"))
    seeds = f"Seeds {seeds} were" if len(stopped) > 1 else f"Seed {seeds} was"
    return "\n\n" + md.text("target-stop", seeds=seeds, window=window, target=f"{target:g}",
                             streak=STUDY_STREAK, thr=f"{x.threshold:g}",
                             streak_from=STUDY_STREAK_FROM)


# ---- the walker report: each seed against the study and the FORK authors, the same config
# in another study, the walker's GIF and the figures ------------------------------------------


def comparison_section(w: Walker) -> str:
    low, high = STUDY_FIRST_EPISODES
    intro = md.text("walker-study", study=STUDY_NAME, env=STUDY_ENV, score=f"{STUDY_SCORE:g}",
                    low=low, high=high, streak=STUDY_STREAK, streak_from=STUDY_STREAK_FROM)
    if w.threshold != STUDY_SCORE:
        intro += " " + md.text("walker-threshold", thr=f"{w.threshold:g}")
    if w.env != STUDY_ENV:
        intro += f" These runs are on {w.env}, not {STUDY_ENV}: not directly comparable."
    if w.fork_scores is not None:
        fork = w.fork_scores
        per_seed = ", ".join(
            f"{int(t):,} (seed {s})" if ok else f"not reached by {last:,} (seed {s})"
            for s, ok, t, last in fork.itertuples(index=False))
        median = censored_median(fork["steps_to_threshold"])
        intro += " " + md.text(
            "walker-fork", n=len(fork), path=md.display_path(w.reference),
            thr=f"{w.threshold:g}", per_seed=per_seed,
            median="not reached" if math.isinf(median) else f"{median:,.0f}")
    elif w.reference is not None:
        intro += " " + md.text("walker-no-fork", path=md.display_path(w.reference), env=w.env)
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
    return md.text("walker-gif", shown=shown, facts=", ".join(facts), command=command,
                   actors=actors)


def walker_figures(w: Walker) -> list[Figure]:
    """The training episodes against the study's milestones, the evaluations against the
    FORK authors' TD3-FORK."""
    low, high = STUDY_FIRST_EPISODES
    fork = "" if w.fork_curves is None else " " + md.text(
        "walker-fork-curves", n=w.fork_curves["seed"].nunique(),
        last=f"{w.milestones['last_eval_step'].max():,}")
    last_episode = int(w.milestones["episodes"].max())
    streak = {"streak": STUDY_STREAK, "streak_from": STUDY_STREAK_FROM}
    streak_mark = ("; " + md.text("walker-streak-mark", **streak)
                   if STUDY_STREAK_FROM <= last_episode
                   else ". " + md.text("walker-streak-past", last=f"{last_episode:,}", **streak))
    return [
        Figure("training_episodes.png", "Training episodes",
               md.text("walker-training", window=TRAIN_WINDOW, thr=f"{w.threshold:g}", low=low,
                       high=high, streak_mark=streak_mark),
               lambda p: plot.plot_walker_training(w.study.episodes, p, w.threshold)),
        Figure("evaluations.png", "Evaluations",
               md.text("walker-evaluations", thr=f"{w.threshold:g}") + fork,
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
    text = [md.text("same-config", source=same.source, study=same.study, variant=w.variant,
                    env=w.env, steps=steps, seeds=seeds)]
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
        falls.append(md.text(
            "same-config-collapsed", seed=seed, here=here, thr=thr,
            step=f"{int(r['steps_to_threshold']):,}", best=md.num(r["best_return"]),
            low=md.num(low), low_step=f"{low_step:,}", drop=md.num(r["max_drop_after"]),
            last=md.num(last), last_step=f"{last_step:,}"))
    text.append("There, " + "; ".join(falls) + ". " + md.text("same-config-stopped") if falls else
                f"None of its seeds collapsed (lost more than {thr} from its best) after "
                f"reaching {thr}.")
    return ("## The same config in another study\n\n" + " ".join(text) + " (Collapsed: after "
            f"first reaching {thr}, lost more than {thr} from its best evaluation.)")


def _walker_flags(w: Walker) -> str:
    flags = ReportOptions(threshold=w.threshold, env_threshold=default_threshold([w.env]),
                          reference=w.reference_option).flags()
    if w.same_config_option is not None:
        flags = ((flags + " " if flags else "")
                 + f"--same-config {md.display_path(w.same_config_option)}")
    return flags


WALKER = kind.ReportKind(
    command="walker",
    flags=_walker_flags,
    title=lambda w: f"Learning to walk: `{w.variant}` on {w.env}",
    sections=lambda w, out: [
        setup_section(w.study, w.variant), kind.WARNINGS, milestones_section(w),
        comparison_section(w), same_config_section(w),
        gif_section(out), kind.FIGURES],
    tables=lambda w, out: {"milestones.csv": w.milestones,
                           "verdicts.csv": verdict_records.walker(w),
                           "headline.csv": headline.walker_rows(w, out, milestones_table(
                               w, ("train_mean_reached", "first_episode_at_threshold",
                                   "first_eval_at_threshold_step", "best_eval")))},
    figures=lambda w, _out: walker_figures(w),
)


def write_walker_report(results: str | Path, out: str | Path, threshold: float = 300.0,
                        reference: str | None = "auto", *, same_config: str | None = None,
                        render_figures: bool = True, write_to: str | Path | None = None) -> Path:
    """Write the walker report of ``results`` (a results folder or tidy file) to ``out``.
    ``gif.json`` and the ``actor_seed*.pt`` files are read from ``out`` (someone else puts
    them there); ``write_to`` writes elsewhere while README.md still describes ``out``."""
    w = analyse_walker(results, threshold, reference, same_config)
    return kind.write(WALKER, w, out, render_figures=render_figures, write_to=write_to)


check_walker_report = kind.checker(write_walker_report)


# ---- the Hardcore report ---------------------------------------------------------------------


def _hardcore_tables(h: Hardcore, out: Path) -> dict[str, pd.DataFrame | None]:
    return {"milestones.csv": h.milestones, "progress.csv": h.progress, "evidence.csv": h.evidence,
            "verdicts.csv": verdict_records.hardcore(h),
            "headline.csv": headline.hardcore_rows(h, out), **hardcore.fall_tables(h.falls)}


HARDCORE = kind.ReportKind(
    command="hardcore",
    flags=lambda h: "" if h.threshold == 300.0 else f"--threshold {h.threshold:g}",
    title=lambda h: "Hardcore: does BC help TD3-FORK? " + " vs ".join(
        f"`{v}`" for v in h.variants) + f" on {ENV}",
    sections=lambda h, out: [
        md.text("hardcore-question", study=STUDY_NAME, env=ENV, claim=STUDY_CLAIM,
                episodes=f"{STUDY_EPISODES:,}"),
        hardcore.progress_section(h), setup_section(h.study, h.variants[0]),
        kind.WARNINGS, milestones_section(h), hardcore.references_section(h),
        hardcore.falls_section(h.falls, f"The direct test of the study's claim that {STUDY_CLAIM}."),
        hardcore.gif_section(h.falls, h.variants, out), hardcore.evidence_section(h),
        kind.FIGURES],
    tables=_hardcore_tables,
    figures=lambda h, _out: hardcore.figures(h),
    inputs=lambda h: [] if h.falls is None else hardcore.FALL_INPUTS,
)


def write_hardcore_report(results: str | Path, out: str | Path, threshold: float = 300.0, *,
                          render_figures: bool = True, write_to: str | Path | None = None) -> Path:
    """Write the report of ``results`` (an exported study folder or its tidy file) to
    ``out``, with the fall evaluation found in ``out``."""
    h = analyse_hardcore(results, out, threshold)
    return kind.write(HARDCORE, h, out, render_figures=render_figures, write_to=write_to)


check_hardcore_report = kind.checker(write_hardcore_report)
