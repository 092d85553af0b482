"""The Hardcore report's sections, written from :class:`analysis.numbers.hardcore_analysis.Hardcore`:
progress, milestones per run, the references, where each arm fails, the walkers, what two
runs per arm can tell, and the figures' captions."""

from __future__ import annotations

import math

import pandas as pd

from ..numbers.hardcore_analysis import K_FINAL, Hardcore
from ..numbers.hardcore_references import (
    REFERENCES,
    SOURCES,
    STUDY_EPISODES,
    STUDY_NAME,
    STUDY_RUNS_PER_ARM,
)
from ..numbers.scores import TRAIN_WINDOW
from . import markdown as md
from .long_run_figures import shown_references, x_limit


def _of(value, limit) -> str:
    if md.missing(value):
        return "-"
    return md.steps(value) + ("" if md.missing(limit) else f" of {md.steps(limit)}")


def run_label(variant: str, seed) -> str:
    return f"{variant} s{seed}"


def progress_section(h: Hardcore) -> str:
    """Where every planned run stands: steps and episodes against the budget's limits."""
    rows = [[run_label(r.variant, r.seed), r.status, _of(r.steps, r.step_limit),
             _of(r.episodes, r.episode_limit),
             "-" if md.missing(r.last_eval) else f"{md.num(r.last_eval)} at step "
             f"{md.steps(r.last_eval_step)}"] for r in h.progress.itertuples()]
    if h.in_progress:
        exported = h.exported_at or "unknown"
        intro = (f"**In progress.** These are the runs as they stood when their tables were "
                 f"exported ({exported}); the runs continue, and this report is made again, by "
                 "the same command, from the finished tables. A run stops at the budget's "
                 "first limit: episodes or steps. `pending`: not started yet.")
    else:
        intro = "Every planned run has finished."
    return "## Progress\n\n" + intro + "\n\n" + md.table(
        ["run", "status", "env steps", "training episodes", "last evaluation"], rows)


def _first_episode(r: pd.Series, thr: str) -> str:
    if not md.missing(r["first_episode_at_threshold"]):
        return f"episode {r['first_episode_at_threshold']:,}{md.at_step(r['first_episode_step'])}"
    best = f"best episode {md.num(r['best_episode_return'])}"
    return f"{'not yet' if r['stop_reason'] == 'running' else 'never'} ({best})"


def _milestone_cells(r: pd.Series, h: Hardcore) -> list[str]:
    thr = f"{h.threshold:g}"
    short = f"n/a: fewer than {TRAIN_WINDOW} episodes"
    best_mean = (short if md.missing(r["best_train_mean"]) else
                 f"{md.num(r['best_train_mean'])} at episode {r['best_train_mean_episode']:,}"
                 f"{md.at_step(r['best_train_mean_step'])}")
    at_study = ("not reached" if md.missing(r["train_mean_at_study_episodes"]) else
                f"{md.num(r['train_mean_at_study_episodes'])}{md.at_step(r['step_at_study_episodes'])}")
    frac = r["frac_last_100_at_threshold"]
    return [
        r["stop_detail"],
        md.steps(r["steps"]),
        md.steps(r["episodes"]),
        _first_episode(r, thr),
        best_mean,
        at_study,
        short if md.missing(frac) else f"{frac:.2f} ({round(frac * TRAIN_WINDOW)} of {TRAIN_WINDOW})",
        f"{md.num(r['last_eval'])} ± {md.num(r['last_eval_std'])} at step {r['last_eval_step']:,}",
        f"{md.num(r['best_eval'])} at step {r['best_eval_step']:,}",
        md.num(r["final_return"]),
        "n/a" if md.missing(r["steps_per_sec"]) else
        f"{md.num(r['steps_per_sec'])} ({r['wall_time_s']:,.0f} s)",
    ]


