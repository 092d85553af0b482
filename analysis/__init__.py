"""walkbench analysis: per-run scores, robust aggregates and comparisons of the harness's
results (IQM, stratified bootstrap CIs, Welch / Mann-Whitney with Holm correction, effect
sizes and power), figures and a deterministic Markdown report.

    from analysis import load_results, score_runs, compare
    tidy = load_results("results/components")
    scores = score_runs(tidy)
    comparisons = compare(scores, baseline="td3")

Figures and the report live in ``analysis.figures`` and ``analysis.report`` (they import
matplotlib; this package alone does not).
"""

from .errors import AnalysisError
from .fork_authors import import_results, load_reference_curves, read_fork_authors
from .load import Study, load_episodes, load_results, load_study
from .scores import score_runs
from .stats import (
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
from .tables import aggregate, compare, factorial_effects, learning_curve, performance_profile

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
