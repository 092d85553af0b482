"""python -m ablations.progress: one row per planned run of an experiment still running."""

import json
import subprocess
import sys

from ablations.progress import run_rows
from tests.test_ablations_snapshot import ROOT, _experiment


def test_each_planned_run_has_its_status_and_numbers_so_far(tmp_path):
    rows = {row[0]: row for row in run_rows(_experiment(tmp_path))}
    assert list(rows) == ["td3/Pendulum-v1/s0", "td3/Pendulum-v1/s1", "td3-bc/Pendulum-v1/s0",
                          "td3-bc/Pendulum-v1/s1"]
    # finished: its actor.pt; its logs: evaluations -1200.5 and -900.25, episodes -1300, -1250
    assert rows["td3/Pendulum-v1/s0"] == ("td3/Pendulum-v1/s0", "finished", "1,000", "2",
                                          "-900.2", "-900.2", "-1275.0")
    # still training: its half-written last lines are not read
    assert rows["td3/Pendulum-v1/s1"][1:4] == ("unfinished", "1,000", "2")
    assert rows["td3-bc/Pendulum-v1/s0"][1] == "error"
    assert rows["td3-bc/Pendulum-v1/s1"] == ("td3-bc/Pendulum-v1/s1", "pending", "", "", "", "", "")


def test_the_page_and_its_one_line_errors(tmp_path):
    exp = _experiment(tmp_path)
    before = sorted(p.relative_to(exp) for p in exp.rglob("*"))
    out = tmp_path / "page" / "README.md"
    done = subprocess.run([sys.executable, "-m", "ablations.progress", str(exp), "--out", str(out),
                           "--title", "Pendulum in progress"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert text.startswith("# Pendulum in progress\n") and "Nothing here is a result yet" in text
    assert "| td3-bc/Pendulum-v1/s1 | pending |" in text
    assert sorted(p.relative_to(exp) for p in exp.rglob("*")) == before  # nothing changed
    bad = subprocess.run([sys.executable, "-m", "ablations.progress", str(tmp_path / "nope"),
                          "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_the_page_can_show_a_study_s_plan(tmp_path):
    from ablations.progress import page

    text = page([_experiment(tmp_path)], "with its plan",
                "components --budget smoke --envs Pendulum-v1 --variants td3")
    assert "`python -m ablations run components --budget smoke --envs Pendulum-v1 " in text
    assert "td3/Pendulum-v1/s1: steps=3000" in text


def test_a_run_taken_from_earlier_results_is_reused_not_pending(tmp_path):
    exp = _experiment(tmp_path)
    meta = exp / "meta.json"
    record = json.loads(meta.read_text()) if meta.is_file() else {}
    record["reused"] = [{"trial": "td3-bc/Pendulum-v1/s1", "source": "reports/smoke",
                         "trial_id": "ab123_00003"}]
    meta.write_text(json.dumps(record))
    rows = {row[0]: row for row in run_rows(exp)}
    assert rows["td3-bc/Pendulum-v1/s1"][1] == "reused from reports/smoke (trial ab123_00003)"
    assert rows["td3/Pendulum-v1/s1"][1] == "unfinished"


def test_the_page_can_show_the_fall_evaluation_so_far(tmp_path):
    from tests.test_report_walker_study import ARMS, FINISHED, _write_falls

    exp = _experiment(tmp_path)
    falls = tmp_path / "falls"
    _write_falls(falls, {arm: [0, 1] for arm in ARMS})
    out = tmp_path / "page.md"
    done = subprocess.run([sys.executable, "-m", "ablations.progress", str(exp), "--out", str(out),
                           "--falls", str(falls)], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    text = out.read_text().split("## The fall evaluation so far", 1)[1]
    for arm in ARMS:  # 2 runs x 4 courses: the final actors finish FINISHED[arm] of each 4
        k = 2 * FINISHED[arm]
        assert f"| {arm} | final | 2 | 8 | {k} ({k / 8:.2f}) | {8 - k} ({(8 - k) / 8:.2f}) |" in text
    bad = subprocess.run([sys.executable, "-m", "ablations.progress", str(exp), "--out", str(out),
                          "--falls", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "--falls" in bad.stderr and len(bad.stderr.splitlines()) == 1
