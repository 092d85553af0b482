"""The study report's figures: which are drawn, with what caption, decided from the data."""

from __future__ import annotations

import pandas as pd

from ..numbers import intervals, tables
from ..numbers.fork_authors import FORK_AUTHORS_STUDY, load_reference_curves
from ..numbers.study_analysis import PRIMARY_METRIC, Analysis
from . import figures
from . import markdown as md
from .report_kind import Figure
from .verdicts import short_label


def figure_plan(a: Analysis) -> list[Figure]:
    """The report's figures, decided from the data alone (so README.md does not depend on
    whether they are rendered)."""
    label = short_label(PRIMARY_METRIC, a.scores)
    return [*_curve_figures(a), _episodes_figure(a), _interval_figure(a, label),
            _profile_figure(a, label), _improvement_figure(a, label)]


def _reference(a: Analysis) -> tuple[pd.DataFrame | None, str]:
    """The FORK authors' curves drawn beside this study's (if any), and the caption's words."""
    study_name = a.study.tidy["study"].iloc[0]
    if study_name == FORK_AUTHORS_STUDY:
        return None, " The FORK authors' reference curves are not drawn: this study is that data."
    if a.reference is None:
        return None, " No reference curves (none given, default folder absent)."
    frames = [load_reference_curves(a.reference, env) for env in pd.unique(a.study.tidy["env"])]
    frames = [f for f in frames if not f.empty]
    if not frames:
        return None, " No FORK-authors reference curve matches these envs."
    rows = pd.concat(frames, ignore_index=True)
    return rows, (
        " Black and gray, dashed and dash-dotted (styles no variant of this study uses): "
        f"the FORK authors' published curves ({', '.join(pd.unique(rows['env']))},"
        f" IQM over their seeds), from `{md.display_path(a.reference)}`, up to this "
        "study's last step.")


def _curve_figures(a: Analysis) -> list[Figure]:
    """The learning curves against steps and against episodes."""
    reference_rows, ref_note = _reference(a)
    thr, tidy = a.options.threshold, a.study.tidy
    curve_n = int(a.curves["n"].max()) if not a.curves.empty else 0
    center_text = (
        "Mean evaluation return across seeds (thick; the IQM of fewer than 4 runs is the mean) "
        if intervals.iqm_is_mean(curve_n)
        else "IQM evaluation return across seeds (thick; the mean where fewer than 4 runs remain) "
    )
    steps = Figure(
        "learning_curves_steps.png", "Learning curves against environment steps",
        center_text + "over each run (thin, in its variant's colour), with the 95% CI band "
        "of the centre (t interval), one panel per env."
        + _range_note(a.curves, "step", tidy, reference_rows) + _dropout_note(a.curves)
        + ref_note,
        lambda p: figures.plot_learning_curves(a.curves, p, x="step", tidy=tidy,
                                               reference=reference_rows, threshold=thr,
                                               mark_step=a.options.at_step))
    episodes = Figure("learning_curves_episodes.png", "Learning curves against training episodes",
                      "Not drawn: the tidy table has no episode counts.", None)
    if not a.curves_by_episode.empty:
        episodes = Figure(
            episodes.file, episodes.title,
            "As above against the number of training episodes finished: each run is drawn "
            "up to its last evaluation, and the centre is taken over the runs interpolated "
            "between their evaluations, up to the longest run's last episode."
            + _range_note(a.curves_by_episode, "episode", tidy, None)
            + _dropout_note(a.curves_by_episode),
            lambda p: figures.plot_learning_curves(a.curves_by_episode, p, x="episode",
                                                   tidy=tidy, threshold=thr))
    return [steps, episodes]


def _episodes_figure(a: Analysis) -> Figure:
    if a.study.episodes is None or a.study.episodes.empty:
        return Figure("training_episodes.png", "Training-episode returns",
                      "Not drawn: no training episodes (episodes.csv) for this study.", None)
    return Figure(
        "training_episodes.png", "Training-episode returns",
        "Each training episode's return (faint) and the 100-episode moving average "
        "(solid; full windows only, so it starts at episode 100 and a run of fewer "
        "episodes has none), per seed, against episode number; one panel per variant "
        "and env.",
        lambda p: figures.plot_training_episodes(a.study.episodes, p,
                                                 threshold=a.options.threshold))