def milestones_section(h: Hardcore) -> str:
    thr = f"{h.threshold:g}"
    labels = [
        "Status", "Env steps reached", "Training episodes reached",
        f"First training episode >= {thr}", f"Best {TRAIN_WINDOW}-episode training mean",
        f"{TRAIN_WINDOW}-episode training mean at episode {STUDY_EPISODES:,}",
        f"Fraction of the last {TRAIN_WINDOW} training episodes >= {thr}",
        "Last evaluation (mean ± std over its episodes)", "Best evaluation",
        f"Final return (mean of the last {K_FINAL} evaluations)",
        "Env steps/s (wall time of the run)",
    ]
    columns = [_milestone_cells(r, h) for _, r in h.milestones.iterrows()]
    header = ["milestone"] + [run_label(v, s) for v, s in
                              zip(h.milestones["variant"], h.milestones["seed"], strict=True)]
    return (
        "## Milestones per run\n\nTraining episodes: raw env returns, numbered from 1; an "
        f"episode's step is the env step at its end. {TRAIN_WINDOW}-episode means count full "
        "windows only. An evaluation is the mean return of its deterministic episodes (the "
        "± is their std); evaluations run every "
        + _cadence(h) + ". Also in `milestones.csv`.\n\n" + md.transposed(labels, columns, header))


def _cadence(h: Hardcore) -> str:
    evaluation = (h.study.meta or {}).get("eval") or {}
    if not evaluation.get("every"):
        return "(cadence unknown)"
    return (f"{int(evaluation['every']):,} steps"
            + (f", {int(evaluation['episodes'])} episodes each" if evaluation.get("episodes") else ""))


def references_section(h: Hardcore) -> str:
    rows = [[r.source, r.algorithm, "training, 100-episode mean" if r.measure == "training"
             else "evaluation", md.num(r.value) + ("" if r.spread is None else f" ± {md.num(r.spread)}"),
             "-" if r.episode is None else f"{r.episode:,}", f"{r.steps:,}", r.note]
            for r in REFERENCES]
    sources = "\n".join(f"- `{k}`: {v}." for k, v in SOURCES.items())
    lines = []
    for _, r in h.milestones.iterrows():
        name = f"**{run_label(r['variant'], r['seed'])}**"
        if md.missing(r["train_mean_at_study_episodes"]):
            lines.append(f"- {name} has not reached episode {STUDY_EPISODES:,} "
                         f"({r['episodes']:,} episodes, {r['steps']:,} steps).")
        else:
            lines.append(f"- {name}: {TRAIN_WINDOW}-episode training mean "
                         f"{md.num(r['train_mean_at_study_episodes'])} at episode "
                         f"{STUDY_EPISODES:,}, after {r['step_at_study_episodes']:,} steps "
                         "(the notebook's run: 226.1 after 749,683 steps).")
    return ("## Against the references\n\nOne run each, not a distribution: what a run of "
            "this length reached elsewhere. The notebook's run is the FORK authors' own "
            "TD3-FORK variant (their reward shaping, replay rule and update schedule), not "
            "this harness's `td3-fork`.\n\n"
            + md.table(["source", "algorithm", "measure", "value", "episode", "steps", "note"], rows)
            + "\n\n" + sources + "\n\n" + "\n".join(lines))


def _values(text, digits: int) -> str:
    """The runs' values of evidence.csv (space-separated) as the README prints them."""
    if md.missing(text) or not str(text).strip():
        return "no run yet"
    return ", ".join(f"{float(v):.{digits}f}" for v in str(text).split())


def _evidence_line(r: pd.Series) -> str:
    digits = 2 if str(r["metric"]).startswith("finish_rate") else 1
    values = (f"{r['variant']} {_values(r['values_variant'], digits)} against {r['baseline']} "
              f"{_values(r['values_baseline'], digits)}")
    if r["n_variant"] < 2 or r["n_baseline"] < 2:
        return (f"- {r['label']}: {values}; with fewer than 2 runs in an arm there is no "
                "spread to plan from.")
    g = r["hedges_g"]
    if md.missing(g) or math.isinf(g):  # every run of both arms scored the same
        same = "the same value" if md.missing(g) else "the same value within each arm"
        return (f"- {r['label']}: {values}; every run scored {same}, so there is no spread "
                "to plan from.")
    needed = md.seeds_needed(r["seeds_needed"])
    diff = md.num(r["mean_diff"], digits, sign=True)
    return (f"- {r['label']}: {values}; difference of means {diff}, "
            f"Hedges' g {md.num(g, 2, sign=True)}: a two-sided t-test at {r['alpha']:g} would "
            f"need {needed} seeds per arm for 80% power against an effect that size.")


