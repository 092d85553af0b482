"""The study's claims on its factors: the tests behind each verdict and the words of it."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.numbers import claims, family, stats, verdict_records
from analysis.writing import verdicts

NAN = math.nan


def _scores(rows: dict[str, list[tuple]]) -> pd.DataFrame:
    """variant -> per seed (final_return, auc, steps_to_threshold or None, frac_above_after)."""
    out = []
    for variant, runs in rows.items():
        for seed, (final, auc, steps, frac) in enumerate(runs):
            out.append({"variant": variant, "env": "BipedalWalker-v3", "seed": seed,
                        "final_return": final, "auc": auc,
                        "steps_to_threshold": pd.NA if steps is None else steps,
                        "frac_above_after": NAN if steps is None else frac,
                        "last_step": 150000})
    return pd.DataFrame(out)


def _sentences(study: str, scores: pd.DataFrame, table: pd.DataFrame) -> list[str]:
    """The claims' verdicts in words, as the report prints them."""
    rows = verdict_records.table(verdict_records.claims(study, scores, table, 300.0))
    return [verdicts.sentence(r) for r in verdicts.records(rows)]


def test_smallest_attainable_rank_p():
    assert claims.min_rank_p(3, 3) == pytest.approx(0.1)  # 2 / C(6, 3)
    assert claims.min_rank_p(5, 5) == pytest.approx(2 / 252)
    assert claims.min_rank_p(2, 3) == pytest.approx(0.2)
    assert claims.min_rank_p(0, 3) == 1.0


def test_rank_p_puts_censored_runs_last():
    reached = np.array([50000.0, 60000.0, 70000.0])
    never = np.array([math.inf, math.inf, math.inf])
    later = np.array([80000.0, 90000.0, 100000.0])
    # censored ranks like "after every reached run": the same p as any three later runs
    assert stats.mann_whitney_p(reached, later) == pytest.approx(0.1)
    assert stats.mann_whitney_p(reached, never) == pytest.approx(
        stats.mann_whitney_p(reached, np.array([1e9, 1e9, 1e9])))
    assert stats.mann_whitney_p(never, never) == 1.0
    assert math.isnan(stats.mann_whitney_p(np.array([NAN, NAN]), reached))


def test_three_seeds_cannot_decide_a_rank_claim_and_say_why():
    scores = _scores({"warmup=10000": [(300, 100, 80000, 0.9)] * 3,
                      "warmup=20000": [(300, 90, 120000 + i, 0.8) for i in range(3)]})
    [claim] = [c for c in claims.claims_for("warmup") if c.variant == "warmup=20000"]
    table = claims.verdicts([claim], scores, pd.DataFrame(), "warmup=10000")
    row = table.iloc[0].to_dict()
    assert row["verdict"] == "not decidable"
    assert row["p"] == pytest.approx(stats.mann_whitney_p(np.array([120000.0, 120001, 120002]),
                                                   np.array([80000.0] * 3)))
    [text] = _sentences("warmup", scores, table)
    assert "**Not decidable** with 3 vs 3 seeds; median difference +40,001;" in text
    assert "the smallest p these runs allow is 0.1." in text  # 2 / C(6, 3): never below 0.05
    assert "The estimate points the claimed way." in text


def test_a_claims_budget_counts_its_own_two_arms():
    """init's claim compares orthogonal with xavier at 10 seeds each, while init=default
    stayed at 3: the claim's verdict says 10, not the study's fewest."""
    run = (300, 100, 80000, 0.9)
    scores = _scores({"init=xavier": [run] * 10, "init=orthogonal": [run] * 10,
                      "init=default": [run] * 3})
    claim_rows = claims.verdicts(claims.claims_for("init"), scores, pd.DataFrame(), "init=xavier")
    lines = _sentences("init", scores, claim_rows)
    assert len(lines) == len(claim_rows) == 2
    assert all("**Not decidable** with 10 vs 10 seeds" in x for x in lines)


def test_ten_seeds_decide_for_and_against():
    fast = [(300, 100, 50000 + 1000 * i, 0.9) for i in range(10)]
    slow = [(300, 90, 120000 + 1000 * i, 0.8) for i in range(10)]
    [claim] = [c for c in claims.claims_for("warmup") if c.variant == "warmup=20000"]
    supported = claims.verdicts([claim], _scores({"warmup=10000": fast, "warmup=20000": slow}),
                                pd.DataFrame(), "warmup=10000")
    assert supported.iloc[0]["verdict"] == "supported"
    against = claims.verdicts([claim], _scores({"warmup=10000": slow, "warmup=20000": fast}),
                              pd.DataFrame(), "warmup=10000")
    assert against.iloc[0]["verdict"] == "contradicted"
    assert against.iloc[0]["p_holm"] < 0.001