def _interval_figure(a: Analysis, label: str) -> Figure:
    final_aggregates = a.aggregates[a.aggregates["metric"] == PRIMARY_METRIC]
    return Figure(
        "final_return_intervals.png", f"Interval estimates of the {label}",
        ("Median and mean over seeds with 95% CIs; no IQM panel, since with fewer than "
         "4 runs per variant the IQM is the mean."
         if all(intervals.iqm_is_mean(n) for n in final_aggregates["n"])
         else "Median, IQM and mean over seeds with 95% CIs.")
        + (" The median has no CI below 6 runs (no distribution-free 95% interval exists)."
           if (final_aggregates["n"] < 6).any() else ""),
        lambda p: figures.plot_interval_estimates(final_aggregates, p, label=label))


def _profile_figure(a: Analysis, label: str) -> Figure:
    fewest = int(a.profiles["n"].min()) if not a.profiles.empty else 0
    return Figure(
        "performance_profiles.png", f"Performance profiles of the {label}",
        "Fraction of runs scoring above each threshold τ (Agarwal et al. 2021), from "
        + _run_counts(a.profiles)
        + (f"; no bands: with so few runs a 95% band of a fraction spans most of [0, 1] and "
           f"would hide the curves (bands are drawn from {figures.PROFILE_BAND_MIN_RUNS} "
           "runs per variant on)."
           if fewest < figures.PROFILE_BAND_MIN_RUNS
           else "; light exact (Clopper-Pearson) 95% bands."),
        lambda p: figures.plot_performance_profiles(a.profiles, p, label=label,
                                                    threshold=a.options.threshold))


def _improvement_figure(a: Analysis, label: str) -> Figure:
    primary = a.comparisons[a.comparisons["metric"] == PRIMARY_METRIC]
    if primary.empty:
        return Figure("probability_of_improvement.png", "Probability of improvement",
                      "Not drawn: nothing to compare with the baseline.", None)
    return Figure(
        "probability_of_improvement.png", "Probability of improvement",
        f"P(a run of the variant scores a higher {label} than a run of "
        f"`{a.baseline}`); 0.5 means no improvement. "
        + ("95% percentile bootstrap CIs." if primary["poi_ci_low"].notna().all()
           else f"No CI below {tables.POI_MIN_RUNS} seeds per group, where the "
           "bootstrap's undercovers (analysis/README.md)."),
        lambda p: figures.plot_probability_of_improvement(primary, p, label=label))


def _range_note(curves: pd.DataFrame, x: str, tidy: pd.DataFrame,
                reference: pd.DataFrame | None) -> str:
    """The caption's words on the y-axis: it follows the data, and where the band is cut."""
    runs, cut = figures.run_points(tidy, x), []
    for env in pd.unique(curves["env"]):
        last = curves.loc[curves["env"] == env, x].max()
        refs = figures.reference_centres(reference, env, last) if x == "step" else []
        beyond = figures.band_beyond(curves, env, *figures.curve_range(curves, runs, env, refs))
        if beyond is not None:
            cut.append(f"{md.num(beyond[0], 0)} to {md.num(beyond[1], 0)}"
                       + (f" on {env}" if curves["env"].nunique() > 1 else ""))
    text = " The y-axis follows the runs, not the band"
    if not cut:
        return text + "."
    return (text + ": the band is cut at the panel's edge where it leaves it (it spans "
            + "; ".join(cut) + ").")


def _dropout_note(curves: pd.DataFrame) -> str:
    if not figures.runs_drop_out(curves):
        return ""
    return (" Where runs end before others, fewer are behind the centre: its line fades, and "
            "the strip under each panel counts the runs behind each point.")


def _run_counts(profiles: pd.DataFrame) -> str:
    """``3 runs per variant`` or ``2 to 5 runs per variant``: the true counts."""
    if profiles.empty:
        return "no runs"
    low, high = int(profiles["n"].min()), int(profiles["n"].max())
    return f"{low} run{'s' if high != 1 else ''} per variant" if low == high else (
        f"{low} to {high} runs per variant")
