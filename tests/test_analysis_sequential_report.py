"""A sequential study's report and README lines (analysis/writing/sequential_report.py), on a study
run look by look by the fake runner of tests/sequential_fakes.py: the looks table (n per
arm, statistic, boundary, decision per look) and the verdict in the study's words,
recomputed from the data; a report of it regenerates byte for byte; a recorded decision
the data do not give is named; the README block gives each claim's verdict and seeds."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from scipy import special, stats

from ablations.sequential import Request, run_until_decided
from analysis.numbers import verdict_records
from analysis.numbers.sequential import Design, Look, boundaries, information_fraction, nominal_level
from analysis.numbers.stats import mann_whitney_min_p
from analysis.numbers.study_analysis import ReportOptions
from analysis.writing import headline, sequential_report, verdicts
from analysis.writing.report import check_report, write_report
from tests.sequential_fakes import FakeRunner

ENV = "Pendulum-v1"
THRESHOLD = 300.0  # the fake runs' returns are about 300; Pendulum-v1 registers no threshold
OPTIONS = ReportOptions(threshold=THRESHOLD)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """The hidden study on synthetic runs: 256-256 ends about 2 sd lower, decided in a few
    looks; its report in ROOT/reports/hidden, as the README block reads it."""
    root = tmp_path_factory.mktemp("seq")
    fake = FakeRunner({"hidden=400-300": (300, 50), "hidden=256-256": (200, 50)})
    req = Request("hidden", "smoke", (ENV,), 3, 3000, None, {}, Design(), root / "results",
                  command="python -m ablations run hidden --until-decided", threshold=THRESHOLD)
    assert run_until_decided(req, runner=fake, echo=lambda _: None) == 0
    write_report(root / "results" / "hidden", root / "reports" / "hidden", OPTIONS,
                 render_figures=False)
    return root


def _readme(root: Path) -> str:
    return (root / "reports" / "hidden" / "README.md").read_text()


def test_the_report_shows_every_look_and_the_verdict(study):
    meta = json.loads((study / "reports" / "hidden" / "meta.json").read_text())
    (comparison,) = meta["sequential"]["comparisons"]
    looks = comparison["looks"]
    text = _readme(study)
    section = text.split("## Group-sequential design: the looks", 1)[1].split("\n## ", 1)[0]
    assert "Lan-DeMets O'Brien-Fleming spending" in section
    assert (f"**Supported** at look {looks[-1]['look']} with {comparison['seeds']} vs "
            f"{comparison['seeds']} seeds") in section
    assert 'FORK\'s)' in section and "the claim holds if 256-256 ends lower" in section
    rows = [ln for ln in section.splitlines() if ln.startswith("| hidden=256-256: final_return")]
    assert len(rows) == len(looks) >= 2
    for row, look in zip(rows, looks):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[1] == str(look["look"]) and cells[2] == f"{look['n']} / {look['n_baseline']}"
        assert cells[6].startswith("t = ") and cells[7] == f"{look['p']:.3g}"
        assert cells[9].startswith(f"p <= {look['level']:.3g} (\\|t\\| >= ")
        t_needed = stats.t.isf(look["level"] / 2, look["df"])  # the |t| that gives that p
        assert f"\\|t\\| >= {t_needed:.2f}, \\|z\\| >= {look['boundary']:.2f})" in cells[9]
        assert cells[10] == look["status"]
    assert rows[-1].endswith("| decided |") and all(r.endswith("| open |") for r in rows[:-1])
    n = comparison["seeds"]
    assert (f"Runs after look {len(looks)}: {2 * n} (seeds per arm: hidden=256-256 {n}, "
            f"hidden=400-300 {n}, 6 of them from look 1), against 20 for a fixed design at 10 "
            "seeds per arm.") in section
    assert "adds" not in section.split("Runs after look", 1)[1].split("\n", 1)[0]  # all closed
    # The fixed-sample sections keep their place, after the looks, said to ignore them.
    assert text.index("## Group-sequential design") < text.index("## The study's claim")
    assert "ignore the looks" in section and "**Warning**" not in section


def test_the_sequential_report_regenerates_byte_for_byte(study):
    folder = study / "reports" / "hidden"
    problems = check_report(folder / "tidy.csv", folder, OPTIONS)
    # README.md and the CSVs compare equal; only the figures, not drawn here, are missing.
    assert problems and all(p.startswith("figures/") and p.endswith(" missing") for p in problems)


def test_a_recorded_decision_the_data_do_not_give_is_named(study, tmp_path):
    folder = tmp_path / "hidden"
    folder.mkdir()
    for name in ("tidy.csv", "episodes.csv", "meta.json"):
        (folder / name).write_bytes((study / "reports" / "hidden" / name).read_bytes())
    meta = json.loads((folder / "meta.json").read_text())
    meta["sequential"]["comparisons"][0]["looks"][0]["status"] = "decided"
    (folder / "meta.json").write_text(json.dumps(meta))
    write_report(folder, tmp_path / "report", OPTIONS, render_figures=False)
    text = (tmp_path / "report" / "README.md").read_text()
    assert "**Warning**: recomputed from the data, these decisions differ" in text
    assert "hidden=256-256: final_return (recorded decided, open" in text


def test_the_fixed_sample_verdicts_say_so_and_each_claim_gives_the_looks_verdict(study, tmp_path):
    """The same runs tested as one sample can land on the other side of 0.05 from the
    design (the looks spend alpha, Holm runs over another family): one claim, two verdicts,
    unless the report says which is the study's."""
    meta = json.loads((study / "reports" / "hidden" / "meta.json").read_text())
    look = meta["sequential"]["comparisons"][0]["looks"][-1]["look"]
    text = _readme(study)
    claims = text.split("## The study's claim as one fixed sample\n", 1)[1].split("\n## ", 1)[0]
    assert "the study's verdict on each claim is its group-sequential one (above)" in claims
    (claim,) = [ln for ln in claims.splitlines() if ln.startswith("- **hidden=256-256 vs")]
    assert "** as one fixed sample with " in claim
    assert claim.endswith(f" The study's verdict, from its looks: supported at look {look}.")
    verdicts_part = text.split("## Verdicts against `hidden=400-300` as one fixed sample\n", 1)[1]
    first = [ln for ln in verdicts_part.splitlines() if ln.startswith("- ")][0]
    assert "** as one fixed sample with " in first
    assert "every fixed-sample verdict in this report" in text
    assert "its own verdicts are the group-sequential ones" in text
    # The same runs without their looks: a fixed design, whose verdicts are its own.
    folder = tmp_path / "hidden"
    folder.mkdir()
    for name in ("tidy.csv", "episodes.csv"):
        (folder / name).write_bytes((study / "reports" / "hidden" / name).read_bytes())
    del meta["sequential"]
    (folder / "meta.json").write_text(json.dumps(meta))
    write_report(folder, tmp_path / "report", OPTIONS, render_figures=False)
    fixed = (tmp_path / "report" / "README.md").read_text()
    assert "## The study's claim\n" in fixed and "## Verdicts against `hidden=400-300`\n" in fixed
    assert "one fixed sample" not in fixed and "from its looks" not in fixed
    assert "every verdict in this report" in fixed


