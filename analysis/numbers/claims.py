"""The study's claims on the design card's factors, and what a report's data say of each.

"Learning to walk with TD3-FORK+BC" makes a claim on each factor it tried; a report of a
study of that factor quotes the claim, tests it on the score that measures it, and gives a
verdict in words:

- **supported**: the test is significant (Holm-corrected over the report's one family of
  tests, :mod:`analysis.numbers.family`) in the claimed direction;
- **contradicted**: significant in the other direction;
- **not decidable** at this study's seeds and budget otherwise, with the numbers that say
  why (the difference, its p, and the smallest p a rank test can reach at these seeds).

Each arm is also compared with the baseline on the four scores the claims speak of: final
return, AUC, steps to the threshold (censored at the run's last evaluation when not
reached) and the fraction of later evaluations still at or above it.

The claims, their tests and verdicts are here; each verdict as a record, whose cells and
sentence the reports print, is in :mod:`analysis.numbers.verdict_records`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import family, stats
from .formats import num, steps

CENSORED = math.inf  # a run that never reached the threshold ranks after every one that did


@dataclass(frozen=True)
class Claim:
    study: str
    variant: str  # the arm the claim is about; compared with the study's baseline
    quote: str  # the study's words, quoted in the report
    score: str  # the per-run score that tests it (a column of score_runs)
    direction: int  # +1: the claim says the arm scores higher than the baseline; -1: lower
    reading: str  # what the claim means for that score, in words
    headline: str  # the claim in a few words, for the README's headline table
    source: str = "the study"


CLAIMS: tuple[Claim, ...] = (
    Claim("warmup", "warmup=5000",
          'with 5000 random warm-up steps the agent is "less stable": the episode reward '
          '"drastically dropped to below 0 after appearing stable at 300+ points for several '
          'episodes"', "frac_above_after", -1,
          "after first reaching the threshold, fewer of its later evaluations stay there",
          "5k warm-up steps: less stable than 10k"),
    Claim("warmup", "warmup=20000",
          'with 20000 warm-up steps the agent reaches 300 "at much later episodes"',
          "steps_to_threshold", +1, "it needs more steps to first reach the threshold",
          "20k warm-up steps: 300 much later than 10k"),
    Claim("hidden", "hidden=256-256",
          '400-300 hidden units (TD3\'s sizes) "yielded better convergence results" than '
          "256-256 (FORK's)", "final_return", -1, "256-256 ends lower",
          "400-300 hidden units converge better than 256-256"),
    Claim("init", "init=orthogonal",
          'Xavier uniform initialisation with bias 0.001 gave "greater stability and faster '
          'convergence" than orthogonal (seen on Hardcore)', "frac_above_after", -1,
          "orthogonal holds the threshold less often after first reaching it",
          "Xavier init: more stable than orthogonal"),
    Claim("init", "init=orthogonal",
          'Xavier uniform initialisation with bias 0.001 gave "greater stability and faster '
          'convergence" than orthogonal (seen on Hardcore)', "steps_to_threshold", +1,
          "orthogonal needs more steps to first reach the threshold",
          "Xavier init: converges faster than orthogonal"),
    Claim("shaping", "reward_shaping=off",
          "reward shaping (rewards x5, a fall's -100 stored as -5) is what makes this recipe "
          "fast: without it, td3-fork-bc learns more slowly", "auc", -1,
          "without shaping the area under the learning curve is smaller",
          "without reward shaping, slower learning",
          source="this harness's hypothesis (shaping is not on the design card)"),
    # The Hardcore BC study (studies/hardcore-bc.toml) tests the study's Hardcore claim; its
    # other claims (a weaker or a Q-filtered clone term) are this harness's.
    Claim("hardcore-bc", "td3-fork-bc",
          "BC provided significant performance improvement in the hardcore environment",
          "final_return", +1, "td3-fork-bc ends higher", "BC helps TD3-FORK on Hardcore"),
)
DEFINED = "this harness's hypothesis (a claim of the study's definition)"

# The studies without claims, by the one comparison their report exists for: report folder
# -> (arm, score, the question in a few words); the arm is compared with the baseline.
HEADLINE_COMPARISONS = {
    "components": ("td3-fork-bc", "final_return", "FORK+BC together vs plain TD3"),
    "failure-replay": ("failure_replay=off", "final_return", "without 5:1 failure replay"),
    "schedule": ("update_schedule=episode", "final_return",
                 "updates in a burst per episode, not per step"),
}

ARM_SCORES = ("final_return", "auc", "steps_to_threshold", "frac_above_after")


def claims_for(study: str, definition: Mapping | None = None) -> list[Claim]:
    """The claims a report of ``study`` tests: the study's own (:data:`CLAIMS`), then those
    a user's study definition holds (``meta.json``'s ``definition``: each claim's arm, score,
    direction +1/-1 and optionally its words, ``says``). A defined claim is the definition's
    hypothesis, unless it is on the arm and score of one of the study's (which it quotes)."""
    quoted = [c for c in CLAIMS if c.study == study]
    known = {(c.variant, c.score) for c in quoted}
    defined = [defined_claim(study, c) for c in (definition or {}).get("claims") or []]
    return quoted + [c for c in defined if (c.variant, c.score) not in known]


