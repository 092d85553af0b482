"""README.md's generated headline and reports/README.md's detail: every number comes from
the committed reports' CSV and JSON files."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from analysis.numbers import verdict_records
from analysis.writing import headline, verdicts
from analysis.writing.headline import (
    BEGIN,
    HEADER,
    headlines,
    render_block,
    render_reports_index,
    verdict_cells,
)
from analysis.writing.report import ReportOptions, write_report
from analysis.writing.verdicts import CPU_MARK

from .conftest_analysis import components_meta, components_tables, write_study

ROOT = Path(__file__).resolve().parents[1]


def _rows(text: str) -> list[list[str]]:
    """The cells of the headline table's body rows."""
    lines = text.splitlines()
    start = lines.index("| " + " | ".join(HEADER) + " |") + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith("| "):
            break
        rows.append([c.strip() for c in line.strip("|").split(" | ")])
    return rows


def _components(tmp_path: Path, name: str = "components") -> Path:
    tidy, episodes = components_tables(seeds=3, envs=("BipedalWalker-v3",), steps=60_000)
    results = write_study(tmp_path / "results", tidy, episodes, components_meta(tidy))
    return write_report(results, tmp_path / "reports" / name, ReportOptions(reference=None),
                        render_figures=False)


# ---- the committed README.md -----------------------------------------------------------------


def test_the_readme_is_short_with_the_headline_table_on_its_first_screen():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text) < 12_000, f"README.md has {len(text):,} characters"
    first = text.splitlines()[:80]
    header = "| " + " | ".join(HEADER) + " |"
    assert header in first, "the headline table does not start in README.md's first 80 lines"
    assert any(line.startswith("![the trained walker](reports/walker/") for line in first)
    assert _rows(text)  # the table's rows follow its header


def test_every_committed_verdict_record_has_its_row():
    rows = _rows((ROOT / "README.md").read_text(encoding="utf-8"))
    found = 0
    for name, h in headlines(ROOT).items():
        records = verdicts.records(h, "verdict")
        for r in records:
            assert verdict_cells(r, name) in rows, (name, r["arm"], r["score"])
            found += 1
        claims = ROOT / "reports" / name / "claims.csv"
        if claims.is_file():  # a row per claim the report tests
            assert len(records) == len(pd.read_csv(claims))
    assert found >= 12  # init (2), warmup (2), hidden, shaping, hardcore-bc (3), three comparisons
    [shaping] = [r for r in rows if r[1] == "`reward_shaping=off` vs `reward_shaping=on`"]
    assert shaping[0].endswith("(this harness's hypothesis)")


def test_the_cpu_models_of_a_crossing_verdict_are_named_under_the_table():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    crossing = [row for row in _rows(text) if row[3].endswith(CPU_MARK)]
    assert crossing  # the committed one-factor studies reuse components' runs on AMD EPYC
    lines = [x for x in text.splitlines() if x.startswith("CPUs differ: in ")]
    assert all("Intel(R) Xeon(R) Processor" in x and "AMD EPYC" in x for x in lines)
    for row in crossing:  # each crossing study is named under exactly one pair of models
        study = row[6].split("]")[0].lstrip("[")
        named = [x.removeprefix("CPUs differ: in ").split(", the arm ran")[0].split(", ")
                 for x in lines]
        assert sum(study in studies for studies in named) == 1


def test_the_hardcore_report_leaves_its_question_to_the_study_that_tests_it():
    rows = pd.read_csv(ROOT / "reports" / "hardcore" / "headline.csv")
    assert set(rows["kind"]) == {"fact", "line"}  # two runs per arm: no verdict of its own
    assert not [r for r in _rows(render_block(ROOT)) if "reports/hardcore/" in r[-1]]


def test_the_walker_caption_and_the_throughput_line_quote_their_files():
    block = render_block(ROOT)
    gif = json.loads((ROOT / "reports" / "walker" / "gif.json").read_text())
    milestones = pd.read_csv(ROOT / "reports" / "walker" / "milestones.csv")
    [caption] = [x for x in block.splitlines() if x.startswith("*`td3-fork-bc`")]
    assert f"return {gif['return']:.1f} in {gif['length']:,} steps" in caption
    episodes = " and ".join(f"{e:,}" for e in milestones["episodes_to_train_mean"])
    assert f"both seeds reached 300, after {episodes} episodes" in caption
    bench = json.loads((ROOT / "reports" / "bench" / "bench.json").read_text())
    [line] = [x for x in block.splitlines() if x.startswith("Throughput, ")]
    for v in bench["variants"]:
        assert f"{v['variant']} {v['steps_per_sec']:.1f}" in line
    assert f"{bench['concurrency']['speedup']:.2f}x" in line


