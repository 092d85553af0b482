"""A study report's sections for walkers at an episode budget
(analysis/writing/report_sections.py): the arms at equal env steps where runs ended at
different steps, and, with a fall evaluation in the report folder, where each arm fails, its
walker and the finished courses beside every look of a group-sequential study."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from ablations.sequential import Request, run_until_decided
from analysis.numbers import equal_steps
from analysis.numbers.hardcore_falls import FALL_COLUMNS, Falls, coverage_warnings
from analysis.numbers.sequential import Design
from analysis.numbers.study_analysis import ReportOptions, _equal_steps
from analysis.writing.report import check_report, write_report
from tests.sequential_fakes import FakeRunner

OPTIONS = ReportOptions(threshold=300.0)
ARMS = ("hidden=400-300", "hidden=256-256")
FINISHED = {"hidden=400-300": 3, "hidden=256-256": 1}  # of 4 courses, per final actor


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("walker-study")
    fake = FakeRunner({ARMS[0]: (300, 50), ARMS[1]: (200, 50)})
    req = Request("hidden", "smoke", ("Pendulum-v1",), 3, 3000, None, {}, Design(),
                  root / "results", command="python -m ablations run hidden --until-decided",
                  threshold=300.0)
    assert run_until_decided(req, runner=fake, echo=lambda _: None) == 0
    return root / "results" / "hidden"


def _write_falls(folder: Path, seeds: dict[str, list[int]]) -> None:
    """Four courses with one stump each; every final actor of an arm finishes
    FINISHED[arm] of them and falls at the stump on the rest; best actors always fall."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for arm in ARMS:
        for seed in seeds[arm]:
            for actor in ("best", "final"):
                for course in range(4):
                    done = actor == "final" and course < FINISHED[arm]
                    rows.append({"variant": arm, "seed": seed, "actor": actor, "actor_step": 100,
                                 "course": course, "course_seed": 10 + course,
                                 "return": 300.0 if done else -100.0, "length": 50,
                                 "outcome": "finished" if done else "fell",
                                 "course_fraction": 1.0 if done else 0.5,
                                 "obstacle": "none" if done else "stump",
                                 "obstacle_size": "" if done else "1",
                                 "obstacle_number": "" if done else 0,
                                 "obstacles_passed": 1 if done else 0})
    with (folder / "falls.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[*FALL_COLUMNS, "obstacle_number"])
        writer.writeheader()
        writer.writerows(rows)
    pd.DataFrame({"course": range(4), "number": 0, "kind": "stump", "size": "1"}).to_csv(
        folder / "courses.csv", index=False)
    (folder / "falls.json").write_text(json.dumps({
        "command": "python -m algos.tools.falls RUNS --out DIR", "episodes": 4,
        "course_seed": 0, "course_stream": 2, "actors": ["best", "final"]}))


def test_the_looks_table_gives_the_finished_courses_of_each_look_s_runs(study, tmp_path):
    meta = json.loads((study / "meta.json").read_text())
    looks = meta["sequential"]["looks"]
    out = tmp_path / "report"
    _write_falls(out, looks[-1]["seeds"])
    write_report(study, out, OPTIONS, render_figures=False)
    text = (out / "README.md").read_text()
    section = text.split("## Group-sequential design: the looks", 1)[1].split("\n## ", 1)[0]
    assert "finished courses, final actors (arm / baseline)" in section
    rows = [ln for ln in section.splitlines() if ln.startswith("| hidden=256-256")]
    assert len(rows) == len(looks)
    for row in rows:  # every run is evaluated: the shares are the arms' own
        assert row.rstrip().endswith("| 0.25 / 0.75 |"), row
    assert "## Where each arm fails" in text and "## The walkers" not in text  # no GIF recorded
    assert "the fall evaluation (falls.csv)" not in text  # it has every run, and no other
    outcomes = pd.read_csv(out / "fall_outcomes.csv")
    final = outcomes[outcomes["actor"] == "final"].set_index("variant")
    assert final.loc[ARMS[0], "finished_rate"] == 0.75 and final.loc[ARMS[1], "finished_rate"] == 0.25
    assert _regenerates(out)


def test_a_look_whose_runs_are_not_all_evaluated_says_how_many_are(study, tmp_path):
    looks = json.loads((study / "meta.json").read_text())["sequential"]["looks"]
    out = tmp_path / "report"
    _write_falls(out, looks[0]["seeds"])  # only look 1's runs
    write_report(study, out, OPTIONS, render_figures=False)
    section = (out / "README.md").read_text().split("## Group-sequential design", 1)[1]
    rows = [ln for ln in section.split("\n## ", 1)[0].splitlines()
            if ln.startswith("| hidden=256-256")]
    n0, n1 = len(looks[0]["seeds"][ARMS[1]]), len(looks[1]["seeds"][ARMS[1]])
    assert rows[0].rstrip().endswith("| 0.25 / 0.75 |")
    assert f"0.25 ({n0} of {n1} runs)" in rows[1]
    # The fall tables pool look 1's runs alone: the warnings name the others.
    warnings = (out / "README.md").read_text().split("## Warnings", 1)[1].split("\n## ", 1)[0]
    last = looks[-1]["seeds"]
    unevaluated = [f"{arm}/s{seed}" for arm in last for seed in last[arm]
                   if seed not in looks[0]["seeds"][arm]]
    total = sum(len(s) for s in last.values())
    assert f"has no episodes of {len(unevaluated)} of {total} runs: " in warnings
    line = [ln for ln in warnings.splitlines() if "has no episodes of" in ln][0]
    assert all(name in line for name in unevaluated[:8])


def test_the_fall_warnings_name_a_run_missing_one_actor_and_a_run_the_study_lacks():
    def rows(variant, seed, actor):
        return {"variant": variant, "env": "E", "seed": seed, "actor": actor}
    episodes = pd.DataFrame([rows("a", 0, "best"), rows("a", 0, "final"), rows("a", 1, "best"),
                             rows("b", 0, "best"), rows("b", 0, "final"),
                             rows("b", 7, "final"), rows("a", 0, "best")])
    empty = pd.DataFrame()
    falls = Falls(episodes=episodes, courses=empty, meta={}, outcomes=empty, obstacles=empty,
                  by_run=empty)
    study = pd.DataFrame({"variant": ["a", "a", "b", "b", "c"], "env": ["E", "E", "E", "E", "F"],
                          "seed": [0, 1, 0, 2, 0]})
    assert coverage_warnings(falls, study) == [
        "the fall evaluation (falls.csv) has no episodes of 2 of 4 runs: a/E/s1 (its final actor), "
        "b/E/s2; its tables pool the runs it has (python -m algos.tools.falls with --reuse adds "
        "the others)",
        "the fall evaluation (falls.csv) has 1 run(s) this study does not: b/E/s7; its tables "
        "count them in the arm of the same name"]
    # An evaluation of the best actors alone lacks no final one.
    best_only = replace(falls, meta={"actors": ["best"]})
    assert coverage_warnings(best_only, study.iloc[:4])[0].startswith(
        "the fall evaluation (falls.csv) has no episodes of 1 of 4 runs: b/E/s2; ")
    assert coverage_warnings(falls, study.iloc[[0, 2]]) == [
        "the fall evaluation (falls.csv) has 2 run(s) this study does not: a/E/s1, b/E/s7; its "
        "tables count them in the arm of the same name"]


def test_a_report_without_falls_or_uneven_steps_has_neither_section(study, tmp_path):
    out = tmp_path / "plain"
    write_report(study, out, OPTIONS, render_figures=False)
    text = (out / "README.md").read_text()
    assert "finished courses" not in text and "## Where each arm fails" not in text
    assert "## At equal env steps" not in text
    assert not (out / "equal_steps.csv").exists() and not (out / "fall_outcomes.csv").exists()


def _regenerates(out: Path) -> bool:
    """README.md and the CSVs regenerate byte for byte (the figures were not drawn)."""
    problems = check_report(out / "tidy.csv", out, OPTIONS)
    assert [p for p in problems if not p.startswith("figures/")] == []
    return True


def _uneven(tidy: pd.DataFrame) -> pd.DataFrame:
    """The study's runs with each 256-256 run cut at half its steps, as an episode
    budget ends the runs of a walker that falls early."""
    cut = tidy["step"].max() // 2
    return tidy[(tidy["variant"] != ARMS[1]) | (tidy["step"] <= cut)]


def test_runs_ended_at_different_steps_are_compared_at_the_shortest(study, tmp_path):
    tidy = _uneven(pd.read_csv(study / "tidy.csv"))
    source = tmp_path / "uneven"
    shutil.copytree(study, source)
    tidy.to_csv(source / "tidy.csv", index=False)
    (source / "tidy.parquet").unlink()  # read before tidy.csv
    expected = equal_steps.equal_step_comparison(tidy, ARMS[0])
    pd.testing.assert_frame_equal(_equal_steps(tidy, ARMS[0]), expected)
    assert _equal_steps(pd.read_csv(study / "tidy.csv"), ARMS[0]).empty  # even: none
    out = tmp_path / "report"
    write_report(source, out, OPTIONS, render_figures=False)
    text = (out / "README.md").read_text()
    section = text.split("## At equal env steps", 1)[1].split("\n## ", 1)[0]
    (row,) = [ln for ln in section.splitlines() if ln.startswith(f"| {ARMS[1]}")]
    r = expected.iloc[0]
    assert f"| {int(r['at_step']):,} |" in row and f"{r['n_variant']} / {r['n_baseline']}" in row
    assert pd.read_csv(out / "equal_steps.csv")["at_step"].tolist() == [r["at_step"]]
    assert _regenerates(out)


def test_a_discussion_written_beside_the_report_is_its_own_section(study, tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    (out / "discussion.md").write_text("The weaker clone term reads as the clone term's weight.\n")
    write_report(study, out, OPTIONS, render_figures=False)
    text = (out / "README.md").read_text()
    section = text.split("## What the arms say", 1)[1].split("\n## ", 1)[0]
    assert "The weaker clone term reads as the clone term's weight." in section
    assert "`discussion.md`" in text.split("\n## ", 1)[0]  # an input the report names
    assert _regenerates(out)
    (out / "discussion.md").unlink()
    write_report(study, out, OPTIONS, render_figures=False)
    assert "## What the arms say" not in (out / "README.md").read_text()
