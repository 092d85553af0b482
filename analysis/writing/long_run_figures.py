"""The long-run reports' figures: each run's training episodes and evaluations (a few runs
per arm are too few for a band: one colour per arm, lighter for later seeds) with the marks
of what they compare with, every reference black or gray; where the Hardcore walkers end."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..numbers.hardcore_falls import ACTORS, KINDS, Falls
from ..numbers.hardcore_references import REFERENCES, STUDY_EPISODES, Reference
from ..numbers.scores import TRAIN_WINDOW
from ..numbers.walker_claims import STUDY_FIRST_EPISODES, STUDY_SCORE, STUDY_STREAK, STUDY_STREAK_FROM
from .figures import (
    PANEL,
    REFERENCE_LABEL,
    faint_and_mean,
    figure_style,
    legend_below,
    save_figure,
    threshold_line,
    variant_colors,
    x_axis,
)

REFERENCE_COLOR = "0.15"
AXIS_LABELS = {"episode": "training episode", "step": "environment steps"}
# marks(ax, axis, x limit) draws what the runs compare with; returns the y values it drew
Marks = Callable[[object, str, float], list[float]]


def run_colors(runs: pd.DataFrame, variants: list[str]) -> dict:
    """(variant, seed) -> colour: the arm's colour, mixed with white for later seeds."""
    base = variant_colors(variants)
    colors = {}
    for variant in variants:
        seeds = sorted(runs.loc[runs["variant"] == variant, "seed"].unique())
        for i, seed in enumerate(seeds):
            mix = 0.45 * i / max(len(seeds) - 1, 1)
            colors[(variant, seed)] = tuple(c + (1 - c) * mix for c in base[variant])
    return colors


def plot_runs(table: pd.DataFrame, path: Path, *, value: str, axes: tuple[str, ...],
              threshold: float, marks: Marks, x_limit: Callable[[float, str], float],
              window: int | None = None, ylabel: str, legend_title: str | None = None,
              episode_label: str = AXIS_LABELS["episode"]) -> Path:
    """Each run's ``value`` against each of ``axes`` (one panel each): with ``window``, the
    raw values faint and their moving mean (full windows only) solid. The threshold is
    always drawn: reaching it is what these reports are about."""
    variants = list(pd.unique(table["variant"]))
    colors = run_colors(table, variants)
    with figure_style():
        fig, panels = plt.subplots(1, len(axes), squeeze=False, sharey=True,
                                   figsize=(8.0, 4.4) if len(axes) == 1
                                   else (2 * PANEL[0] + 1, PANEL[1] + 0.6))
        for ax, axis in zip(panels[0], axes, strict=True):
            for (variant, seed), run in table.groupby(["variant", "seed"], sort=False):
                run = run.sort_values(axis)
                label = f"{variant} seed {seed}" if len(variants) > 1 else f"seed {seed}"
                color = colors[(variant, seed)]
                if window:
                    faint_and_mean(ax, run[axis], run[value], color, window, label, alpha=0.22,
                                   lw=1.5)
                else:
                    ax.plot(run[axis], run[value], color=color, lw=1.5, label=label)
            limit = x_limit(table[axis].max(), axis)
            drawn = marks(ax, axis, limit)
            values = [table[value].min(), table[value].max(), threshold, *drawn]
            threshold_line(ax, threshold, min(values), max(values))
            ax.set_xlim(0, limit)
            ax.set_xlabel(episode_label if axis == "episode" else AXIS_LABELS[axis])
            x_axis(ax, axis)
        panels[0][0].set_ylabel(ylabel)
        legend_below(fig, panels, max_columns=4, title=legend_title)
        return save_figure(fig, path)


# ---- the walker report: the study's milestones and the FORK authors' TD3-FORK ------------