def test_the_readme_and_the_reports_index_give_each_claims_verdict_and_seeds(study):
    meta = json.loads((study / "reports" / "hidden" / "meta.json").read_text())
    (comparison,) = meta["sequential"]["comparisons"]
    n, look = comparison["seeds"], comparison["looks"][-1]["look"]
    lines = _section(study, "Hidden-sizes study")
    assert lines[0].startswith(f"{n} seeds (group-sequential) x 3,000 steps")
    claim = [ln for ln in lines if ln.startswith("- The study's claim: **hidden=256-256 vs")]
    assert len(claim) == 1
    assert f"**Supported** at look {look} with {n} vs {n} seeds; mean difference " in claim[0]
    # README.md's table: the design's verdict and seeds, no fixed-sample p, and a note.
    (row,) = _rows(headline.render_block(study))
    assert row[3:6] == [f"supported (group-sequential, look {look})", f"{n} vs {n}", "-"]
    last = comparison["looks"][-1]  # the estimate and repeated interval of that look
    low, high = last["interval"]
    assert row[2] == (f"final return, mean difference {last['estimate']:+.1f}, repeated CI [{low:+.1f}, "
                      f"{high:+.1f}]")
    assert "a group-sequential study's verdict is its design's" in headline.render_block(study)
    assert verdict_records.recorded_sequential({}, "hidden=256-256", "final_return", ENV) is None


def test_a_study_stopped_between_looks_reports_its_open_comparison_once(tmp_path):
    """Look 2 interrupted: the report of look 1, the README's row and the reports index say
    the comparison is open after look 1, with its seeds, and name that look once."""
    fake = FakeRunner({"hidden=400-300": (300, 50), "hidden=256-256": (200, 50)},
                      interrupt_at={"looks/2"})
    req = Request("hidden", "smoke", (ENV,), 3, 3000, None, {}, Design(), tmp_path / "results",
                  command="python -m ablations run hidden --until-decided", threshold=THRESHOLD)
    assert run_until_decided(req, runner=fake, echo=lambda _: None) == 130
    write_report(tmp_path / "results" / "hidden", tmp_path / "reports" / "hidden", OPTIONS,
                 render_figures=False)
    text = (tmp_path / "reports" / "hidden" / "README.md").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("- **hidden=256-256 vs"))
    assert "**Open after look 1** with 3 vs 3 seeds; mean difference " in line
    assert " at look " not in line
    assert ("Look 2 adds 4 runs (hidden=256-256 to 5 seeds, hidden=400-300 to 5 seeds; fewer to "
            "train where another study on the same `--out` has them)") in text
    (row,) = _rows(headline.render_block(tmp_path))
    assert row[3:5] == ["open after look 1 (group-sequential)", "3 vs 3"]
    claim = [ln for ln in _section(tmp_path, "Hidden-sizes study")
             if ln.startswith("- The study's claim: **hidden=256-256 vs")]
    assert len(claim) == 1 and "**Open after look 1** with 3 vs 3 seeds; mean difference" in claim[0]
    assert " at look " not in claim[0]


