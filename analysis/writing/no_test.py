"""The report of a study with nothing to test: one variant, a single seed per variant, or a
baseline that shares no env with the others. Its family of tests is empty, so the report
leaves out the comparisons, their verdicts, the 2x2 effects and the claims (each would be
an empty table or "untestable" throughout), and says why in their place."""

from __future__ import annotations

import pandas as pd

from ..numbers.study_analysis import Analysis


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
