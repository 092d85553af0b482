"""The README's generated results block: numbers come from the committed report CSVs."""

from __future__ import annotations

import pandas as pd

from analysis.readme_block import render_block
from analysis.report import ReportOptions, write_report

from .conftest_analysis import components_meta, components_tables, write_study


def test_components_lines_quote_the_report_csvs(tmp_path):
    tidy, episodes = components_tables(seeds=3, envs=("BipedalWalker-v3",), steps=60_000)
    results = write_study(tmp_path / "results", tidy, episodes, components_meta(tidy))
    out = write_report(results, tmp_path / "reports" / "components", ReportOptions(reference=None),
                       render_figures=False)
    block = render_block(tmp_path).splitlines()

    assert "Components study, 3 seeds x 60,000 steps per run" in "\n".join(block)
    rows = [line for line in block if line.startswith("| BipedalWalker-v3 |")]
    table = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
    assert [cells[1] for cells in table] == ["td3", "td3-fork", "td3-bc", "td3-fork-bc"]
    aggregates = pd.read_csv(out / "aggregates.csv").query("metric == 'final_return'")
    comparisons = pd.read_csv(out / "comparisons.csv").query("metric == 'final_return'")
    scores = pd.read_csv(out / "scores.csv")
    for cells in table:
        variant = cells[1]
        a = aggregates[aggregates["variant"] == variant].iloc[0]
        assert cells[2] == f"{a.iqm:.1f} [{a.iqm_ci_low:.1f}, {a.iqm_ci_high:.1f}]"
        runs = scores[scores["variant"] == variant]
        assert cells[3] == f"{int(runs['reached_threshold'].sum())}/3"
        stayed = runs["frac_above_after"].median()
        assert cells[4] == ("-" if pd.isna(stayed) else f"{stayed:.2f}")
        if variant == "td3":
            assert cells[5:] == ["baseline", "-"]
        else:
            c = comparisons[comparisons["variant"] == variant].iloc[0]
            assert cells[5].startswith(f"{c['diff']:+.1f} [")
            assert cells[6] == f"{c['p_holm']:.2f}"
    assert "![components learning curves](reports/components/figures/learning_curves_steps.png)" in block


def test_without_a_components_report_the_block_says_so(tmp_path):
    assert "No components report yet (`reports/components/`)." in render_block(tmp_path)


def test_one_factor_studies_appear_only_once_reported(tmp_path):
    tidy, episodes = components_tables(seeds=3, envs=("BipedalWalker-v3",), steps=60_000)
    results = write_study(tmp_path / "results", tidy, episodes, components_meta(tidy))
    assert "Failure-replay study" not in render_block(tmp_path)

    write_report(results, tmp_path / "reports" / "failure-replay", ReportOptions(reference=None),
                 render_figures=False)
    block = render_block(tmp_path)
    assert "Failure-replay study, 3 seeds x 60,000 steps per run" in block
    assert "![failure-replay learning curves](reports/failure-replay/figures/" in block
    assert "Update-schedule study" not in block


def test_a_claim_of_the_harness_is_not_called_the_study_s(tmp_path):
    from analysis.readme_block import _claim_lines

    row = {"p_holm": 0.04, "verdict": "supported"}
    for study, variant, score in [("shaping", "reward_shaping=off", "auc"),
                                  ("hidden", "hidden=256-256", "final_return")]:
        (tmp_path / study).mkdir()
        pd.DataFrame([{**row, "variant": variant, "score": score}]).to_csv(
            tmp_path / study / "claims.csv", index=False)
    [shaping] = [line for line in _claim_lines(tmp_path / "shaping") if line]
    [hidden] = [line for line in _claim_lines(tmp_path / "hidden") if line]
    assert shaping.startswith("- This harness's hypothesis on reward_shaping=off (AUC): **supported**")
    assert hidden.startswith("- The study's claim on hidden=256-256 (final return): **supported**")
