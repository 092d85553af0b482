"""What a study report adds where its runs are walkers at an episode budget: the arms at
equal env steps, and, when the report folder holds a fall evaluation
(``python -m algos.tools.falls``), where each arm falls and its walker; and, in any study
report, the reading its authors wrote beside the numbers (``discussion.md``)."""

from __future__ import annotations

from pathlib import Path

from . import hardcore_sections
from . import markdown as md


def equal_steps_section(a) -> str:
    """Each arm against the baseline at its env's shortest run's last step (empty where
    every run of an env ended at the same step)."""
    t = a.equal_steps
    if t.empty:
        return ""
    columns = [("arm", "variant"), ("env", "env"), ("at step", lambda r: f"{r.at_step:,}"),
               ("runs (arm / baseline)", lambda r: f"{r.n_variant} / {r.n_baseline}"),
               ("final return at that step (arm / baseline)",
                lambda r: f"{md.num(r.mean_variant)} / {md.num(r.mean_baseline)}"),
               ("difference [95% CI]", lambda r: f"{md.num(r.mean_diff, sign=True)} "
                f"{md.ci(r.ci_low, r.ci_high, sign=True)}"),
               ("Welch p", lambda r: md.p_value(r.welch_p)),
               ("Hedges' g", lambda r: md.num(r.hedges_g, 2))]
    return md.text("equal-steps", baseline=a.baseline) + "\n\n" + md.table_of(columns, t)


def falls_sections(a, out: Path) -> list[str]:
    """Where each arm fails and its walker, when ``out`` holds a fall evaluation."""
    if a.falls is None:
        return []
    variants = list(dict.fromkeys(a.falls.outcomes["variant"]))
    return [hardcore_sections.falls_section(a.falls, md.text("falls-lead"),
                                            command="python -m algos.tools.falls"),
            hardcore_sections.gif_section(a.falls, variants, out)]


def discussion_section(a) -> str:
    """The folder's ``discussion.md`` under its own heading: a reading of the tables written
    by hand, which quotes no number (the tables hold them)."""
    if not a.discussion:
        return ""
    return md.text("discussion") + "\n\n" + a.discussion