# ---- the headline of a fresh report ----------------------------------------------------------


def test_a_study_without_claims_gives_its_headline_comparison(tmp_path):
    out = _components(tmp_path)
    block = render_block(tmp_path)
    assert BEGIN in block and "No walker report yet" in block
    [row] = _rows(block)
    c = pd.read_csv(out / "comparisons.csv").query(
        "metric == 'final_return' and variant == 'td3-fork-bc'").iloc[0]
    assert row[:3] == ["FORK+BC together vs plain TD3", "`td3-fork-bc` vs `td3`",
                       f"final return, mean difference {c['diff']:+.1f} [{c['diff_ci_low']:+.1f}, "
                       f"{c['diff_ci_high']:+.1f}]"]
    assert row[3:] == [c["verdict"], "3 vs 3", f"{c['p_holm']:.2f}",
                       "[components](reports/components/README.md)"]
    assert "CPUs differ" not in block  # one machine made every run

    # td3's runs from another machine: the verdict says so, the line names both.
    h = pd.read_csv(out / "headline.csv", dtype={"cpu_arm": object, "cpu_baseline": object})
    h.loc[h["kind"] == "verdict", ["cpu_arm", "cpu_baseline"]] = ["synthetic", "Other CPU"]
    h.to_csv(out / "headline.csv", index=False)
    block = render_block(tmp_path)
    [row] = _rows(block)
    assert row[3] == c["verdict"] + CPU_MARK
    assert ("CPUs differ: in components, the arm ran on synthetic and the baseline on Other "
            "CPU; a run repeats exactly only on its own CPU model") in block


def test_without_any_report_the_block_says_so(tmp_path):
    (tmp_path / "reports").mkdir()
    block = render_block(tmp_path)
    assert "No study report yet (`reports/`)." in block
    assert "No walker report yet (`reports/walker/`)." in block
    assert "No benchmark yet (`make bench`)." in block


# ---- reports/README.md: every study's detail -------------------------------------------------


def test_the_index_holds_each_study_s_table_from_its_csvs(tmp_path):
    out = _components(tmp_path)
    index = render_reports_index(tmp_path).splitlines()

    assert "### Components study" in index
    assert "3 seeds x 60,000 steps per run ([components/](components/README.md)); " \
           "final return = mean of the last 3 evaluations, mean over seeds (the IQM of fewer than " \
           "4 runs is the mean) [95% CI]:" in index
    rows = [line for line in index if line.startswith("| BipedalWalker-v3 |")]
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
    assert "![components learning curves](components/figures/learning_curves_steps.png)" in index
    assert index[index.index("## Results") - 2].startswith("| [components](components/README.md) |")


def test_without_a_components_report_the_index_says_so(tmp_path):
    (tmp_path / "reports").mkdir()
    assert "No components report yet (`components/`)." in render_reports_index(tmp_path)


def test_one_factor_studies_appear_only_once_reported(tmp_path):
    _components(tmp_path)
    assert "Failure-replay study" not in render_reports_index(tmp_path)
    assert "without 5:1 failure replay" not in render_block(tmp_path)

    write_report(tmp_path / "results", tmp_path / "reports" / "failure-replay",
                 ReportOptions(reference=None), render_figures=False)
    index = render_reports_index(tmp_path)
    assert "### Failure-replay study" in index
    assert "3 seeds x 60,000 steps per run ([failure-replay/]" in index
    assert "![failure-replay learning curves](failure-replay/figures/" in index
    assert "Update-schedule study" not in index
    # Its headline comparison is failure_replay=off's, which these runs do not have.
    assert "without 5:1 failure replay" not in render_block(tmp_path)