def defined_claim(study: str, record: Mapping) -> Claim:
    """A claim of a user's study definition, in the words a report quotes."""
    arm, score, direction = record["arm"], record["score"], int(record["direction"])
    word = "higher" if direction > 0 else "lower"
    says = record.get("says") or f"{arm} scores {word} than the baseline on {score}"
    return Claim(study, arm, says, score, direction, f"{arm} scores {word} on {score}", says,
                 source=DEFINED)


# ---- per-score comparisons ---------------------------------------------------------------


def score_values(scores: pd.DataFrame, variant: str, env: str, score: str) -> np.ndarray:
    """One value per run (seed order); steps to the threshold of a run that never reached
    it are :data:`CENSORED`; the fraction after is NaN (undefined) for such a run."""
    runs = scores[(scores["variant"] == variant) & (scores["env"] == env)].sort_values("seed")
    if score == "steps_to_threshold":
        return np.array([CENSORED if pd.isna(v) else float(v) for v in runs[score]])
    return pd.to_numeric(runs[score], errors="coerce").to_numpy(float)


def min_rank_p(n1: int, n2: int) -> float:
    """The smallest two-sided p a Mann-Whitney test can reach with n1 vs n2 runs (no ties)."""
    if n1 < 1 or n2 < 1:
        return 1.0  # no runs on one side: no test, nothing can be decided
    return stats.mann_whitney_min_p(n1, n2)


def summary(values: np.ndarray, score: str) -> str:
    """A score's per-run values and their median, as a report cell."""
    if score == "steps_to_threshold":
        cells = ["not reached" if np.isinf(v) else steps(v) for v in values]
        finite = values[~np.isinf(values)]
        med = float(np.median(values)) if len(values) else math.nan
        middle = "not reached" if np.isinf(med) else steps(med) if len(finite) else "n/a"
        return f"median {middle} ({', '.join(cells)})"
    cells = ["n/a" if np.isnan(v) else num(v, 2 if score == "frac_above_after" else 1)
             for v in values]
    defined = values[~np.isnan(values)]
    med = num(float(np.median(defined)), 2 if score == "frac_above_after" else 1) \
        if len(defined) else "n/a"
    return f"median {med} ({', '.join(cells)})"


def median_difference(x: np.ndarray, y: np.ndarray) -> float:
    """The arm's median minus the baseline's (inf when exactly one median is censored)."""
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if len(x) == 0 or len(y) == 0:
        return math.nan
    mx, my = float(np.median(x)), float(np.median(y))
    if np.isinf(mx) and np.isinf(my):
        return 0.0
    return mx - my