def test_a_sequential_verdict_names_the_seeds_once_at_the_cap():
    def line(status: str, verdict: str, seeds: int) -> str:
        return verdicts.sentence(_record(
            whose="the study's claim", arm="init=orthogonal", baseline="init=xavier",
            score="steps_to_threshold", threshold=300.0, status=status, verdict=verdict,
            seeds_arm=seeds, seeds_baseline=seeds, look=5, design="group-sequential",
            estimate_name="Hodges-Lehmann shift", estimate=17500.0, interval="repeated CI",
            ci_low=-20000.0, ci_high=math.inf))

    assert line("at the cap", "not decided at 10 seeds", 10) == (
        "**init=orthogonal vs init=xavier** (steps to 300): **Not decided at 10 seeds** at "
        "look 5; Hodges-Lehmann shift +17,500, repeated CI [-20,000, +inf].")
    assert "**Supported** at look 5 with 7 vs 7 seeds;" in line("decided", "supported", 7)


def test_the_readme_cells_count_the_runs_with_a_score_where_fewer():
    meta = {"sequential": {
        "design": {"threshold": 300.0}, "baseline": "warmup=10000",
        "looks": [{"seeds": {"warmup=10000": [0, 1, 2], "warmup=5000": [0, 1, 2]}}],
        "comparisons": [{"arm": "warmup=5000", "score": "frac_above_after", "env": ENV,
                         "test": "rank", "verdict": "open after look 1", "seeds": 3,
                         "looks": [{"look": 1, "n": 1, "n_baseline": 3, "estimate": -0.24,
                                    "interval": [None, None]}]}]}}
    found = verdict_records.recorded_sequential(meta, "warmup=5000", "frac_above_after", ENV)
    cells = headline.verdict_cells(_record(
        question="q", arm="warmup=5000", baseline="warmup=10000", score="frac_above_after",
        threshold=300.0, **found), "warmup")
    assert cells[2:5] == [
        "fraction of later evals >= 300, Hodges-Lehmann shift -0.24, repeated CI [-inf, +inf]",
        "open after look 1 (group-sequential)", "3 vs 3 (1 vs 3 with a score)"]


def _record(**fields):
    """One verdict record, as ``headline.csv`` holds it."""
    return verdicts.records(verdict_records.table([{**fields, "kind": "verdict"}]))[0]


def _rows(block: str) -> list[list[str]]:
    lines = block.splitlines()
    start = lines.index("| " + " | ".join(headline.HEADER) + " |") + 2
    return [[c.strip() for c in x.strip("|").split(" | ")] for x in lines[start:]
            if x.startswith("| ")]


def _section(root: Path, title: str) -> list[str]:
    """The lines of a report's detail in reports/README.md."""
    index = headline.render_reports_index(root)
    return [x for x in index.split(f"### {title}\n", 1)[1].split("\n### ", 1)[0].splitlines() if x]


def _look(n: int, n_baseline: int, level: float) -> Look:
    c = float(-special.ndtri(level / 2))  # the |z| boundary whose nominal level is ``level``
    return Look(look=1, n=n, n_baseline=n_baseline, fraction=0.5, estimate=0.0, statistic=0.0,
                df=math.nan, p=1.0, alpha=0.025, boundary=c, level=level,
                interval=(-math.inf, math.inf), interval_level=level, status="open", final=False)


def test_a_rank_look_whose_boundary_no_outcome_can_reach_is_marked():
    # 5 vs 5 runs: the exact Mann-Whitney p is never below 2 / C(10, 5) = 2 / 252.
    look = _look(5, 5, 0.00151)
    assert sequential_report.smallest_p(look, "rank") == pytest.approx(2 / 252)
    assert sequential_report._decision(look, "rank") == "open (out of reach: p >= 0.00794)"
    assert sequential_report.smallest_p(_look(5, 5, 0.0081), "rank") is None  # floor 0.0079
    assert sequential_report.smallest_p(_look(7, 7, 0.00682), "rank") is None
    assert sequential_report.smallest_p(look, "welch") is None  # Welch's p has no floor
    spends_nothing = replace(look, boundary=math.inf, level=0.0)
    assert sequential_report.smallest_p(spends_nothing, "rank") is None
    assert sequential_report._decision(spends_nothing, "rank") == "open"


@pytest.mark.parametrize("alpha", [0.05, 0.025])  # one comparison; two under Holm
def test_with_every_run_scored_a_rank_comparison_can_first_stop_at_7_seeds(alpha):
    """analysis/README.md's "When a rank comparison can stop": at the default design (3 seeds,
    2 more per look, at most 10, O'Brien-Fleming), the boundaries at 3 and 5 seeds per arm
    are below the exact Mann-Whitney floor, the one at 7 above it."""
    seeds = [3, 5, 7, 9, 10]
    bounds = boundaries([information_fraction(n, n, 10) for n in seeds], alpha, "obf")
    reachable = [mann_whitney_min_p(n, n) <= nominal_level(c) for n, c in zip(seeds, bounds)]
    assert reachable == [False, False, True, True, True]
