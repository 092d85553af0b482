"""One family of tests per report: every verdict from one Holm correction, a test counted
once wherever it is printed, the family-wise error rate held by simulation, and verdicts
that say when the two sides ran on different CPU models."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.numbers import claims, family, machines, stats, verdict_records
from analysis.numbers.load import Study
from analysis.writing import verdicts
from analysis.writing.setup_section import setup_section

ROOT = Path(__file__).resolve().parents[1]
ENV = "BipedalWalker-v3"


def _comparison(metric: str, p: float, diff: float = -100.0) -> dict:
    return {"metric": metric, "env": ENV, "variant": "reward_shaping=off",
            "baseline": "reward_shaping=on", "diff": diff, "p_welch": p, "hedges_g": -3.0,
            "diff_ci_low": diff - 50, "diff_ci_high": diff + 50}


def test_a_claim_on_a_compared_score_is_that_comparison_one_p_one_verdict():
    """The committed shaping report's numbers: Welch p 0.031 (final return) and 0.036 (AUC,
    the claim's score). Holm over the claim alone said supported (0.036) while Holm over the
    comparisons said not significant (0.062); one family gives 0.062 to both."""
    comparisons = pd.DataFrame([_comparison("final_return", 0.0311727),
                                _comparison("auc", 0.0363101)])
    claim = pd.DataFrame([{"env": ENV, "variant": "reward_shaping=off",
                           "baseline": "reward_shaping=on", "score": "auc", "direction": -1,
                           "test": family.WELCH, "diff": -155.1, "p": 0.0363101}])
    fixed, _, claim_row, tests = family.correct(comparisons, None, claim)
    assert tests.size == 2 and tests.shared == 1
    assert fixed["p_holm"].tolist() == pytest.approx([2 * 0.0311727] * 2)
    assert claim_row["p_holm"].iloc[0] == fixed["p_holm"].iloc[1]
    assert fixed["verdict"].tolist() == [family.NOT_SIGNIFICANT] * 2
    assert claim_row["verdict"].iloc[0] == family.NOT_DECIDABLE
    assert fixed["seeds_needed_alpha"].tolist() == pytest.approx([0.025, 0.025])
    assert tests.describe() == ("2 tests: the comparisons with the baseline (2); 1 of the "
                                "comparisons is also the test of a claim")


def test_rank_claims_and_2x2_effects_join_the_family():
    comparisons = pd.DataFrame([_comparison("final_return", 0.01), _comparison("auc", 0.5)])
    effects = pd.DataFrame([{"env": ENV, "metric": "auc", "effect": "BC main effect",
                             "p": 0.02}])
    claim = pd.DataFrame([{"env": ENV, "variant": "reward_shaping=off",
                           "baseline": "reward_shaping=on", "score": "steps_to_threshold",
                           "direction": 1, "test": family.RANK, "diff": 5000.0, "p": 0.004}])
    fixed, effects, claim, tests = family.correct(comparisons, effects, claim)
    assert tests.size == 4
    # Holm over 0.004, 0.01, 0.02, 0.5: x4, x3, x2, x1
    assert claim["p_holm"].iloc[0] == pytest.approx(0.016)
    assert fixed["p_holm"].tolist() == pytest.approx([0.03, 0.5])
    assert effects["p_holm"].iloc[0] == pytest.approx(0.04)
    assert claim["verdict"].iloc[0] == family.SUPPORTED
    assert effects["verdict"].iloc[0] == fixed["verdict"].iloc[0] == family.SIGNIFICANT
    assert tests.describe() == ("4 tests: the comparisons with the baseline (2), the 2x2 "
                                "effects (1) and the claims' own tests (1)")


def test_the_verdict_words_come_from_one_decision():
    assert family.comparison_verdict(0.049) == family.SIGNIFICANT
    assert family.comparison_verdict(0.05) == family.NOT_SIGNIFICANT
    assert family.comparison_verdict(math.nan) == family.UNTESTABLE
    assert family.claim_verdict(-1.0, -1, 0.01) == family.SUPPORTED
    assert family.claim_verdict(1.0, -1, 0.01) == family.CONTRADICTED
    assert family.claim_verdict(-1.0, -1, 0.05) == family.NOT_DECIDABLE
    assert family.claim_verdict(0.0, -1, 0.01) == family.NOT_DECIDABLE


def _null_study(rng: np.random.Generator, n: int) -> pd.DataFrame:
    """A warm-up study in which no arm differs from the baseline."""
    rows = []
    for variant in ("warmup=10000", "warmup=5000", "warmup=20000"):
        for seed in range(n):
            rows.append({"variant": variant, "env": ENV, "seed": seed,
                         "final_return": rng.normal(250, 50), "auc": rng.normal(50, 30),
                         "steps_to_threshold": float(rng.integers(10, 30) * 5000),
                         "frac_above_after": float(rng.integers(0, 5) / 4),
                         "last_step": 150000})
    return pd.DataFrame(rows)


def _welch_comparisons(scores: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """The comparisons' Welch tests alone (what the family reads of them)."""
    rows = []
    for metric in ("final_return", "auc"):
        y = scores.loc[scores["variant"] == baseline, metric].to_numpy(float)
        for variant in ("warmup=5000", "warmup=20000"):
            x = scores.loc[scores["variant"] == variant, metric].to_numpy(float)
            rows.append({"metric": metric, "env": ENV, "variant": variant, "baseline": baseline,
                         "p_welch": stats.welch_p(x, y), "hedges_g": math.nan})
    return pd.DataFrame(rows)


