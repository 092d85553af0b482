"""End-to-end tests of the Ray Tune runner on tiny Pendulum-v1 runs (each trial: seconds).

Kept few and small for a 2-core machine: one local Ray instance shared by the in-process
tests (the session fixture below), and two tests that drive the CLI in a subprocess (a
killed driver and its resume; an existing ``ray start`` cluster), each with its own Ray.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ablations.checkpoints import COMPLETE_FILE
from ablations.studies import plan

from .tensorboard_events import scalars

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
ENV = "Pendulum-v1"
# Tiny runs: 600 steps, an evaluation (1 episode of <= 100 steps) and checkpoint every 200.
TINY = {"steps": 600, "eval_every": 200, "checkpoint_every": 200, "warmup": 100,
        "eval_episodes": 1, "hidden": (32, 32), "system_hidden": (32, 32),
        "reward_hidden": (32, 32), "batch_size": 32, "max_episode_steps": 100}
TINY_CLI = [f"--set={k}={'-'.join(map(str, v)) if isinstance(v, tuple) else v}"
            for k, v in TINY.items() if k != "steps"]
PROGRESS = ["step", "episode", "eval_return_mean", "eval_return_std", "train_return_mean_100",
            "critic_loss", "actor_loss", "system_loss", "reward_loss", "td3_term", "fork_term",
            "bc_term", "bc_lambda", "bc_filter_frac", "fork_weight", "fork_active_frac", "replay_size",
            "episodes_discarded", "steps_per_sec", "wall_time_s"]


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance for the in-process tests of this module."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=True,
             logging_level="WARNING")
    yield
    ray.shutdown()


def _run(tmp_path, p, **kwargs):
    from ablations.tune import run

    return run(p, out=tmp_path / "results", verbose=0, command="pytest", **kwargs)


def _tiny_plan(variants, seeds, **overrides):
    return plan("components", "smoke", envs=[ENV], seeds=seeds, variants=variants,
                overrides={**TINY, **overrides})


def _attempts(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines()]


def test_smoke_grid_end_to_end(ray_local, tmp_path):
    p = _tiny_plan(["td3", "td3-bc"], seeds=2)
    outcome = _run(tmp_path, p)
    assert outcome.exit_code == 0, outcome.messages
    out = tmp_path / "results" / "components"
    tidy = pd.read_csv(out / "tidy.csv")
    assert list(tidy.columns) == [
        "study", "variant", "env", "seed", "step", "episode", "eval_return_mean",
        "eval_return_std", "fork", "bc", "warmup_steps", "trial_id", "status",
        *PROGRESS[4:], "cpu", "torch", "commit"]
    assert len(tidy) == 2 * 1 * 2 * 4  # variants x envs x seeds x evaluations (0..600 by 200)
    runs = tidy.groupby(["variant", "env", "seed"])["step"].apply(list).to_dict()
    assert runs == {(v, ENV, s): [0, 200, 400, 600] for v in ("td3", "td3-bc") for s in (0, 1)}
    assert tidy.groupby("variant")[["fork", "bc"]].first().to_dict("index") == {
        "td3": {"fork": False, "bc": False}, "td3-bc": {"fork": False, "bc": True}}
    assert tidy["study"].unique().tolist() == ["components"]
    assert (tidy["status"] == "finished").all() and tidy["trial_id"].nunique() == 4
    assert tidy["eval_return_mean"].notna().all()
    parquet = pd.read_parquet(out / "tidy.parquet")
    assert len(parquet) == len(tidy) and list(parquet.columns) == list(tidy.columns)

    episodes = pd.read_csv(out / "episodes.csv")
    assert {"study", "variant", "env", "seed", "trial_id", "episode", "return"} <= set(episodes)
    assert episodes.groupby(["variant", "seed"]).size().min() >= 5  # 100-step episodes
    meta = json.loads((out / "meta.json").read_text())
    assert meta["study"] == "components" and meta["budget"] == "smoke"
    assert meta["variants"] == ["td3", "td3-bc"] and meta["factors"] == ["fork", "bc"]
    assert meta["seeds"] == [0, 1] and meta["envs"] == [ENV] and meta["trials"] == 4
    assert meta["steps"] == 600 and meta["episodes"] is None and meta["command"] == "pytest"
    assert meta["steps_by_env"] == {ENV: 600}
    assert {"cpu", "cores", "platform", "python", "torch", "ray"} <= set(meta["machine"])
    assert {"started", "finished", "wall_time_s", "warmup_note"} <= set(meta)
    for run_dir in (out / "runs").iterdir():  # train()'s own files, one start each
        assert {"config.json", "progress.csv", "episodes.csv", "best_actor.pt",
                "actor.pt"} <= {f.name for f in run_dir.iterdir()}
        assert len(_attempts(run_dir)) == 1
        # Tune's own logs of the trial: each report at the env step and episode count of
        # its evaluation (the last evaluation, on the last step, is reported again with the
        # final checkpoint), and Tune's TensorBoard events against env steps
        progress = pd.read_csv(run_dir / "progress.csv")
        results = [json.loads(line) for line in
                   (out / run_dir.name / "result.json").read_text().splitlines()]
        reported = [(r["timesteps_total"], r["episodes_total"]) for r in results]
        evaluations = list(zip(progress["step"], progress["episode"]))
        assert reported == evaluations + evaluations[-1:]
        events = scalars(out / run_dir.name)["ray/tune/eval_return_mean"]
        assert [step for step, _ in events] == [1, 200, 400, 600, 600]  # 0 falls back to 1


def test_killed_worker_resumes_from_its_checkpoint_and_a_diverging_trial_errors(
        ray_local, tmp_path):
    p = _tiny_plan(["td3"], seeds=2)
    # seed 1 diverges (a huge learning rate makes the critic loss NaN at the first update)
    trials = tuple(dataclasses.replace(t, config=dataclasses.replace(t.config, lr=1e30))
                   if t.seed == 1 else t for t in p.trials)
    p = dataclasses.replace(p, trials=trials)
    sentinel = tmp_path / "crashed"
    outcome = _run(tmp_path, p, crash_once=f"{sentinel}@td3/{ENV}/s0")
    assert sentinel.exists(), "the crash hook never fired"

    by_seed = {r.seed: r for r in outcome.trials}
    ok, diverged = by_seed[0], by_seed[1]
    assert ok.status == "finished"
    assert ok.attempts == 2 and ok.restored_from and ok.restored_from[0] > 0
    assert ok.progress["step"].tolist() == [0, 200, 400, 600]

    assert diverged.status == "error"
    assert "diverged" in diverged.error_line and "nan" in diverged.error_line.lower()
    assert diverged.attempts == 1, "a diverged trial must not be trained again"
    assert outcome.exit_code == 1
    assert [m for m in outcome.messages if m.startswith("error: trial")] == [
        f"error: trial td3/{ENV}/s1: {diverged.error_line}"]

    tidy = pd.read_csv(tmp_path / "results" / "components" / "tidy.csv")
    assert tidy[tidy["seed"] == 0]["step"].tolist() == [0, 200, 400, 600]
    assert set(tidy[tidy["seed"] == 1]["status"]) == {"error"}  # what it logged before


def test_a_worker_killed_after_a_checkpoint_due_inside_an_episode_resumes_exactly(
        ray_local, tmp_path):
    """150-step episodes, checkpoints due every 200 steps: each is written at the next
    episode end (300, 450, 600, ...). The worker killed right after the first one after
    step 0, its retry goes on as the uninterrupted run, row for row."""
    from algos.config import TD3Config
    from algos.loop import train

    p = _tiny_plan(["td3"], seeds=1, max_episode_steps=150, steps=900)
    sentinel = tmp_path / "crashed"
    outcome = _run(tmp_path, p, crash_once=f"{sentinel}@td3/{ENV}/s0")
    # the row of step 200 went to Tune with the checkpoint due then, written at step 300
    assert outcome.exit_code == 0 and sentinel.read_text().split()[1] == "200"
    (trial,) = outcome.trials
    assert trial.attempts == 2 and trial.restored_from == [300]
    whole = tmp_path / "whole"
    train(TD3Config.from_dict({**p.trials[0].config.to_dict(), "torch_threads": 1}), whole,
          show_progress=False)
    (run_dir,) = (tmp_path / "results" / "components" / "runs").iterdir()
    pd.testing.assert_frame_equal(pd.read_csv(run_dir / "episodes.csv"),
                                  pd.read_csv(whole / "episodes.csv"))
    timing = ["steps_per_sec", "wall_time_s"]
    pd.testing.assert_frame_equal(pd.read_csv(run_dir / "progress.csv").drop(columns=timing),
                                  pd.read_csv(whole / "progress.csv").drop(columns=timing))


# ---- the CLI in a subprocess -------------------------------------------------------------


def _session_pids(sid: int) -> list[int]:
    out = subprocess.run(["ps", "-s", str(sid), "-o", "pid=,stat="], capture_output=True,
                         text=True).stdout
    return [int(pid) for pid, stat in (line.split() for line in out.splitlines())
            if not stat.startswith("Z")]


def _kill_session(sid: int, sig=signal.SIGKILL) -> None:
    """Signal every live process of the session we started (by pid, nothing else)."""
    for pid in _session_pids(sid):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def _tune_statuses(exp: Path) -> dict[str, str]:
    """{trial folder: status} from Tune's latest experiment snapshot ({} if unreadable)."""
    files = sorted(glob.glob(str(exp / "experiment_state-*.json")))
    try:
        state = json.loads(Path(files[-1]).read_text())
        trials = [json.loads(t) for t, _ in state["trial_data"]]
        return {t["custom_dirname"]: t["status"] for t in trials}
    except (IndexError, OSError, ValueError, KeyError):
        return {}