def arm_rows(scores: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """Each arm against the baseline on the four scores: both sides' values, the median
    difference and a two-sided Mann-Whitney p with the smallest p these runs allow."""
    rows = []
    for env in pd.unique(scores["env"]):
        arms = [v for v in pd.unique(scores["variant"]) if v != baseline]
        for variant in arms:
            for score in ARM_SCORES:
                x = score_values(scores, variant, env, score)
                y = score_values(scores, baseline, env, score)
                nx, ny = int((~np.isnan(x)).sum()), int((~np.isnan(y)).sum())
                rows.append({"env": env, "variant": variant, "baseline": baseline,
                             "score": score, "n": nx, "n_baseline": ny,
                             "median": float(np.median(x[~np.isnan(x)])) if nx else math.nan,
                             "baseline_median": float(np.median(y[~np.isnan(y)])) if ny
                             else math.nan,
                             "median_diff": median_difference(x, y),
                             "p_mwu": stats.mann_whitney_p(x, y),
                             "min_attainable_p": min_rank_p(nx, ny),
                             "values": summary(x, score), "baseline_values": summary(y, score)})
    return pd.DataFrame(rows)


# ---- verdicts ------------------------------------------------------------------------------


def claim_tests(claims: list[Claim], scores: pd.DataFrame, comparisons: pd.DataFrame,
                baseline: str) -> pd.DataFrame:
    """One row per claim and env: the test and its (uncorrected) p. Final return and AUC
    use the report's comparison of the arm with ``baseline`` (its Welch's t-test: the same
    test, so one p and one verdict); steps to the threshold and the fraction after use a
    Mann-Whitney test (exact at these sizes, :func:`analysis.numbers.stats.mann_whitney_p`)."""
    rows = []
    for claim in claims:
        for env in pd.unique(scores["env"]):
            x = score_values(scores, claim.variant, env, claim.score)
            y = score_values(scores, baseline, env, claim.score)
            if len(x) == 0 or len(y) == 0:
                continue
            nx, ny = int((~np.isnan(x)).sum()), int((~np.isnan(y)).sum())
            row = {"env": env, "variant": claim.variant, "baseline": baseline,
                   "score": claim.score, "direction": claim.direction, "n": nx,
                   "n_baseline": ny, "values": summary(x, claim.score),
                   "baseline_values": summary(y, claim.score)}
            cmp = comparisons[(comparisons["metric"] == claim.score)
                              & (comparisons["variant"] == claim.variant)
                              & (comparisons["baseline"] == baseline)
                              & (comparisons["env"] == env)] if len(comparisons) else comparisons
            if claim.score in ("final_return", "auc") and len(cmp):
                c = cmp.iloc[0]
                row.update(test=family.WELCH, diff=float(c["diff"]), p=float(c["p_welch"]),
                           diff_ci_low=float(c["diff_ci_low"]),
                           diff_ci_high=float(c["diff_ci_high"]), min_attainable_p=0.0)
            else:
                row.update(test=family.RANK, diff=median_difference(x, y),
                           p=stats.mann_whitney_p(x, y), diff_ci_low=math.nan,
                           diff_ci_high=math.nan, min_attainable_p=min_rank_p(nx, ny))
            rows.append(row)
    return pd.DataFrame(rows)


def verdicts(claims: list[Claim], scores: pd.DataFrame, comparisons: pd.DataFrame,
             baseline: str, alpha: float = stats.ALPHA) -> pd.DataFrame:
    """The claims' tests with their verdicts, Holm-corrected over one family: the
    ``comparisons`` given and the claims' own rank tests (a report adds its 2x2 effects,
    :func:`analysis.numbers.family.correct`)."""
    tests = claim_tests(claims, scores, comparisons, baseline)
    if tests.empty:
        return tests
    return family.correct(comparisons if len(comparisons) else None, None, tests,
                          alpha=alpha)[2]