def test_the_family_holds_the_chance_of_any_false_verdict_under_alpha():
    """Simulated null warm-up studies (6 seeds a side, so the rank claims can reach 0.05):
    4 Welch comparisons and 2 rank claims per report. The share of reports with at least
    one significant, supported or contradicted verdict stays at or under 0.05 (up to
    simulation error); the same tests uncorrected give far more."""
    rng = np.random.default_rng(3)
    listed = claims.claims_for("warmup")
    any_false, any_uncorrected, studies = 0, 0, 120
    for _ in range(studies):
        scores = _null_study(rng, 6)
        comparisons = _welch_comparisons(scores, "warmup=10000")
        tests = claims.claim_tests(listed, scores, comparisons, "warmup=10000")
        fixed, _, decided, fam = family.correct(comparisons, None, tests)
        assert fam.size == 6
        any_false += bool((fixed["verdict"] == family.SIGNIFICANT).any()
                          or (decided["verdict"] != family.NOT_DECIDABLE).any())
        any_uncorrected += bool((fam.tests["p"] < 0.05).any())
    assert any_false / studies <= 0.05 + 2.5 * math.sqrt(0.05 * 0.95 / studies)
    assert any_uncorrected / studies > 0.12


# ---- where the runs ran ----------------------------------------------------------------------


def test_each_run_s_cpu_is_its_own_column_of_the_tidy_table():
    """The committed shaping study: look 1 reused seeds 0-2 (the arm's from a part run on an
    Intel Xeon, the baseline's from components on an AMD EPYC), look 2 trained seeds 3-4 on
    an AMD EPYC."""
    scores = pd.read_csv(ROOT / "reports" / "shaping" / "scores.csv")
    cpu = scores.set_index(["variant", "seed"])["cpu"]
    assert cpu[("reward_shaping=off", 0)] == "Intel(R) Xeon(R) Processor"
    assert cpu[("reward_shaping=on", 2)] == "AMD EPYC"  # reused from components
    assert cpu[("reward_shaping=off", 3)] == "AMD EPYC"  # trained by look 2
    assert machines.cpu_models(scores, "reward_shaping=on", ENV) == ["AMD EPYC"]
    assert machines.cpu_models(scores, "reward_shaping=off", ENV) == [
        "AMD EPYC", "Intel(R) Xeon(R) Processor"]
    [note] = cpu_notes(scores, "reward_shaping=on").values()
    assert note == ("The two sides ran on different CPU models (reward_shaping=off: AMD EPYC, "
                    "Intel(R) Xeon(R) Processor; reward_shaping=on: AMD EPYC), so the machine "
                    "changes along with the arm.")


def cpu_notes(scores: pd.DataFrame, baseline: str) -> dict:
    """The sentence each arm's verdict records end with, where its two sides' CPUs differ."""
    found = {}
    for env, arm in scores[["env", "variant"]].drop_duplicates().itertuples(index=False):
        r = verdict_records.sides(scores, env, arm, baseline)
        if arm != baseline and verdicts.crosses(r):
            found[(env, arm)] = verdicts._cpus(r).strip()
    return found


def _scores(cpus: list) -> pd.DataFrame:
    return pd.DataFrame({"variant": ["a", "a", "b", "b"], "env": ENV, "seed": [0, 1] * 2,
                         "cpu": cpus})


def test_runs_on_one_cpu_model_or_of_unknown_machines_get_no_note():
    assert cpu_notes(_scores(["AMD EPYC"] * 4), "a") == {}
    assert cpu_notes(_scores(["X", "X", None, None]), "a") == {}  # one side unknown
    assert cpu_notes(_scores(["X"] * 4).drop(columns="cpu"), "a") == {}  # not recorded
    # mixed within one side counts as different
    assert cpu_notes(_scores(["X", "X", "X", "Y"]), "a") == {
        (ENV, "b"): "The two sides ran on different CPU models (b: X, Y; a: X), so the machine "
                    "changes along with the arm."}


def test_the_setup_counts_each_machine_value_over_the_runs():
    rows = [{"study": "s", "variant": "a", "env": ENV, "seed": seed, "step": 0,
             "eval_return_mean": 0.0, "cpu": cpu, "commit": "a30bd6a"}
            for seed, cpu in enumerate(["AMD EPYC", "AMD EPYC", "Intel(R) Xeon(R) Processor"])]
    # joined over parts, a field is left to meta.json; one value is shown
    meta = {"machine": {"cpu": "AMD EPYC (reused from a); Intel(R) Xeon(R) Processor (b)",
                        "cores": 2, "ray": "2.60.0 (a); 2.61.0 (b)"}}
    setup = setup_section(Study(pd.DataFrame(rows), None, meta, Path("t")), "a")
    assert ("| Machine | cpu: AMD EPYC (2 runs), Intel(R) Xeon(R) Processor (1 run); "
            "commit: a30bd6a; cores: 2 |") in setup
