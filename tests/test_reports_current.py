"""Every committed report equals a fresh regeneration from its committed tidy table.

Each report's README names the command that made it (``python -m analysis report TIDY
--out DIR [options]``, or ``python -m analysis walker ...`` for a walker report); the
matching check command (``check``, ``walker-check``) with the same arguments regenerates
it into a temporary folder and compares README.md and the CSVs byte for byte.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from analysis.writing.report_kind import regenerate_args

ROOT = Path(__file__).resolve().parents[1]


def check_command(readme_text: str) -> list[str] | None:
    return regenerate_args(readme_text, check=True)


def report_commands():
    found = []
    for readme in sorted((ROOT / "reports").glob("*/README.md")):
        args = check_command(readme.read_text())
        if args:
            found.append(pytest.param(args, id=readme.parent.name))
    return found


def test_reports_are_found():
    assert report_commands(), "no report with a regenerate command under reports/"


def test_both_kinds_of_regenerate_line_are_recognised():
    walker = (
        "Regenerate:\n\n```\npython -m analysis walker reports/walker/tidy.csv --out reports/walker\n"
        "```\n\nCheck: `python -m analysis walker-check reports/walker/tidy.csv --out reports/walker`\n"
    )
    assert check_command(walker) == ["walker-check", "reports/walker/tidy.csv", "--out", "reports/walker"]
    report = "```\npython -m analysis report reports/x/tidy.csv --out reports/x --at-step 300000\n```\n"
    assert check_command(report) == [
        "check", "reports/x/tidy.csv", "--out", "reports/x", "--at-step", "300000"
    ]
    assert check_command("Check: `python -m analysis walker-check a --out b`\n") is None


@pytest.mark.slow  # minutes in all (make check-reports runs them alone)
@pytest.mark.parametrize("args", report_commands())
def test_committed_report_regenerates_identically(args):
    proc = subprocess.run([sys.executable, "-m", "analysis", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_readme_numbers_are_generated_from_the_reports():
    proc = subprocess.run([sys.executable, "-m", "analysis", "readme", "--check"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_repeated_runs_in_three_committed_studies_agree_exactly():
    """Three committed studies ran td3-fork-bc with its defaults on seeds 0-2 as separate
    trials: the failure-replay baseline (failure_replay=on), the schedule baseline
    (update_schedule=step), both 100k steps, and the components variant td3-fork-bc (150k
    steps, at other commits). Training is seeded end to end and the step budget changes
    nothing before it ends, so every evaluation up to 100k must match; the schedule report's
    note says so."""
    import pandas as pd

    reports = ROOT / "reports"
    keys = ["env", "seed", "step"]
    columns = ["eval_return_mean", "eval_return_std", "episode"]

    def runs(study, variant):
        tidy = pd.read_csv(reports / study / "tidy.csv")
        return tidy[tidy["variant"] == variant][keys + columns]

    replay = runs("failure-replay", "failure_replay=on")
    assert len(replay) > 0
    for study, variant in (("schedule", "update_schedule=step"), ("components", "td3-fork-bc")):
        other = runs(study, variant)
        other = other[other["step"] <= replay["step"].max()]
        joined = replay.merge(other, on=keys, suffixes=("", "_other"), validate="1:1")
        assert len(joined) == len(replay) == len(other), study
        for column in columns:
            assert (joined[column] == joined[f"{column}_other"]).all(), (study, column)
