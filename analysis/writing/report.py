"""The study report: one study's runs scored, compared with the baseline and tested, with
its figures and CSVs, as a kind of :mod:`analysis.writing.report_kind`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..numbers.study_analysis import DISCUSSION, Analysis, ReportOptions, analyse
from . import headline, sequential_report
from . import report_kind as kind
from .figure_plan import figure_plan
from .no_test import no_test_reason, no_test_section
from .report_sections import (
    aggregates_section,
    claims_section,
    comparisons_section,
    effects_section,
    efficiency_section,
    runs_section,
    scoring_section,
    storage_section,
)
from .setup_section import setup_section
from .walker_study_sections import discussion_section, equal_steps_section, falls_sections

PIPELINE = ("> **A pipeline check, not a result.** It shows that the code runs end to end "
            "(training, export, statistics, figures); its budget is too small for any "
            "comparison below to say which variant is better.")


def _name(a: Analysis) -> str:
    return str(a.study.tidy["study"].iloc[0])


def _sections(a: Analysis, _out: Path) -> list[str]:
    untested = no_test_reason(a)  # None: the report has tests, and their sections
    tested = untested is None
    return [setup_section(a.study, a.baseline), kind.WARNINGS, scoring_section(a),
            sequential_report.section(a),
            claims_section(a) if tested else no_test_section(untested),
            comparisons_section(a) if tested else "", equal_steps_section(a),
            *falls_sections(a, _out), discussion_section(a), aggregates_section(a),
            effects_section(a) if tested else "",
            efficiency_section(a), storage_section(a.study), kind.FIGURES, runs_section(a)]


def _tables(a: Analysis, out: Path) -> dict:
    return {"scores.csv": a.scores, "aggregates.csv": a.aggregates,
            "comparisons.csv": a.comparisons, "effects.csv": None if a.effects.empty else a.effects,
            "learning_curves.csv": a.curves, "claims.csv": None if a.claims.empty else a.claims,
            "arms.csv": None if a.arms.empty else a.arms,
            "verdicts.csv": a.verdicts, "headline.csv": headline.study_rows(a, out),
            "equal_steps.csv": None if a.equal_steps.empty else a.equal_steps,
            **{name: None if a.falls is None else getattr(a.falls, part)
               for name, part in FALL_TABLES.items()}}


FALL_TABLES = {"fall_outcomes.csv": "outcomes", "fall_obstacles.csv": "obstacles",
               "falls_by_run.csv": "by_run"}


STUDY = kind.ReportKind(
    command="report",
    flags=lambda a: a.options.flags(),
    title=lambda a: ("Pipeline check: study" if a.options.pipeline_check else "Study")
    + f" `{_name(a)}`",
    preface=lambda a: [PIPELINE if a.options.pipeline_check else "",
                       f"> **Note.** {a.options.note}" if a.options.note else ""],
    sections=_sections,
    tables=_tables,
    figures=lambda a, _out: figure_plan(a),
    files=("scores.csv", "aggregates.csv", "comparisons.csv", "effects.csv",
           "learning_curves.csv", "claims.csv", "arms.csv", "verdicts.csv", "headline.csv",
           "equal_steps.csv", *FALL_TABLES),
    inputs=lambda a: ([] if a.falls is None else ["falls.csv", "courses.csv", "falls.json"])
    + ([DISCUSSION] if a.discussion else []),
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


def check_report(results: str | Path, out: str | Path, options: ReportOptions | None = None,
                 *, self_contained: bool = True) -> list[str]:
    """Regenerate the report of ``results`` in a temporary folder and compare README.md and
    the CSVs with those in ``out`` byte for byte (figures: only that they exist). Returns
    one entry per file that differs or is missing (empty: up to date)."""
    return kind.check(STUDY, out, lambda scratch: write_report(
        results, out, options, render_figures=False, self_contained=self_contained,
        write_to=scratch))
