"""The Hardcore report's figures: training episodes and evaluations against episodes and
against steps with the references' marks, and where the walkers end on the fall courses.
Runs are drawn one by one (two per arm are too few for a band): one colour per arm, darker
for seed 0, lighter for later seeds; every reference is black or gray."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..numbers.hardcore_falls import ACTORS, KINDS, Falls
from ..numbers.hardcore_references import REFERENCES, STUDY_EPISODES, Reference
from ..numbers.scores import TRAIN_WINDOW
from .figures import (
    PANEL,
    episode_axis,
    figure_style,
    legend_below,
    save_figure,
    steps_axis,
    threshold_line,
    variant_colors,
)

REFERENCE_COLOR = "0.15"
AXES = (("episode", "training episode"), ("step", "environment steps"))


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


def _mark_references(ax, refs: list[Reference], axis: str) -> None:
    for r in refs:
        x = r.episode if axis == "episode" else r.steps
        if r.spread is not None:
            ax.errorbar([x], [r.value], yerr=[r.spread], fmt="D", color=REFERENCE_COLOR,
                        ms=5, capsize=3, lw=1, zorder=4, label=f"{r.algorithm} ({r.source}), ± std")
        else:
            ax.plot([x], [r.value], marker="X", ls="none", ms=8, color=REFERENCE_COLOR, zorder=4,
                    label=f"{r.algorithm} ({r.source})")
        ax.annotate(f"{r.value:.0f}", (x, r.value), xytext=(5, 4), textcoords="offset points",
                    fontsize=8, color=REFERENCE_COLOR)


def _study_mark(ax, axis: str) -> None:
    if axis == "episode":
        ax.axvline(STUDY_EPISODES, color=REFERENCE_COLOR, lw=1.0, ls="--", zorder=1,
                   label=f"the study's {STUDY_EPISODES:,} episodes")


def _finish_axis(ax, axis: str, label: str, limit: float) -> None:
    ax.set_xlim(0, limit)
    ax.set_xlabel(label)
    (episode_axis if axis == "episode" else steps_axis)(ax)


def plot_training(episodes: pd.DataFrame, path: Path, variants: list[str],
                  threshold: float) -> Path:
    """Training returns (faint) and their 100-episode mean (full windows only) per run,
    against training episodes and against the env step at each episode's end."""
    colors = run_colors(episodes, variants)
    low, high = episodes["return"].min(), episodes["return"].max()
    with figure_style():
        fig, axes = plt.subplots(1, 2, figsize=(2 * PANEL[0] + 1, PANEL[1] + 0.6), sharey=True)
        for ax, (axis, label) in zip(axes, AXES, strict=True):
            for (variant, seed), run in episodes.groupby(["variant", "seed"], sort=False):
                run = run.sort_values("episode")
                mean = run["return"].rolling(TRAIN_WINDOW, min_periods=TRAIN_WINDOW).mean()
                color = colors[(variant, seed)]
                ax.plot(run[axis], run["return"], color=color, lw=0.4, alpha=0.2)
                ax.plot(run[axis], mean, color=color, lw=1.5, label=f"{variant} seed {seed}")
            limit = x_limit(episodes[axis].max(), axis)
            refs = shown_references("training", axis, limit)
            _study_mark(ax, axis)
            _mark_references(ax, refs, axis)
            values = [low, high, *(r.value for r in refs)]
            threshold_line(ax, threshold, min(values), max(values))
            _finish_axis(ax, axis, label, limit)
        axes[0].set_ylabel("training episode return")
        legend_below(fig, axes, max_columns=4,
                     title=f"faint: each episode; solid: {TRAIN_WINDOW}-episode mean")
        return save_figure(fig, path)


