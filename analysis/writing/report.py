"""The study report: one study's runs scored, compared with the baseline and tested, with
its CSVs and its figures (which are drawn, with what caption, decided from the data), as a
kind of :mod:`analysis.writing.report_kind`. A study with nothing to test (one variant, one
seed per variant, a baseline that shares no env with the others) has an empty family of
tests: its report says why, in place of the sections of tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from ..numbers import intervals, tables
from ..numbers.fork_authors import FORK_AUTHORS_STUDY, load_reference_curves
from ..numbers.study_analysis import DISCUSSION, PRIMARY_METRIC, Analysis, ReportOptions, analyse
from . import figures, headline, sequential_report
from . import markdown as md
from . import report_kind as kind
from .hardcore_sections import FALL_INPUTS, fall_tables
from .report_kind import Figure
from .report_sections import (
    aggregates_section,
    claims_section,
    comparisons_section,
    discussion_section,
    effects_section,
    efficiency_section,
    equal_steps_section,
    falls_sections,
    logged_terms_section,
    runs_section,
    scoring_section,
    storage_section,
)
from .setup_section import setup_section
from .verdicts import short_label


def no_test_reason(a: Analysis) -> str | None:
    """Why the report has no test, or None when it has one."""
    if a.family.size:
        return None
    variants = list(pd.unique(a.scores["variant"]))
    if len(variants) < 2:
        return (f"the study has one variant (`{variants[0]}`), so there is nothing to compare it "
                "with")
    if a.comparisons.empty:
        return f"no other variant shares an env with the baseline `{a.baseline}`"
    if (a.scores.groupby(["variant", "env"]).size() < 2).all():
        return ("every variant has a single seed on each env, and a test needs at least two "
                "runs in each of its groups")
    return "no comparison with the baseline has at least two runs in each group"


def _sections(a: Analysis, _out: Path) -> list[str]:
    untested = no_test_reason(a)  # None: the report has tests, and their sections
    tested = untested is None
    return [setup_section(a.study, a.baseline), kind.WARNINGS, scoring_section(a),
            sequential_report.section(a),
            claims_section(a) if tested else md.text("no-test", why=untested),
            comparisons_section(a) if tested else "", equal_steps_section(a),
            *falls_sections(a, _out), logged_terms_section(a), discussion_section(a),
            aggregates_section(a),
            effects_section(a) if tested else "",
            efficiency_section(a), storage_section(a.study), kind.FIGURES, runs_section(a)]


def _tables(a: Analysis, out: Path) -> dict:
    return {"scores.csv": a.scores, "aggregates.csv": a.aggregates,
            "comparisons.csv": a.comparisons, "effects.csv": None if a.effects.empty else a.effects,
            "learning_curves.csv": a.curves, "claims.csv": None if a.claims.empty else a.claims,
            "arms.csv": None if a.arms.empty else a.arms,
            "verdicts.csv": a.verdicts, "headline.csv": headline.study_rows(a, out),
            "equal_steps.csv": None if a.equal_steps.empty else a.equal_steps,
            "logged_terms.csv": None if a.logged_terms.empty else a.logged_terms,
            **fall_tables(a.falls)}


STUDY = kind.ReportKind(
    command="report",
    flags=lambda a: a.options.flags(),
    title=lambda a: ("Pipeline check: study" if a.options.pipeline_check else "Study")
    + f" `{a.study.tidy['study'].iloc[0]}`",
    preface=lambda a: ["> " + md.text("pipeline") if a.options.pipeline_check else "",
                       f"> **Note.** {a.options.note}" if a.options.note else ""],
    sections=_sections,
    tables=_tables,
    figures=lambda a, _out: figure_plan(a),
    inputs=lambda a: ([] if a.falls is None else FALL_INPUTS) + ([DISCUSSION] if a.discussion else []),
)


def write_report(results: str | Path, out: str | Path, options: ReportOptions | None = None,
                 *, render_figures: bool = True, self_contained: bool = True,
                 write_to: str | Path | None = None,
                 progress: Callable[[str], None] | None = None) -> Path:
    """Write the report of the study at ``results`` (a results folder or tidy file) to
    ``out``: README.md, the CSVs, figures/*.png and, when ``self_contained``, a copy of the
    tidy table (and meta.json / episodes.csv) so that it regenerates from the folder alone.

    ``write_to`` writes the files elsewhere while README.md still describes ``out`` (used
    by :func:`check_report`). ``progress(line)`` hears of each stage as it starts, with
    the seconds since the start, and of each warning the README lists (the files are the
    same with or without it). Returns the folder written."""
    say = kind.timed(progress)
    a = analyse(results, options or ReportOptions(), progress=say, folder=out)
    for warning in a.warnings if progress is not None else []:
        progress(f"warning: {warning}")
    return kind.write(STUDY, a, out, source=None if self_contained else results,
                      render_figures=render_figures, write_to=write_to, say=say)


# ---- the figures ---------------------------------------------------------------------------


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
    return rows, " " + md.text("reference-curves", envs=", ".join(pd.unique(rows["env"])),
                               path=md.display_path(a.reference))


def _curve_figures(a: Analysis) -> list[Figure]:
    """The learning curves against steps and against episodes."""
    reference_rows, ref_note = _reference(a)
    thr, tidy = a.options.threshold, a.study.tidy
    curve_n = int(a.curves["n"].max()) if not a.curves.empty else 0
    centre = md.text("curves-mean" if intervals.iqm_is_mean(curve_n) else "curves-iqm")
    steps = Figure(
        "learning_curves_steps.png", "Learning curves against environment steps",
        md.text("curves-steps", centre=centre)
        + _range_note(a.curves, "step", tidy, reference_rows) + _dropout_note(a.curves) + ref_note,
        lambda p: figures.plot_learning_curves(a.curves, p, x="step", tidy=tidy,
                                               reference=reference_rows, threshold=thr,
                                               mark_step=a.options.at_step))
    episodes = Figure("learning_curves_episodes.png", "Learning curves against training episodes",
                      "Not drawn: the tidy table has no episode counts.", None)
    if not a.curves_by_episode.empty:
        episodes = Figure(
            episodes.file, episodes.title,
            md.text("curves-episodes") + _range_note(a.curves_by_episode, "episode", tidy, None)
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
        md.text("training-episodes"),
        lambda p: figures.plot_training_episodes(a.study.episodes, p,
                                                 threshold=a.options.threshold))


def _interval_figure(a: Analysis, label: str) -> Figure:
    final_aggregates = a.aggregates[a.aggregates["metric"] == PRIMARY_METRIC]
    no_iqm = all(intervals.iqm_is_mean(n) for n in final_aggregates["n"])
    return Figure(
        "final_return_intervals.png", f"Interval estimates of the {label}",
        (md.text("intervals-no-iqm") if no_iqm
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
        + ("; " + md.text("profiles-no-bands", min_runs=figures.PROFILE_BAND_MIN_RUNS)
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
        md.text("improvement", label=label, baseline=a.baseline) + " "
        + ("95% percentile bootstrap CIs." if primary["poi_ci_low"].notna().all()
           else md.text("improvement-no-ci", min_runs=tables.POI_MIN_RUNS)),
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
    return text + ": " + md.text("band-cut", spans="; ".join(cut))


def _dropout_note(curves: pd.DataFrame) -> str:
    if not figures.runs_drop_out(curves):
        return ""
    return " " + md.text("dropout")


def _run_counts(profiles: pd.DataFrame) -> str:
    """``3 runs per variant`` or ``2 to 5 runs per variant``: the true counts."""
    if profiles.empty:
        return "no runs"
    low, high = int(profiles["n"].min()), int(profiles["n"].max())
    return f"{low} run{'s' if high != 1 else ''} per variant" if low == high else (
        f"{low} to {high} runs per variant")


# check_report(results, out, options, self_contained=...): the report that write_report
# would write compared with ``out``'s, README.md and the CSVs byte for byte (figures: only
# that they exist); one entry per file that differs or is missing (empty: up to date).
check_report = kind.checker(write_report)
