"""python -m ablations keep: finished runs that no report holds yet are exported beside the
reports, found there by --reuse, and dropped once a report holds them."""

import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd

from ablations.keep import keep
from ablations.reuse import find_sources, match, reuse
from ablations.studies import plan
from tests.test_ablations_snapshot import _experiment

ROOT = Path(__file__).resolve().parents[1]


def _runs(tmp_path: Path) -> Path:
    """RUNS/look/components: td3 s0 finished, td3 s1 training, td3-bc s0 diverged."""
    runs = tmp_path / "runs"
    (runs / "look").mkdir(parents=True)
    shutil.move(_experiment(tmp_path), runs / "look" / "components")
    return runs


def _kept_trials(out: Path) -> dict[str, set[str]]:
    return {str(p.parent.relative_to(out)): set(pd.read_csv(p)["trial_id"])
            for p in out.rglob("tidy.csv")}


def test_a_finished_run_is_kept_until_a_report_holds_it(tmp_path):
    runs, reports = _runs(tmp_path), tmp_path / "reports"
    out = reports / "pending-runs"
    reports.mkdir()
    kept = keep(runs, out, reports, "python -m ablations keep runs --out reports/pending-runs")
    assert [(str(k.folder), k.unreported) for k in kept] == [
        ("look/components/ab123", ("td3/Pendulum-v1/s0",))]  # not the unfinished or diverged
    folder = out / "look" / "components" / "ab123"
    assert sorted(p.name for p in folder.iterdir()) == [
        "configs.json", "episodes.csv", "meta.json", "tidy.csv", "trials.csv"]  # no parquet
    readme = (out / "README.md").read_text()
    assert "| `look/components/ab123` | components | td3/Pendulum-v1/s0 |" in readme
    assert "python -m ablations keep runs --out reports/pending-runs" in readme

    # --reuse reports finds it: the run is not trained again on a new machine
    p = plan("components", "smoke", envs=["Pendulum-v1"], seeds=2, variants=["td3", "td3-bc"])
    assert not [d for d in out.rglob("*") if d.name.startswith("tmp")]  # no export left over
    assert {k: c.trial_id for k, c in match(p, find_sources([reports])).items()} == {
        "td3/Pendulum-v1/s0": "ab123_00000"}
    # ... but the experiment itself, resumed on this machine, has its run: it never takes
    # the kept copy of its own trial for an earlier result
    assert reuse(p, [reports], exclude=runs / "look" / "components") == []

    # the machine is lost: the kept folder stays while its run is in no report, and a new
    # experiment that has not started its first session yet (no meta.json) adds nothing
    identity = (runs / "look" / "components" / "ablation.json").read_text()
    shutil.rmtree(runs / "look")
    (runs / "look" / "components").mkdir(parents=True)
    (runs / "look" / "components" / "ablation.json").write_text(identity)
    lines = []
    keep(runs, out, reports, "", echo=lines.append)
    assert lines == [f"skipped {runs / 'look' / 'components'}: no meta.json in "
                     f"{runs / 'look' / 'components'}: the run has not started its first session"]
    assert _kept_trials(out) == {"look/components/ab123": {"ab123_00000", "ab123_00001",
                                                           "ab123_00002"}}

    # a report now holds the run (a reused run keeps its trial id, env and seed): dropped
    tidy = pd.read_csv(folder / "tidy.csv")
    report = tidy[tidy["trial_id"] == "ab123_00000"].assign(variant="init=xavier")
    (reports / "study").mkdir()
    report.to_csv(reports / "study" / "tidy.csv", index=False)
    assert keep(runs, out, reports, "") == []
    assert not (out / "look").exists()
    assert "Every finished run is in a report." in (out / "README.md").read_text()


def test_a_resumed_experiment_replaces_its_folder_and_a_new_one_adds_one(tmp_path):
    runs, reports = _runs(tmp_path), tmp_path / "reports"
    reports.mkdir()
    out = tmp_path / "kept"
    keep(runs, out, reports, "")
    meta = out / "look" / "components" / "ab123" / "meta.json"
    before = meta.read_bytes()
    keep(runs, out, reports, "again")
    assert meta.read_bytes() == before  # nothing new: the folder is left as it was
    run = runs / "look" / "components" / "runs" / "td3_Pendulum-v1_s1_ab123_00001"
    # td3 s1 trains on (its half-written line completes, an episode ends): its rows grow,
    # but no run finished, so the kept copy is not rewritten
    with open(run / "progress.csv", "a") as f:
        f.write(",7.0,-700.0,20.0\n")
    with open(run / "episodes.csv", "a") as f:
        f.write(".5,200,0,1\n4,800,-10.0,200,0,1\n")
    keep(runs, out, reports, "later")
    assert meta.read_bytes() == before
    tidy = pd.read_csv(out / "look" / "components" / "ab123" / "tidy.csv")
    assert (tidy["trial_id"] == "ab123_00001").sum() == 2  # as the first export wrote it
    (run / "actor.pt").write_bytes(b"")  # the resumed experiment finished td3 s1 too
    kept = keep(runs, out, reports, "")
    assert [k.unreported for k in kept] == [("td3/Pendulum-v1/s0", "td3/Pendulum-v1/s1")]

    # the same place, a new experiment (another machine, say): Tune's new trial ids
    other = tmp_path / "other"
    shutil.move(runs / "look" / "components", other)
    for folder in sorted(other.rglob("*ab123_*"), reverse=True):
        folder.rename(folder.with_name(folder.name.replace("ab123", "cd456")))
    shutil.move(other, runs / "look" / "components")
    kept = keep(runs, out, reports, "")
    assert sorted(str(k.folder) for k in kept) == ["look/components/ab123",
                                                   "look/components/cd456"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ablations", "keep", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_the_command_line_and_its_refusals(tmp_path):
    runs, reports = _runs(tmp_path), tmp_path / "reports"
    reports.mkdir()
    out = tmp_path / "kept"
    proc = _cli(str(runs), "--out", str(out), "--reports", str(reports))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == (f"kept 1 finished run(s) not yet in a report, in 1 folder(s) "
                                   f"of {out} (listed in {out / 'README.md'})")
    refusals = {
        (str(tmp_path / "none"), str(reports)):
            f"RUNS {tmp_path / 'none'} is not a folder (give the --out of python -m ablations "
            "run, e.g. ../runs/sequential)",
        (str(reports), str(reports)):
            f"RUNS {reports} holds no experiment of python -m ablations run (no ablation.json "
            "below it)",
        (str(runs), str(tmp_path / "nope")):
            f"--reports {tmp_path / 'nope'} is not a folder (the committed reports: reports)",
    }
    for (given_runs, given_reports), message in refusals.items():
        proc = _cli(given_runs, "--out", str(tmp_path / "fresh"), "--reports", given_reports)
        assert (proc.returncode, proc.stderr.strip()) == (2, f"error: {message}")
        assert not (tmp_path / "fresh").exists()  # refused before anything is written