def plot_evaluations(tidy: pd.DataFrame, path: Path, variants: list[str],
                     threshold: float) -> Path:
    """Evaluation return (mean over its episodes) per run against the training episodes
    run by then and against env steps, with the published evaluations in range."""
    colors = run_colors(tidy, variants)
    low, high = tidy["eval_return_mean"].min(), tidy["eval_return_mean"].max()
    with figure_style():
        fig, axes = plt.subplots(1, 2, figsize=(2 * PANEL[0] + 1, PANEL[1] + 0.6), sharey=True)
        for ax, (axis, label) in zip(axes, AXES, strict=True):
            for (variant, seed), run in tidy.groupby(["variant", "seed"], sort=False):
                ax.plot(run[axis], run["eval_return_mean"], color=colors[(variant, seed)],
                        lw=1.4, label=f"{variant} seed {seed}")
            limit = x_limit(tidy[axis].max(), axis)
            refs = shown_references("evaluation", axis, limit)
            _study_mark(ax, axis)
            _mark_references(ax, refs, axis)
            values = [low, high, *(r.value for r in refs)]
            threshold_line(ax, threshold, min(values), max(values))
            _finish_axis(ax, axis, "training episodes run" if axis == "episode" else label, limit)
        axes[0].set_ylabel("evaluation return")
        legend_below(fig, axes, max_columns=4)
        return save_figure(fig, path)


def plot_distance(falls: Falls, path: Path, variants: list[str]) -> Path:
    """The fraction of the course reached, as the share of episodes that got at least so
    far, per arm (its runs pooled), one panel per actor."""
    colors = variant_colors(variants)
    actors = [a for a in ACTORS if (falls.episodes["actor"] == a).any()]
    with figure_style():
        fig, axes = plt.subplots(1, len(actors), figsize=(PANEL[0] * len(actors), PANEL[1]),
                                 squeeze=False, sharey=True)
        for ax, actor in zip(axes[0], actors, strict=True):
            mine = falls.episodes[falls.episodes["actor"] == actor]
            for variant, group in mine.groupby("variant", sort=False):
                x = np.sort(group["course_fraction"].clip(lower=0).to_numpy())
                # A survival curve: the share reaching at least x drops past each episode's end.
                share = 1 - np.arange(1, len(x) + 1) / len(x)
                runs = group["seed"].nunique()
                ax.step(np.r_[0, x], np.r_[1, share], where="post", color=colors[variant],
                        lw=1.6, label=f"{variant} ({runs} run{'s' if runs != 1 else ''}, "
                        f"{len(x)} episodes)")
            ax.set_xlim(0, 1.05)
            ax.set_ylim(0, 1.02)
            ax.set_title(f"{actor} actors")
            ax.set_xlabel("fraction of the course reached")
        axes[0][0].set_ylabel("share of episodes reaching it")
        legend_below(fig, axes)
        return save_figure(fig, path)


def plot_obstacles(falls: Falls, path: Path, variants: list[str]) -> Path:
    """Falls per obstacle reached, by kind, per arm with its 95% Clopper-Pearson interval,
    one panel per actor."""
    colors = variant_colors(variants)
    table = falls.obstacles[(falls.obstacles["size"] == "") & falls.obstacles["kind"].isin(KINDS)]
    actors = [a for a in ACTORS if (table["actor"] == a).any()]
    width = 0.8 / max(len(variants), 1)
    with figure_style():
        fig, axes = plt.subplots(1, len(actors), figsize=(PANEL[0] * len(actors), PANEL[1]),
                                 squeeze=False, sharey=True)
        for ax, actor in zip(axes[0], actors, strict=True):
            for i, variant in enumerate(variants):
                rows = table[(table["actor"] == actor) & (table["variant"] == variant)]
                rows = rows.set_index("kind").reindex(list(KINDS))
                x = np.arange(len(KINDS)) + (i - (len(variants) - 1) / 2) * width
                rate = rows["falls_per_reached"].to_numpy(float)
                err = np.vstack([rate - rows["ci_low"], rows["ci_high"] - rate])
                ax.bar(x, rate, width * 0.9, color=colors[variant], label=variant)
                ax.errorbar(x, rate, yerr=err, fmt="none", ecolor="0.2", capsize=3, lw=1)
            ax.set_xticks(np.arange(len(KINDS)), KINDS)
            ax.set_ylim(0, 1.02)
            ax.set_title(f"{actor} actors")
        axes[0][0].set_ylabel("falls per obstacle reached")
        legend_below(fig, axes)
        return save_figure(fig, path)