def test_final_return_claims_use_the_reports_welch_comparison_and_its_corrected_p():
    scores = _scores({"hidden=400-300": [(300, 100, 80000, 0.9)] * 3,
                      "hidden=256-256": [(250, 90, 90000, 0.8)] * 3})
    comparisons = pd.DataFrame([{"metric": "final_return", "env": "BipedalWalker-v3",
                                 "variant": "hidden=256-256", "baseline": "hidden=400-300",
                                 "diff": -50.0, "p_welch": 0.004, "hedges_g": -2.0,
                                 "diff_ci_low": -70.0, "diff_ci_high": -30.0}])
    [claim] = claims.claims_for("hidden")
    row = claims.verdicts([claim], scores, comparisons, "hidden=400-300").iloc[0].to_dict()
    assert (row["test"], row["p"], row["verdict"]) == ("Welch's t-test", 0.004, "supported")
    [text] = _sentences("hidden", scores, claims.verdicts([claim], scores, comparisons,
                                                          "hidden=400-300"))
    # 3 runs a side: the IQM trims nothing, so the difference is named the mean's
    assert "**Supported** with 3 vs 3 seeds; mean difference -50.0 [-70.0, -30.0]" in text
    # The claim's test is the comparison's: one test in the family, however often it is named.
    both = claims.verdicts([claim, claim], scores, comparisons, "hidden=400-300")
    assert both["p_holm"].tolist() == pytest.approx([0.004, 0.004])
    # A second comparison joins the family: Holm doubles the smaller p, for both tables.
    auc = comparisons.assign(metric="auc", p_welch=0.3)
    two = pd.concat([comparisons, auc], ignore_index=True)
    row = claims.verdicts([claim], scores, two, "hidden=400-300").iloc[0]
    fixed, _, _, tests = family.correct(two, None, claims.claim_tests([claim], scores, two,
                                                                      "hidden=400-300"))
    assert row["p_holm"] == pytest.approx(0.008) == fixed["p_holm"].iloc[0]
    assert tests.size == 2 and tests.shared == 1


def test_each_arm_is_compared_on_four_scores_with_censored_steps():
    scores = _scores({"init=xavier": [(300, 100, 80000, 0.5), (310, 110, 90000, 0.75),
                                      (305, 105, None, None)],
                      "init=orthogonal": [(200, 80, None, None)] * 3})
    arms = claims.arm_rows(scores, "init=xavier")
    assert arms["score"].tolist() == list(claims.ARM_SCORES)
    steps = arms[arms["score"] == "steps_to_threshold"].iloc[0]
    assert steps["values"] == "median not reached (not reached, not reached, not reached)"
    assert steps["baseline_values"] == "median 90,000 (80,000, 90,000, not reached)"
    assert math.isinf(steps["median_diff"])
    frac = arms[arms["score"] == "frac_above_after"].iloc[0]
    assert (frac["n"], frac["n_baseline"]) == (0, 2) and math.isnan(frac["p_mwu"])
    assert frac["baseline_values"] == "median 0.62 (0.50, 0.75, n/a)"


def test_studies_without_claims_get_no_section():
    assert verdict_records.claims("components", _scores({"td3": []}), pd.DataFrame(), 300) == []
    assert {c.study for c in claims.CLAIMS} == {"init", "warmup", "hidden", "shaping",
                                                 "hardcore-bc"}


def test_a_defined_claim_is_the_harness_s_unless_it_is_the_study_s_own():
    """studies/hardcore-bc.toml claims the study's Hardcore claim and two of its own: the
    first is quoted from the study once, the others are this harness's hypotheses."""
    definition = {"claims": [
        {"arm": "td3-fork-bc", "score": "final_return", "direction": 1, "says": "BC helps"},
        {"arm": "bc_alpha=10", "score": "final_return", "direction": 1}]}
    study, mine = claims.claims_for("hardcore-bc", definition)
    assert (study.variant, study.source) == ("td3-fork-bc", "the study")
    assert study.quote.startswith("BC provided significant performance improvement")
    assert (mine.variant, mine.source) == ("bc_alpha=10", claims.DEFINED)
    assert verdict_records.whose(study) == "the study's claim"
    assert verdict_records.whose(mine) == "this harness's hypothesis"
    [other] = claims.claims_for("mine", {"claims": definition["claims"][:1]})
    assert other.source == claims.DEFINED and other.quote == "BC helps"  # not the study's elsewhere


def test_a_report_of_a_study_with_claims_has_the_sections_and_tables(tmp_path):
    from analysis.writing.report import ReportOptions, write_report
    from tests.test_ablations_merge import make_part

    part = make_part(tmp_path / "a", ["warmup=10000", "warmup=5000", "warmup=20000"],
                     study="warmup", steps=20000)  # the 20000-step warm-up fits
    out = write_report(part, tmp_path / "r", ReportOptions(reference=None), render_figures=False)
    readme = (out / "README.md").read_text()
    assert "## The study's claims" in readme and "## Each arm against the baseline" in readme
    assert ("- **warmup=5000 vs warmup=10000 on BipedalWalker-v3** (fraction of later evals >= "
            "300), the study: with 5000 random warm-up") in readme
    assert len(pd.read_csv(out / "claims.csv")) == 2
    assert len(pd.read_csv(out / "arms.csv")) == 2 * len(claims.ARM_SCORES)
