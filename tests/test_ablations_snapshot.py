"""python -m ablations export: a study's tables from its run folders while it still runs (no
Ray), on a synthetic experiment folder laid out as ``ablations run`` lays it out."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ablations.snapshot import export_experiment
from ablations.studies import PlanError, plan
from algos.schema import run_dirname
from analysis.numbers.load import load_study

ROOT = Path(__file__).resolve().parents[1]
PROGRESS = ("step,episode,eval_return_mean,eval_return_std,train_return_mean_100,wall_time_s\n"
            "0,0,-1200.5,10.0,,1.0\n1000,5,-900.25,8.0,-1100.0,20.0\n")
EPISODES = ("episode,step,return,length,fell,stored\n1,200,-1300.0,200,0,1\n"
            "2,400,-1250.0,200,0,1\n")


def _experiment(tmp_path: Path) -> Path:
    """td3 seeds 0-1 and td3-bc seeds 0-1 on Pendulum: td3 s0 finished, td3 s1 training (its
    logs end in a line being written), td3-bc s0 diverged, td3-bc s1 not started."""
    p = plan("components", "smoke", envs=["Pendulum-v1"], seeds=2, variants=["td3", "td3-bc"])
    exp = tmp_path / "components"
    exp.mkdir()
    (exp / "ablation.json").write_text(json.dumps(p.identity()))
    (exp / "meta.json").write_text(json.dumps({
        "schema_version": 1, "study": "components", "budget": "smoke", "seeds": [0, 1],
        "envs": ["Pendulum-v1"], "variants": ["td3", "td3-bc"], "steps": 3000,
        "finished": None, "wall_time_s": 0, "command": "python -m ablations run components"}))
    for i, (variant, seed) in enumerate([("td3", 0), ("td3", 1), ("td3-bc", 0)]):
        name = f"{variant}_Pendulum-v1_s{seed}_ab123_{i:05d}"
        run = exp / "runs" / name
        run.mkdir(parents=True)
        cfg = p.trial_config(variant, "Pendulum-v1", seed)
        (run / "config.json").write_text(cfg.to_json())
        (run / "attempts.jsonl").write_text('{"resumed_from_step": null}\n'
                                            + ('{"resumed_from_step": 1000}\n' if seed else ""))
        partial = "2000,9,-8" if (variant, seed) == ("td3", 1) else ""
        (run / "progress.csv").write_text(PROGRESS + partial)
        (run / "episodes.csv").write_text(EPISODES + ("3,600,-12" if partial else ""))
        (exp / name / "checkpoint_000001").mkdir(parents=True)
    (exp / "runs" / "td3_Pendulum-v1_s0_ab123_00000" / "actor.pt").write_bytes(b"")
    (exp / "td3-bc_Pendulum-v1_s0_ab123_00002" / "checkpoint_000001" / "diverged.json").write_text(
        '{"message": "critic_loss became nan"}\n')
    return exp


def test_the_tables_of_a_study_still_running(tmp_path):
    exp = _experiment(tmp_path)
    before = sorted(p.relative_to(exp) for p in exp.rglob("*"))
    out, meta = export_experiment(exp, tmp_path / "out", "python -m ablations export x")
    assert sorted(p.relative_to(exp) for p in exp.rglob("*")) == before  # nothing changed
    tidy = pd.read_csv(out / "tidy.csv")
    # every complete line of each run, none of the half-written one
    assert tidy.groupby(["variant", "seed"]).size().to_dict() == {
        ("td3", 0): 2, ("td3", 1): 2, ("td3-bc", 0): 2}
    assert tidy.groupby(["variant", "seed"])["status"].first().to_dict() == {
        ("td3", 0): "finished", ("td3", 1): "unfinished", ("td3-bc", 0): "error"}
    assert set(tidy["trial_id"]) == {"ab123_00000", "ab123_00001", "ab123_00002"}
    assert list(tidy.columns[:8]) == ["study", "variant", "env", "seed", "step", "episode",
                                      "eval_return_mean", "eval_return_std"]
    assert {"fork", "bc", "warmup_steps"} <= set(tidy.columns)
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 6
    trials = pd.read_csv(out / "trials.csv", dtype={"last_step": "Int64", "restored_from_steps": str})
    assert list(trials["status"]) == ["finished", "unfinished", "error", "pending"]
    assert trials["last_step"].tolist()[:3] == [1000, 1000, 1000] and pd.isna(trials["last_step"][3])
    assert trials["restored_from_steps"].fillna("").tolist() == ["", "1000", "", ""]
    assert (out / "trials.csv").read_text().splitlines()[1].split(",")[5] == "1000"  # no "1000.0"
    assert meta["trial_status"] == {"finished": 1, "error": 1, "unfinished": 1, "pending": 1}
    assert meta["finished"] is None and meta["wall_time_s"] is None
    assert meta["exported"]["from"] == str(exp)
    assert json.loads((out / "meta.json").read_text())["exported"] == meta["exported"]
    study = load_study(out)  # the analysis reads it as a study
    assert len(study.tidy) == 6 and study.episodes is not None


def test_an_experiment_with_no_run_folder_yet(tmp_path):
    """A look whose every run was reused, or a run that has not started a trial: all pending."""
    exp = _experiment(tmp_path)
    shutil.rmtree(exp / "runs")
    out, meta = export_experiment(exp, tmp_path / "out", "")
    assert meta["trial_status"] == {"finished": 0, "error": 0, "unfinished": 0, "pending": 4}
    assert pd.read_csv(out / "trials.csv")["status"].tolist() == ["pending"] * 4
    assert pd.read_csv(out / "tidy.csv").empty


def test_the_variants_of_a_one_factor_study_are_told_apart(tmp_path):
    """hidden=400-300 and hidden=256-256 share the preset td3-fork-bc, the only variant a
    run's config.json names: the run folder's name (the study's variant) tells them apart."""
    p = plan("hidden", "smoke", envs=["Pendulum-v1"], seeds=1)
    exp = tmp_path / "hidden"
    exp.mkdir()
    (exp / "ablation.json").write_text(json.dumps(p.identity()))
    (exp / "meta.json").write_text(json.dumps({"schema_version": 1, "study": "hidden",
                                               "finished": None}))
    for i, t in enumerate(p.trials):
        run = exp / "runs" / f"{run_dirname(t.variant, t.env, t.seed)}_ab123_{i:05d}"
        run.mkdir(parents=True)
        (run / "config.json").write_text(t.config.to_json())
        (run / "progress.csv").write_text(PROGRESS)
    assert [t.variant for t in p.trials] == ["hidden=400-300", "hidden=256-256"]
    assert {json.loads(c.read_text())["variant"] for c in exp.rglob("config.json")} == {
        "td3-fork-bc"}
    out, _ = export_experiment(exp, tmp_path / "out", "")
    tidy = pd.read_csv(out / "tidy.csv")
    assert tidy.groupby("variant")["hidden"].first().to_dict() == {
        "hidden=256-256": "256-256", "hidden=400-300": "400-300"}
    stray = exp / "runs" / "hidden_64-64_Pendulum-v1_s0_ab123_00002"
    stray.mkdir()
    (stray / "config.json").write_text(p.trials[0].config.to_json())
    with pytest.raises(PlanError, match="run folder hidden_64-64_Pendulum-v1_s0_ab123_00002 is "
                                        "no trial of the experiment's grid"):
        export_experiment(exp, tmp_path / "again", "")


def test_refusals(tmp_path):
    with pytest.raises(PlanError, match="no experiment folder"):
        export_experiment(tmp_path / "nothing", tmp_path / "out", "")
    (tmp_path / "plain").mkdir()
    with pytest.raises(PlanError, match="no ablation.json"):
        export_experiment(tmp_path / "plain", tmp_path / "out", "")
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "ablation.json").write_text('{"study": "components"}')
    with pytest.raises(PlanError, match="ablation.json lacks budget, envs, seeds, variants: not an"):
        export_experiment(tmp_path / "bare", tmp_path / "out", "")
    exp = _experiment(tmp_path)
    with pytest.raises(PlanError, match="is the experiment itself"):
        export_experiment(exp, exp, "")
    second = exp / "runs" / "td3_Pendulum-v1_s0_ab123_00009"
    second.mkdir()
    (second / "config.json").write_text((exp / "runs" / "td3_Pendulum-v1_s0_ab123_00000"
                                         / "config.json").read_text())
    with pytest.raises(PlanError, match="two run folders hold td3/Pendulum-v1/s0"):
        export_experiment(exp, tmp_path / "out", "")
    assert not (tmp_path / "out").exists()


def test_the_command_line(tmp_path):
    exp = _experiment(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "ablations", "export", str(exp), "--out",
                           str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "1 finished, 1 error, 1 unfinished, 1 pending" in proc.stdout
    meta = json.loads((tmp_path / "out" / "meta.json").read_text())
    assert meta["exported"]["command"] == f"python -m ablations export {exp} --out {tmp_path / 'out'}"
    proc = subprocess.run([sys.executable, "-m", "ablations", "export", str(tmp_path / "out"),
                           "--out", str(tmp_path / "again")], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"error: {tmp_path / 'out'} is not an experiment of python -m "
                                   "ablations run (no ablation.json); give OUT/<study> of a run")
