"""The study report's figures (PNG, headless) and the style every figure shares: each
function takes a table of :mod:`analysis.numbers.tables` (or the episode or tidy table) and
writes one PNG, returning its path."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: CI and the harness machines have no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402

from ..numbers import intervals, stats  # noqa: E402
from ..numbers.verdict_records import center  # noqa: E402

DPI = 110
PANEL = (5.2, 3.6)  # inches per panel
REFERENCE_LABEL = "FORK authors"
# Reference curves are black and dark gray, dashed and dash-dotted; study variants are solid
# and coloured (never gray), so no reference curve can be read as a variant of the study.
REFERENCE_STYLES = ("--", "-.")  # not ":" (the threshold line)
REFERENCE_GRAYS = ("0.0", "0.45")
PROFILE_BAND_MIN_RUNS = 5  # below this a 95% band of a fraction spans most of [0, 1]


@contextmanager
def figure_style():
    # A context, not sns.set_theme(): the caller's global matplotlib settings stay as they are.
    with sns.axes_style("whitegrid"), sns.plotting_context("notebook", font_scale=0.85):
        yield


def variant_colors(variants: list[str]) -> dict[str, tuple]:
    """One colour per variant: the colour-blind palette without its gray (kept for the
    reference curves), or evenly spaced hues for more variants."""
    palette = [c for c in sns.color_palette("colorblind") if max(c) - min(c) >= 0.05]
    if len(variants) > len(palette):
        palette = sns.color_palette("husl", n_colors=len(variants))
    return {v: palette[i] for i, v in enumerate(variants)}


def reference_style(index: int) -> tuple:
    """(color, line style) of the index-th reference curve, none a variant's."""
    return (REFERENCE_GRAYS[index % len(REFERENCE_GRAYS)],
            REFERENCE_STYLES[index % len(REFERENCE_STYLES)])


def steps_label(value: float, _pos=None) -> str:
    if abs(value) >= 1e6:
        return f"{value / 1e6:g}M"
    if abs(value) >= 1e3:
        return f"{value / 1e3:g}k"
    return f"{value:g}"