def plot_walker_training(episodes: pd.DataFrame, path: Path, threshold: float) -> Path:
    """Training returns and their 100-episode mean per seed, with the study's milestones:
    the episodes where it first scored 300 and where its 100-episode streak began."""
    def marks(ax, _axis, limit):
        low, high = STUDY_FIRST_EPISODES
        ax.axvspan(low, high, color="0.6", alpha=0.18, lw=0,
                   label=f"study: {STUDY_SCORE:g} reached")
        if STUDY_STREAK_FROM <= limit / 1.02:  # a mark past our data would compare with nothing
            ax.axvline(STUDY_STREAK_FROM, color="0.3", lw=1.0, ls="--",
                       label=f"study: {STUDY_STREAK} × {STUDY_SCORE:g}+ from here")
        return []

    return plot_runs(episodes, path, value="return", axes=("episode",), threshold=threshold,
                     marks=marks, x_limit=lambda top, _axis: 1.02 * top, window=TRAIN_WINDOW,
                     ylabel="episode return")


def plot_walker_evaluations(tidy: pd.DataFrame, path: Path, threshold: float,
                            fork_curves: pd.DataFrame | None) -> Path:
    """Evaluation return per seed against env steps; the FORK authors' TD3-FORK dashed
    (median and min-max band over their seeds) up to our last step, not past it."""
    def marks(ax, _axis, limit):
        if fork_curves is None:
            return []
        shown = fork_curves[fork_curves["step"] <= limit]
        matrix = shown.pivot(index="step", columns="seed", values="eval_return_mean")
        lowest, highest = matrix.min(axis=1), matrix.max(axis=1)
        ax.fill_between(matrix.index, lowest, highest, color="0.5", alpha=0.15, lw=0)
        ax.plot(matrix.index, matrix.median(axis=1), color="0.3", lw=1.2, ls="--",
                label=f"{REFERENCE_LABEL}: TD3-FORK (median, min-max of {matrix.shape[1]} seeds)")
        return [lowest.min(), highest.max()]

    return plot_runs(tidy, path, value="eval_return_mean", axes=("step",), threshold=threshold,
                     marks=marks, x_limit=lambda top, _axis: top, ylabel="evaluation return")


# ---- the Hardcore report: the study's 1800 episodes and the published numbers -------------


def x_limit(data_max: float, axis: str) -> float:
    """Each axis reaches at least the study's 1800 episodes (on the step axis: the steps the
    FORK notebook's run took for them), so a run in progress is seen against the target."""
    notebook_1800 = next(r.steps for r in REFERENCES if r.episode == STUDY_EPISODES + 1)
    return 1.02 * max(data_max, STUDY_EPISODES if axis == "episode" else notebook_1800)


def shown_references(measure: str, axis: str, limit: float) -> list[Reference]:
    """The references of ``measure`` with a position on ``axis`` inside the plotted range."""
    at = (lambda r: r.episode) if axis == "episode" else (lambda r: r.steps)
    return [r for r in REFERENCES if r.measure == measure and at(r) is not None
            and at(r) <= limit]


def _hardcore_marks(measure: str) -> Marks:
    def marks(ax, axis, limit):
        if axis == "episode":
            ax.axvline(STUDY_EPISODES, color=REFERENCE_COLOR, lw=1.0, ls="--", zorder=1,
                       label=f"the study's {STUDY_EPISODES:,} episodes")
        refs = shown_references(measure, axis, limit)
        for r in refs:
            x = r.episode if axis == "episode" else r.steps
            if r.spread is not None:
                ax.errorbar([x], [r.value], yerr=[r.spread], fmt="D", color=REFERENCE_COLOR,
                            ms=5, capsize=3, lw=1, zorder=4,
                            label=f"{r.algorithm} ({r.source}), ± std")
            else:
                ax.plot([x], [r.value], marker="X", ls="none", ms=8, color=REFERENCE_COLOR,
                        zorder=4, label=f"{r.algorithm} ({r.source})")
            ax.annotate(f"{r.value:.0f}", (x, r.value), xytext=(5, 4),
                        textcoords="offset points", fontsize=8, color=REFERENCE_COLOR)
        return [r.value for r in refs]

    return marks