def test_a_claim_of_the_harness_is_not_called_the_study_s():
    scores = pd.DataFrame({"variant": ["a", "b"], "env": "E", "seed": [0, 0]})
    lines = []
    for study, variant, score in [("shaping", "reward_shaping=off", "auc"),
                                  ("hidden", "hidden=256-256", "final_return")]:
        claims = pd.DataFrame([{"env": "E", "variant": variant, "baseline": "a", "score": score,
                                "test": "Welch's t-test", "n": 5, "n_baseline": 5, "diff": 1.0,
                                "diff_ci_low": 0.5, "diff_ci_high": 1.5, "p": 0.02,
                                "p_holm": 0.04, "min_attainable_p": 0.0, "direction": 1,
                                "values": "", "baseline_values": "", "verdict": "supported"}])
        [record] = verdict_records.claims(study, scores, claims, 300.0)
        lines.append((record["whose"], verdicts.sentence(record)))
    (shaping_whose, shaping), (hidden_whose, hidden) = lines
    assert shaping_whose == "this harness's hypothesis"
    assert shaping.startswith("**reward_shaping=off vs a on E** (AUC), this harness's hypothesis")
    assert "**Supported**" in shaping
    assert hidden_whose == "the study's claim"
    assert hidden.startswith("**hidden=256-256 vs a on E** (final return), the study: ")


def test_the_headline_cells_quote_the_claims_tests(tmp_path):
    out = _components(tmp_path, name="shaping")
    scores = pd.read_csv(out / "scores.csv")
    claim = {"env": "BipedalWalker-v3", "variant": "td3-bc", "baseline": "td3", "score": "auc",
             "n": 3, "n_baseline": 3, "test": "Welch's t-test", "diff": -12.26,
             "diff_ci_low": -30.5, "diff_ci_high": 6.0, "p": 0.01, "p_holm": 0.0312,
             "min_attainable_p": 0.0, "direction": 1, "values": "", "baseline_values": "",
             "verdict": "supported"}
    rank = {**claim, "variant": "td3-fork", "score": "steps_to_threshold", "n": 2,
            "test": "Mann-Whitney U", "diff": 5000.0, "p_holm": float("nan"),
            "verdict": "not decidable"}
    records = verdict_records.claims("shaping", scores, pd.DataFrame([claim, rank]), 300.0)
    rows = [verdict_cells({**r, "question": f"{r['arm']} vs {r['baseline']}"}, "shaping")
            for r in verdicts.records(verdict_records.table(records))]
    assert rows[0] == ["td3-bc vs td3", "`td3-bc` vs `td3`",
                       "AUC, mean difference -12.3 [-30.5, +6.0]",
                       "supported", "3 vs 3", "0.03", "[shaping](reports/shaping/README.md)"]
    assert rows[1][2:6] == ["steps to 300, median difference +5,000", "not decidable",
                            "3 vs 3 (2 vs 3 with a score)", "n/a"]


def test_a_superseded_report_leaves_the_headline_once_its_successor_reports(tmp_path):
    """The index's template says hardcore-bc supersedes hardcore: while hardcore-bc has no
    headline.csv, hardcore's row stays; once it has one, only hardcore-bc's rows are shown,
    and the index still lists hardcore, saying which report answers it now."""
    old = tmp_path / "reports" / "hardcore"
    old.mkdir(parents=True)
    facts = pd.read_csv(ROOT / "reports" / "hardcore" / "headline.csv")
    question = {"kind": "verdict", "whose": "question", "question": "BC helps TD3-FORK on Hardcore",
                "arm": "td3-fork-bc", "baseline": "td3-fork", "text": "fixed courses finished",
                "design": "no test", "status": "no test", "verdict": "no test"}
    pd.concat([facts, pd.DataFrame([question])]).to_csv(old / "headline.csv", index=False)
    before = _rows(render_block(tmp_path))
    assert before and all(row[-1] == "[hardcore](reports/hardcore/README.md)" for row in before)
    components = _components(tmp_path)
    (components.parent / "hardcore-bc").mkdir()
    (components.parent / "hardcore-bc" / "headline.csv").write_bytes(
        (components / "headline.csv").read_bytes())
    (components / "headline.csv").unlink()
    after = _rows(render_block(tmp_path))
    assert after and all(row[-1] == "[hardcore-bc](reports/hardcore-bc/README.md)"
                         for row in after)
    assert headline.superseded(headlines(tmp_path)) == {"hardcore": "hardcore-bc"}
    index = render_reports_index(tmp_path)
    (line,) = [ln for ln in index.splitlines() if ln.startswith("| [hardcore](")]
    assert "Superseded by [hardcore-bc](hardcore-bc/README.md)." in line