def x_axis(ax, x: str) -> None:
    """Label an x axis of steps as 50k, 1M; one of episodes in whole episodes only."""
    if x == "step":
        ax.xaxis.set_major_formatter(FuncFormatter(steps_label))
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def save_figure(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # No "Software" entry (it carries the matplotlib version) so bytes depend on the data.
    fig.savefig(path, dpi=DPI, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return path


def threshold_line(ax, threshold: float | None, low: float, high: float,
                   labelled: bool = True) -> None:
    """The threshold dotted (its value written at the right edge where ``labelled``)."""
    # Only where the threshold is inside the plotted range (300 means nothing on Pendulum).
    if threshold is not None and low <= threshold <= high + 0.1 * (high - low):
        ax.axhline(threshold, color="0.35", lw=0.9, ls=":", zorder=1)
        if labelled:
            ax.annotate(f"{threshold:g}", (1.0, threshold), xycoords=("axes fraction", "data"),
                        xytext=(2, 0), textcoords="offset points", va="center", fontsize=8,
                        color="0.35", annotation_clip=False)


def legend_below(fig, axes, *, max_columns: int = 4, title: str | None = None) -> None:
    """Lay the figure out, then put one legend (each label once) under it: anchored at the
    bottom edge, it grows downwards, and the saved file's tight bounding box takes it in."""
    fig.tight_layout()
    handles, labels = {}, []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    if labels:
        # At most two columns per panel: a one-panel figure stays as wide as its panel.
        fig.legend([handles[lab] for lab in labels], labels, loc="upper center",
                   ncol=min(len(labels), max_columns, 2 * np.size(axes)), frameon=False,
                   title=title, bbox_to_anchor=(0.5, 0.0))


RANGE_MARGIN = 0.05  # of the data's span, either side of a learning-curve panel


def run_points(tidy: pd.DataFrame | None, x: str) -> pd.DataFrame:
    """Each run's evaluations against ``x`` (``"step"`` or ``"episode"``, rows without an
    episode count left out): env, variant, seed, ``x``, eval_return_mean, in run order."""
    columns = ["env", "variant", "seed", x, "eval_return_mean"]
    if tidy is None or x not in tidy:
        return pd.DataFrame(columns=columns)
    return tidy.dropna(subset=[x])[columns].sort_values(columns[:4], kind="mergesort")


def reference_centres(reference: pd.DataFrame | None, env: str, last_step: float) -> list:
    """The reference curves of ``env`` up to ``last_step`` (a longer reference would squash a
    short study): (variant, steps, IQM over its seeds, number of seeds) each."""
    if reference is None:
        return []
    ref = reference[(reference["env"] == env) & (reference["step"] <= last_step)]
    matrices = [(variant, cell.pivot(index="step", columns="seed", values="eval_return_mean"))
                for variant, cell in ref.groupby("variant", sort=False)]
    return [(v, m.index, stats.iqm(m.to_numpy(float), axis=1), m.shape[1]) for v, m in matrices]


def curve_range(curves: pd.DataFrame, runs: pd.DataFrame, env: str,
                reference: list | None = None) -> tuple[float, float]:
    """The y range of a learning-curve panel: it follows the data (every run, the centre
    curves, the reference curves drawn), not the CI band, which at 3 seeds can be several
    times as wide as the runs' spread and would squash them."""
    values = [curves.loc[curves["env"] == env, "iqm"].to_numpy(float),
              runs.loc[runs["env"] == env, "eval_return_mean"].to_numpy(float)]
    values += [np.asarray(centre, dtype=float) for _, _, centre, _ in reference or []]
    both = np.concatenate(values)
    low, high = float(np.nanmin(both)), float(np.nanmax(both))
    pad = RANGE_MARGIN * (high - low) or 1.0
    return low - pad, high + pad


def band_beyond(curves: pd.DataFrame, env: str, low: float, high: float) -> tuple | None:
    """The band's extent when it leaves the plotted range ``[low, high]`` (None if not)."""
    cell = curves[curves["env"] == env]
    band = float(cell["ci_low"].min()), float(cell["ci_high"].max())
    return band if band[0] < low or band[1] > high else None


def runs_drop_out(curves: pd.DataFrame) -> bool:
    """Whether some variant has fewer runs behind some point of its curve than elsewhere."""
    return bool((curves.groupby(["env", "variant"])["n"].nunique() > 1).any())


def plot_learning_curves(curves: pd.DataFrame, path: str | Path, *, x: str = "step",
                         tidy: pd.DataFrame | None = None,
                         reference: pd.DataFrame | None = None, threshold: float | None = None,
                         mark_step: int | None = None) -> Path:
    """IQM evaluation return (the mean below 4 seeds) with its 95% CI band against ``x``
    (``"step"`` or ``"episode"``), one panel per env, over each run of ``tidy`` drawn thin in
    its variant's colour. The y-axis follows the data, not the band (cut at the panel's
    edge). Where runs drop out (they end at different episodes), the centre line fades and
    a strip under the panel counts the runs behind each point. ``reference`` (tidy rows,
    e.g. from :func:`analysis.load_reference_curves`) is drawn in black and gray, dashed and
    dash-dotted (IQM over its seeds), over this study's steps. ``mark_step`` draws a
    vertical line (the step the final return is taken at)."""
    envs = list(pd.unique(curves["env"]))
    colors = variant_colors(list(pd.unique(curves["variant"])))
    runs = run_points(tidy, x)
    strip = runs_drop_out(curves)
    with figure_style():
        fig, axes = plt.subplots(
            2 if strip else 1, len(envs), squeeze=False, sharex="col",
            figsize=(PANEL[0] * len(envs), PANEL[1] + (1.4 if strip else 0.6)),
            gridspec_kw={"height_ratios": [4, 1]} if strip else None,
        )
        for column, env in enumerate(envs):
            ax = axes[0][column]
            in_env = curves[curves["env"] == env]
            last = in_env[x].max()
            refs = reference_centres(reference, env, last) if x == "step" else []
            for (variant, _), run in runs[runs["env"] == env].groupby(["variant", "seed"],
                                                                      sort=False):
                ax.plot(run[x], run["eval_return_mean"], color=colors[variant], lw=0.7, alpha=0.45)
            for variant, cell in in_env.groupby("variant", sort=False):
                _centre_line(ax, cell, x, colors[variant], variant)
            for i, (variant, steps, centre, n_seeds) in enumerate(refs):
                color, ls = reference_style(i)
                ax.plot(steps, centre, color=color, lw=1.2, ls=ls,
                        label=f"{REFERENCE_LABEL}: {variant} (IQM of {n_seeds} seeds)")
            low, high = curve_range(curves, runs, env, refs)
            ax.set_ylim(low, high)
            ax.set_xlim(in_env[x].min(), last)
            threshold_line(ax, threshold, low, high)
            if mark_step is not None and x == "step" and in_env[x].min() <= mark_step <= last:
                _mark_step(ax, mark_step)
            ax.set_title(env)
            ax.set_ylabel("evaluation return")
            bottom = axes[-1][column]
            if strip:
                _count_strip(bottom, in_env, x, colors)
            bottom.set_xlabel("environment steps" if x == "step" else "training episodes")
            x_axis(bottom, x)
        if len(runs):
            axes[0][0].plot([], [], color="0.4", lw=0.7, alpha=0.6, label="each run (thin)")
        legend_below(fig, axes[0])
        return save_figure(fig, path)


def _centre_line(ax, cell: pd.DataFrame, x: str, color, variant: str) -> None:
    """The centre curve (solid where every run is behind it, faded where fewer are) and its
    band."""
    n_max = int(cell["n"].max())
    full = cell["iqm"].where(cell["n"] == n_max)
    ax.plot(cell[x], cell["iqm"], color=color, lw=2.0, alpha=0.4)
    ax.plot(cell[x], full, color=color, lw=2.0,
            label=f"{variant} ({center(n_max)} of {n_max} runs, 95% CI)")
    ax.fill_between(cell[x], cell["ci_low"], cell["ci_high"], color=color, alpha=0.12, lw=0)


def _count_strip(ax, in_env: pd.DataFrame, x: str, colors: dict) -> None:
    """The number of runs behind each point of each variant's curve, under the panel
    (variants nudged apart so that equal counts stay visible)."""
    variants = list(pd.unique(in_env["variant"]))
    for i, (variant, cell) in enumerate(in_env.groupby("variant", sort=False)):
        nudge = 0.12 * (i - (len(variants) - 1) / 2)
        ax.step(cell[x], cell["n"] + nudge, where="post", color=colors[variant], lw=1.4)
    n_max = int(in_env["n"].max())
    ax.set_ylim(-0.5, n_max + 0.5)
    ax.set_yticks(range(0, n_max + 1, max(1, n_max // 4)))
    ax.set_ylabel("runs", fontsize=8)


def _mark_step(ax, step: int) -> None:
    ax.axvline(step, color="0.35", lw=0.9, ls="--", zorder=1)
    ax.annotate(f"scored at {steps_label(step)}", (step, 0.02), xycoords=("data", "axes fraction"),
                xytext=(3, 0), textcoords="offset points", fontsize=8, color="0.35")


def plot_training_episodes(episodes: pd.DataFrame, path: str | Path, *, window: int = 100,
                           threshold: float | None = None) -> Path:
    """Training-episode returns (faint) and their ``window``-episode moving average (full
    windows only: none for a run shorter than ``window``) against episode number, one panel
    per env x variant and one colour per seed."""
    envs = list(pd.unique(episodes["env"]))
    variants = list(pd.unique(episodes["variant"]))
    seeds = sorted(episodes["seed"].unique())  # one colour per seed, in seed order
    palette = dict(zip(seeds, sns.color_palette("husl", n_colors=len(seeds)), strict=True))
    with figure_style():
        fig, axes = plt.subplots(len(envs), len(variants), sharey="row", squeeze=False,
                                 figsize=(4.2 * len(variants), 3.0 * len(envs) + 0.7))
        for r, env in enumerate(envs):
            in_env = episodes[episodes["env"] == env]
            low, high = in_env["return"].min(), in_env["return"].max()
            for c, variant in enumerate(variants):
                ax = axes[r][c]
                cell = in_env[in_env["variant"] == variant]
                for seed, run in cell.groupby("seed", sort=True):
                    run = run.sort_values("episode")
                    faint_and_mean(ax, run["episode"], run["return"], palette[seed], window,
                                   f"seed {seed}")
                # the value written once, beside the row's last panel
                threshold_line(ax, threshold, low, high, labelled=c == len(variants) - 1)
                ax.set_title(f"{variant} | {env}", fontsize=9)
                ax.set_xlabel("training episode" if r == len(envs) - 1 else "")
                x_axis(ax, "episode")
                ax.set_ylabel("episode return" if c == 0 else "")
        legend_below(fig, axes, max_columns=8,
                     title=f"faint: each episode; solid: {window}-episode moving average")
        return save_figure(fig, path)


def faint_and_mean(ax, x, values: pd.Series, color, window: int, label: str, *,
                   alpha: float = 0.25, lw: float = 1.4) -> None:
    """Each value faint, and their ``window``-point moving mean (full windows only) solid."""
    ax.plot(x, values, color=color, lw=0.5, alpha=alpha)
    ax.plot(x, values.rolling(window, min_periods=window).mean(), color=color, lw=lw,
            label=label)


def _estimate(ax, y: int, value: float, low: float, high: float, color, alpha: float) -> None:
    """One row of an interval plot: the 95% CI a thick bar (where it has one), the estimate
    a black tick."""
    if np.isfinite(low) and np.isfinite(high):
        ax.plot([low, high], [y, y], color=color, lw=7, alpha=alpha, solid_capstyle="butt")
    ax.plot([value], [y], "|", color="black", ms=14, mew=2)


def _variant_rows(ax, variants: list[str], labelled: bool = True) -> None:
    """A row per variant, the first at the top."""
    ax.set_yticks(range(len(variants)))
    ax.set_yticklabels(variants if labelled else [])
    ax.set_ylim(len(variants) - 0.5, -0.5)


def plot_interval_estimates(aggregates: pd.DataFrame, path: str | Path, *, label: str) -> Path:
    """Median, IQM and mean of a per-run score per variant with 95% CIs, one row of panels
    per env (Agarwal et al.'s interval estimates). ``label`` names the score. When every
    group has fewer than 4 runs the IQM is the mean, so its panel is left out."""
    envs = list(pd.unique(aggregates["env"]))
    variants = list(pd.unique(aggregates["variant"]))
    colors = variant_colors(variants)
    names = [("median", "Median"), ("iqm", "IQM"), ("mean", "Mean")]
    if all(intervals.iqm_is_mean(n) for n in aggregates["n"]):
        names = [("median", "Median"), ("mean", "Mean (= IQM below 4 runs)")]
    with figure_style():
        fig, axes = plt.subplots(len(envs), len(names), squeeze=False, figsize=(
            11 * len(names) / 3, 0.45 * len(variants) * len(envs) + 1.3 * len(envs)))
        for r, env in enumerate(envs):
            in_env = aggregates[aggregates["env"] == env].set_index("variant")
            for c, (column, title) in enumerate(names):
                ax = axes[r][c]
                for y, variant in enumerate(variants):
                    if variant in in_env.index:
                        row = in_env.loc[variant]
                        _estimate(ax, y, row[column], row[f"{column}_ci_low"],
                                  row[f"{column}_ci_high"], colors[variant], 0.45)
                _variant_rows(ax, variants, labelled=c == 0)
                ax.set_title(f"{title}  ({env})" if len(envs) > 1 else title, fontsize=10)
                if r == len(envs) - 1:
                    ax.set_xlabel(label)
        fig.suptitle("Point estimate (black) and 95% CI per variant", fontsize=10)
        fig.tight_layout()
        return save_figure(fig, path)


def plot_performance_profiles(profiles: pd.DataFrame, path: str | Path, *, label: str,
                              threshold: float | None = None) -> Path:
    """Fraction of runs with score > tau against tau, one panel per env (Agarwal et al.'s
    performance profiles), with a light 95% band for variants with at least
    ``PROFILE_BAND_MIN_RUNS`` runs (with fewer, a band would cover most of the panel and hide
    the curves)."""
    envs = list(pd.unique(profiles["env"]))
    colors = variant_colors(list(pd.unique(profiles["variant"])))
    with figure_style():
        fig, axes = plt.subplots(1, len(envs), figsize=(PANEL[0] * len(envs), PANEL[1] + 0.6),
                                 squeeze=False)
        for ax, env in zip(axes[0], envs, strict=True):
            for variant, cell in profiles[profiles["env"] == env].groupby("variant", sort=False):
                n = int(cell["n"].iloc[0])
                banded = n >= PROFILE_BAND_MIN_RUNS
                ax.step(cell["tau"], cell["fraction"], where="post", color=colors[variant], lw=1.6,
                        label=f"{variant} (n = {n}" + (", 95% band)" if banded else ")"))
                if banded:
                    ax.fill_between(cell["tau"], cell["ci_low"], cell["ci_high"], step="post",
                                    color=colors[variant], alpha=0.07, lw=0)
            tau = profiles.loc[profiles["env"] == env, "tau"]
            if threshold is not None and tau.min() <= threshold <= tau.max():
                ax.axvline(threshold, color="0.35", lw=0.9, ls=":")
            ax.set_ylim(-0.05, 1.05)  # a profile at 0 or 1 stays off the frame
            ax.set_title(env)
            ax.set_xlabel(f"τ ({label})")
            ax.set_ylabel("fraction of runs with score > τ")
        legend_below(fig, axes)
        return save_figure(fig, path)


def plot_probability_of_improvement(comparisons: pd.DataFrame, path: str | Path, *,
                                    label: str) -> Path:
    """P(variant run > baseline run) with its 95% CI for each variant and env, against 0.5
    (no improvement) (Agarwal et al.). The value is written beside each point, and the axis
    runs a little past 0 and 1 so that a point there stays in sight."""
    rows = comparisons.reset_index(drop=True)
    envs = list(pd.unique(rows["env"]))
    variants = list(pd.unique(rows["variant"]))
    baseline = rows["baseline"].iloc[0]
    colors = variant_colors([baseline] + variants)
    # Room for the longest variant name beside the first panel (about 0.075 in per letter).
    labels_width = 0.075 * max(len(v) for v in variants) + 0.3
    with figure_style():
        fig, axes = plt.subplots(1, len(envs), squeeze=False, sharey=True, figsize=(
            3.8 * len(envs) + labels_width, 0.5 * len(variants) + 1.7))
        for ax, env in zip(axes[0], envs, strict=True):
            for y, variant in enumerate(variants):
                cell = rows[(rows["env"] == env) & (rows["variant"] == variant)]
                if cell.empty:
                    continue
                row = cell.iloc[0]
                value = row["prob_improvement"]
                _estimate(ax, y, value, row["poi_ci_low"], row["poi_ci_high"], colors[variant],
                          0.5)
                ax.annotate(f"{value:.2f}", (value, y), xytext=(6 if value < 0.85 else -6, 7),
                            textcoords="offset points", ha="left" if value < 0.85 else "right",
                            fontsize=8)
            ax.axvline(0.5, color="0.35", lw=0.9, ls="--")
            ax.set_xlim(-0.08, 1.08)
            ax.set_xticks([0, 0.25, 0.5, 0.75, 1])
            _variant_rows(ax, variants)
            ax.set_title(env, fontsize=10)
            ax.set_xlabel(f"P(a run of the variant beats a {baseline} run)\non {label}",
                          fontsize=9)
        fig.tight_layout()
        return save_figure(fig, path)