def plot_training(episodes: pd.DataFrame, path: Path, threshold: float) -> Path:
    """Training returns and their 100-episode mean per run, against training episodes and
    against the env step at each episode's end."""
    return plot_runs(episodes, path, value="return", axes=("episode", "step"),
                     threshold=threshold, marks=_hardcore_marks("training"), x_limit=x_limit,
                     window=TRAIN_WINDOW, ylabel="training episode return",
                     legend_title=f"faint: each episode; solid: {TRAIN_WINDOW}-episode mean")


def plot_evaluations(tidy: pd.DataFrame, path: Path, threshold: float) -> Path:
    """Evaluation return per run against the training episodes run by then and against env
    steps, with the published evaluations in range."""
    return plot_runs(tidy, path, value="eval_return_mean", axes=("episode", "step"),
                     threshold=threshold, marks=_hardcore_marks("evaluation"), x_limit=x_limit,
                     ylabel="evaluation return", episode_label="training episodes run")


def _per_actor(table: pd.DataFrame, path: Path, variants: list[str], ylabel: str,
               draw: Callable[[object, pd.DataFrame, dict], None]) -> Path:
    """One panel per actor of ``table`` (``draw(ax, its rows, the arms' colours)``)."""
    colors = variant_colors(variants)
    actors = [a for a in ACTORS if (table["actor"] == a).any()]
    with figure_style():
        fig, axes = plt.subplots(1, len(actors), figsize=(PANEL[0] * len(actors), PANEL[1]),
                                 squeeze=False, sharey=True)
        for ax, actor in zip(axes[0], actors, strict=True):
            draw(ax, table[table["actor"] == actor], colors)
            ax.set_title(f"{actor} actors")
        axes[0][0].set_ylabel(ylabel)
        legend_below(fig, axes)
        return save_figure(fig, path)


def plot_distance(falls: Falls, path: Path, variants: list[str]) -> Path:
    """The fraction of the course reached, as the share of episodes that got at least so
    far, per arm (its runs pooled), one panel per actor."""
    def draw(ax, mine, colors):
        for variant, group in mine.groupby("variant", sort=False):
            x = np.sort(group["course_fraction"].clip(lower=0).to_numpy())
            # A survival curve: the share reaching at least x drops past each episode's end.
            share = 1 - np.arange(1, len(x) + 1) / len(x)
            runs = group["seed"].nunique()
            ax.step(np.r_[0, x], np.r_[1, share], where="post", color=colors[variant], lw=1.6,
                    label=f"{variant} ({runs} run{'s' if runs != 1 else ''}, {len(x)} episodes)")
        ax.set(xlim=(0, 1.05), ylim=(0, 1.02), xlabel="fraction of the course reached")

    return _per_actor(falls.episodes, path, variants, "share of episodes reaching it", draw)


def plot_obstacles(falls: Falls, path: Path, variants: list[str]) -> Path:
    """Falls per obstacle reached, by kind, per arm with its 95% Clopper-Pearson interval,
    one panel per actor."""
    width = 0.8 / max(len(variants), 1)

    def draw(ax, mine, colors):
        for i, variant in enumerate(variants):
            rows = mine[mine["variant"] == variant].set_index("kind").reindex(list(KINDS))
            x = np.arange(len(KINDS)) + (i - (len(variants) - 1) / 2) * width
            rate = rows["falls_per_reached"].to_numpy(float)
            err = np.vstack([rate - rows["ci_low"], rows["ci_high"] - rate])
            ax.bar(x, rate, width * 0.9, color=colors[variant], label=variant)
            ax.errorbar(x, rate, yerr=err, fmt="none", ecolor="0.2", capsize=3, lw=1)
        ax.set_xticks(np.arange(len(KINDS)), KINDS)
        ax.set(ylim=(0, 1.02))

    table = falls.obstacles[(falls.obstacles["size"] == "") & falls.obstacles["kind"].isin(KINDS)]
    return _per_actor(table, path, variants, "falls per obstacle reached", draw)