def test_cli_resumes_after_the_driver_is_killed(tmp_path):
    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "ablations", "run", "components", "--budget", "smoke",
           "--envs", ENV, "--seeds", "2", "--variants", "td3", "td3-bc", "--steps", "1600",
           *TINY_CLI, "--out", str(out), "--max-concurrent", "2"]
    exp = out / "components"
    # Tune snapshots the experiment every ~10 s by default; every second here, so that the
    # snapshot this test reads (and the killed driver leaves behind) is current.
    env = {**os.environ, "TUNE_GLOBAL_CHECKPOINT_S": "1"}
    log = open(tmp_path / "first.log", "w")
    first = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
    finished: list[str] = []
    mid_run: list[str] = []
    try:
        deadline = time.monotonic() + 240
        while first.poll() is None and time.monotonic() < deadline:
            statuses = _tune_statuses(exp)
            done = [k for k, v in statuses.items() if v == "TERMINATED"]
            running = [k for k, v in statuses.items() if v == "RUNNING" and any(
                c.name != "checkpoint_000000" and (c / COMPLETE_FILE).exists()
                for c in (exp / k).glob("checkpoint_*"))]
            if done and running:
                mid_run = running
                finished = done
                _kill_session(first.pid)  # the driver, its Ray instance and the workers
                break
            time.sleep(0.2)
        first.wait(timeout=60)
    finally:
        _kill_session(first.pid)
        log.close()
    first_log = (tmp_path / "first.log").read_text()
    assert finished, f"never saw a finished and a running trial:\n{first_log[-3000:]}"
    assert first.returncode == -signal.SIGKILL

    runs = exp / "runs"
    before = {d.name: (d / "progress.csv").read_bytes() for d in runs.iterdir()
              if (d / "progress.csv").exists()}
    second = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True,
                            timeout=300)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert "resuming" in second.stdout

    tidy = pd.read_csv(exp / "tidy.csv")
    assert len(tidy) == 4 * 9  # 4 trials x evaluations at 0, 200, ..., 1600
    assert not tidy.duplicated(["trial_id", "step"]).any()
    assert tidy.groupby("trial_id")["step"].apply(list).map(
        lambda s: s == list(range(0, 1601, 200))).all()
    assert tidy["trial_id"].nunique() == 4
    for name in finished:  # finished before the kill: not run again
        assert len(_attempts(runs / name)) == 1
        assert (runs / name / "progress.csv").read_bytes() == before[name]
    for name in mid_run:  # running with a checkpoint after step 0: continued from it
        attempts = _attempts(runs / name)
        assert len(attempts) == 2 and attempts[1]["resumed_from_step"] > 0, attempts
    meta = json.loads((exp / "meta.json").read_text())
    assert meta["trials"] == 4 and meta["finished"]
    assert [bool(x["finished"]) for x in meta["sessions"]] == [False, True]  # killed, resumed
    for d in runs.iterdir():  # train()'s own log has each evaluation exactly once
        steps = pd.read_csv(d / "progress.csv")["step"]
        assert not steps.duplicated().any()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_runs_on_an_existing_cluster(tmp_path):
    port = _free_port()
    ray_bin = str(Path(sys.executable).with_name("ray"))
    log_path = tmp_path / "head.log"
    with open(log_path, "w") as log:
        head = subprocess.Popen(
            [ray_bin, "start", "--head", f"--port={port}", "--num-cpus=2",
             "--include-dashboard=false", "--disable-usage-stats", "--block"],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while "block forever" not in log_path.read_text():
            assert head.poll() is None and time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.2)
        address = f"127.0.0.1:{port}"
        env = {**os.environ, "RAY_ADDRESS": address}
        out = tmp_path / "results"
        res = subprocess.run(
            [sys.executable, "-m", "ablations", "run", "components", "--budget", "smoke",
             "--envs", ENV, "--seeds", "1", "--variants", "td3", "--steps", "400", *TINY_CLI,
             "--out", str(out)],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        assert f"Ray: joined the cluster at {address} (RAY_ADDRESS; its GCS at " in res.stdout
        assert "): 1 node, 2 CPUs\n" in res.stdout, res.stdout[-3000:]
        meta = json.loads((out / "components" / "meta.json").read_text())
        assert meta["ray_address"] == address and meta["cluster"]["CPU"] == 2
        (run_dir,) = (out / "components" / "runs").iterdir()
        (attempt,) = _attempts(run_dir)
        assert attempt["ray_gcs"].endswith(f":{port}")  # the trial ran on that cluster
        assert len(pd.read_csv(out / "components" / "tidy.csv")) == 3
    finally:
        head.send_signal(signal.SIGTERM)  # `ray start --block` stops its cluster on SIGTERM
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pass
        _kill_session(head.pid)  # anything of that cluster still alive (by pid)


def test_a_study_runs_only_the_trials_it_cannot_reuse(ray_local, tmp_path):
    from ablations.reuse import reuse

    first = _run(tmp_path / "a", _tiny_plan(["td3"], seeds=1))
    assert first.exit_code == 0
    source = tmp_path / "a" / "results" / "components"
    p = _tiny_plan(["td3", "td3-bc"], seeds=1)
    reused = reuse(p, [source])
    assert [r.key for r in reused] == [f"td3/{ENV}/s0"]
    for attempt in ("run", "resume"):  # the same command again resumes the same grid
        outcome = _run(tmp_path / "b", p, reused=reused)
        assert outcome.exit_code == 0 and outcome.resumed == (attempt == "resume")
    out = tmp_path / "b" / "results" / "components"
    trial_dirs = sorted(d.name for d in out.iterdir() if d.is_dir() and d.name != "runs")
    assert len(trial_dirs) == 1 and trial_dirs[0].startswith("td3-bc_")  # td3 did not run
    source_rows = (source / "tidy.csv").read_text().splitlines()
    rows = (out / "tidy.csv").read_text().splitlines()
    assert rows[0] == source_rows[0] and rows[1:len(source_rows)] == source_rows[1:]
    assert {line.split(",")[1] for line in rows[len(source_rows):]} == {"td3-bc"}
    meta = json.loads((out / "meta.json").read_text())
    assert (meta["trials"], meta["trials_run"], meta["trials_reused"]) == (2, 1, 1)
    assert meta["reused"][0]["source"] == str(source)
