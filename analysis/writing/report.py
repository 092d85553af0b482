"""The study report: one study's runs scored, compared with the baseline and tested, with
its figures and CSVs, as a kind of :mod:`analysis.writing.report_kind`. A study with nothing
to test (one variant, one seed per variant, a baseline that shares no env with the others)
has an empty family of tests: its report says why, in place of the sections of tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from ..numbers.study_analysis import Analysis, ReportOptions, analyse
from . import headline, sequential_report
from . import report_kind as kind
from .figure_plan import figure_plan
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

PIPELINE = ("> **A pipeline check, not a result.** It shows that the code runs end to end "
            "(training, export, statistics, figures); its budget is too small for any "
            "comparison below to say which variant is better.")


def no_test_reason(a: Analysis) -> str | None:
    """Why the report has no test, or None when it has one."""
    if a.family.size:
        return None
    variants = list(pd.unique(a.scores["variant"]))
    if len(variants) < 2:
        return f"the study has one variant (`{variants[0]}`), so there is nothing to compare it with"
    if a.comparisons.empty:
        return f"no other variant shares an env with the baseline `{a.baseline}`"
    if (a.scores.groupby(["variant", "env"]).size() < 2).all():
        return ("every variant has a single seed on each env, and a test needs at least two "
                "runs in each of its groups")
    return "no comparison with the baseline has at least two runs in each group"


def no_test_section(why: str) -> str:
    return ("## No test\n\n"
            f"This report tests nothing: {why}. It shows the runs, their scores with intervals "
            "where a group has the runs for one, and the figures; the comparisons with the "
            "baseline, their verdicts, the 2x2 effects and the claims' tests are left out. "
            "More seeds, or another variant on the same env, give them.")


def _name(a: Analysis) -> str:
    return str(a.study.tidy["study"].iloc[0])


def _sections(a: Analysis, _out: Path) -> list[str]:
    untested = no_test_reason(a)  # None: the report has tests, and their sections
    tested = untested is None
    return [setup_section(a.study, a.baseline), kind.WARNINGS, scoring_section(a),
            sequential_report.section(a),
            claims_section(a) if tested else no_test_section(untested),
            comparisons_section(a) if tested else "", aggregates_section(a),
            effects_section(a) if tested else "",
            efficiency_section(a), storage_section(a.study), kind.FIGURES, runs_section(a)]


def _tables(a: Analysis, out: Path) -> dict:
    return {"scores.csv": a.scores, "aggregates.csv": a.aggregates,
            "comparisons.csv": a.comparisons, "effects.csv": None if a.effects.empty else a.effects,
            "learning_curves.csv": a.curves, "claims.csv": None if a.claims.empty else a.claims,
            "arms.csv": None if a.arms.empty else a.arms,
            "verdicts.csv": a.verdicts, "headline.csv": headline.study_rows(a, out)}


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
    a = analyse(results, options or ReportOptions(), progress=say)
    for warning in a.warnings if progress is not None else []:
        progress(f"warning: {warning}")
    return kind.write(STUDY, a, out, source=None if self_contained else results,
                      render_figures=render_figures, write_to=write_to, say=say)


# check_report(results, out, options, self_contained=...): the report that write_report
# would write compared with ``out``'s, README.md and the CSVs byte for byte (figures: only
# that they exist); one entry per file that differs or is missing (empty: up to date).
check_report = kind.checker(write_report)