def evidence_section(h: Hardcore) -> str:
    """The plain statement the report owes: two runs per arm are an anecdote."""
    runs = h.milestones.groupby("variant", sort=False)["seed"].nunique()
    per_arm = " and ".join(f"{n} run{'' if n == 1 else 's'} of {v}" for v, n in runs.items())
    text = (
        f"**Two runs per arm is an anecdote**, at the study's own level of evidence: "
        f'"{STUDY_NAME}" ran {STUDY_RUNS_PER_ARM} run per variant on Hardcore for its '
        f"{STUDY_EPISODES:,} episodes (its Figures 2 and 3); this report has {per_arm}"
        f"{' so far' if h.in_progress else ''}. Whatever the figures and tables show, they "
        "cannot tell a difference between the arms from the difference between two "
        "training seeds: no test is made here. What a test would need, planned from the "
        "spread these runs show:"
    )
    lines = [_evidence_line(r) for _, r in h.evidence.iterrows()]
    caveat = (
        "The g of two runs per arm is itself very uncertain (its standard error is about 1 "
        "even when the true effect is 0), so these seed counts are a rough order of "
        "magnitude, not a plan. `evidence.csv` has the numbers."
    )
    if h.in_progress:
        caveat += " While the runs are in progress the scores are those of the runs so far."
    return "## What two runs per arm can tell\n\n" + text + "\n\n" + "\n".join(lines) + "\n\n" + caveat


def _not_shown(measure: str, data_max: dict) -> str:
    """The references of ``measure`` beyond both plotted ranges, named in words."""
    shown = {(r.source, r.algorithm, r.steps) for axis in ("episode", "step")
             for r in shown_references(measure, axis, x_limit(data_max[axis], axis))}
    rest = [f"{r.label} at {r.steps:,} steps" for r in REFERENCES
            if r.measure == measure and (r.source, r.algorithm, r.steps) not in shown]
    return (" Beyond the plotted range: " + "; ".join(rest) + ".") if rest else ""


def figures_section(h: Hardcore) -> str:
    episodes, tidy = h.study.episodes, h.study.tidy
    train_max = {"episode": episodes["episode"].max(), "step": episodes["step"].max()}
    eval_max = {"episode": tidy["episode"].max(), "step": tidy["step"].max()}
    marks = (f"Dashed: the study's {STUDY_EPISODES:,} episodes; black crosses: the FORK "
             "notebook's run (its 100-episode training mean or its evaluation), black "
             "diamonds with bars: RL Zoo's mean ± std; dotted: "
             f"{h.threshold:g}. Each axis reaches at least the study's {STUDY_EPISODES:,} "
             "episodes (the steps axis: the notebook's 749,683 steps for them).")
    parts = [
        "## Figures", "### Training episodes",
        f"Each training episode's return (faint) and its {TRAIN_WINDOW}-episode mean (solid), "
        "per run, against episodes (left) and the env step at the episode's end (right); one "
        "colour per arm, lighter for seed 1. " + marks + _not_shown("training", train_max),
        "![Training episodes](figures/training.png)", "### Evaluations",
        "Evaluation return per run against the training episodes run by then (left) and env "
        "steps (right). " + marks + _not_shown("evaluation", eval_max),
        "![Evaluations](figures/evaluations.png)",
    ]
    if h.falls is not None:
        parts += [
            "### Where the fall courses end",
            "Per arm (its runs pooled) and actor: the share of episodes that reached at least "
            "each fraction of the course.", "![Course reached](figures/distance.png)",
            "Falls per obstacle reached, by kind, with 95% Clopper-Pearson intervals (over "
            "the obstacles reached, for these actors).",
            "![Falls per obstacle](figures/obstacles.png)",
        ]
    return "\n\n".join(parts)
