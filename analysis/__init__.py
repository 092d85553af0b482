"""walkbench analysis: per-run scores, robust aggregates and comparisons of the harness's
results (IQM, stratified bootstrap CIs, Welch / Mann-Whitney with Holm correction, effect
sizes and power), figures and a deterministic Markdown report.

    from analysis import load_results, score_runs, compare
    tidy = load_results("results/components")
    scores = score_runs(tidy)
    comparisons = compare(scores, baseline="td3")

Two rooms: ``analysis.numbers`` loads the runs and computes every number (scores,
intervals, tests, the one family of tests and its correction, the claims' verdicts, the
importers); ``analysis.writing`` turns them into text and pictures (report sections,
figures, the README's headline, regeneration). Writing reads numbers, never the reverse.
Figures and the report (``analysis.writing.figures``, ``analysis.writing.report``) import
matplotlib; this package alone does not.
"""

from .numbers.errors import AnalysisError
from .numbers.factorial import factorial_effects
from .numbers.fork_authors import import_results, load_reference_curves, read_fork_authors
from .numbers.load import Study, load_episodes, load_results, load_study
from .numbers.scores import score_runs
from .numbers.stats import (
    bootstrap_ci,
    hedges_g,
    holm_bonferroni,
    iqm,
    mann_whitney_p,
    probability_of_improvement,
    seeds_needed,
    t_test_power,
    welch_p,
)
from .numbers.tables import aggregate, compare, learning_curve, performance_profile

__all__ = [
    "AnalysisError",
    "Study",
    "aggregate",
    "bootstrap_ci",
    "compare",
    "factorial_effects",
    "hedges_g",
    "holm_bonferroni",
    "import_results",
    "iqm",
    "learning_curve",
    "load_episodes",
    "load_reference_curves",
    "load_results",
    "load_study",
    "mann_whitney_p",
    "performance_profile",
    "probability_of_improvement",
    "read_fork_authors",
    "score_runs",
    "seeds_needed",
    "t_test_power",
    "welch_p",
]
