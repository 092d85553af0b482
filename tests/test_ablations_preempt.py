"""SIGTERM to ``ablations run`` is a preemption: each running trial stops at the end of its
episode in progress with a checkpoint there, the command ends as on Ctrl-C (exit 130, the
line that says how to resume), and the same command again finishes each trial as the
uninterrupted run would have, row for row. And the one line saying which Ray it runs on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ablations.checkpoints import COMPLETE_FILE
from ablations.studies import plan
from ablations.tune import cluster_line

REPO = Path(__file__).resolve().parents[1]
ENV = "Pendulum-v1"
# 150-step episodes and checkpoints due every 200 steps: most fall inside an episode.
SETTINGS = {"eval_every": 200, "checkpoint_every": 200, "warmup": 100, "eval_episodes": 1,
            "hidden": "32-32", "batch_size": 32, "max_episode_steps": 150}
STEPS = 3000


def test_the_ray_line_names_the_address_nodes_and_cpus(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert cluster_line("10.0.0.5:6379", True, {"CPU": 2.0}, 1) == (
        "Ray: started a local instance at 10.0.0.5:6379: 1 node, 2 CPUs")
    assert cluster_line("10.0.0.5:6379", False, {"CPU": 2.0}, 1) == (
        "Ray: the instance this process already runs, at 10.0.0.5:6379: 1 node, 2 CPUs")
    monkeypatch.setenv("RAY_ADDRESS", "head:6379")
    assert cluster_line("10.0.0.5:6379", True, {"CPU": 64.0, "GPU": 4.0}, 3) == (
        "Ray: joined the cluster at head:6379 (RAY_ADDRESS; its GCS at 10.0.0.5:6379): "
        "3 nodes, 64 CPUs, 4 GPUs")


def _checkpoint_after_step_0(exp: Path) -> bool:
    return any(c.name != "checkpoint_000000" and (c / COMPLETE_FILE).exists()
               for c in exp.glob("*/checkpoint_*"))


def _attempts(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines()]


@pytest.mark.slow  # Ray Tune in a subprocess, stopped and resumed
def test_sigterm_preempts_the_trials_at_an_episode_end_and_the_resume_is_exact(tmp_path):
    from algos.config import TD3Config
    from algos.loop import train

    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "ablations", "run", "components", "--budget", "smoke",
           "--envs", ENV, "--seeds", "1", "--variants", "td3", "--steps", str(STEPS),
           *[f"--set={k}={v}" for k, v in SETTINGS.items()], "--out", str(out)]
    exp = out / "components"
    # Its output goes to files: a pipe left unread while the test waits could fill and stall it.
    logs = {name: tmp_path / f"first.{name}" for name in ("stdout", "stderr")}
    with logs["stdout"].open("w") as out_file, logs["stderr"].open("w") as err_file:
        first = subprocess.Popen(cmd, cwd=REPO, stdout=out_file, stderr=err_file, text=True,
                                 start_new_session=True)

    def output() -> tuple[str, str]:
        return logs["stdout"].read_text(), logs["stderr"].read_text()

    try:
        deadline = time.monotonic() + 240
        while not _checkpoint_after_step_0(exp):
            assert first.poll() is None and time.monotonic() < deadline, output()
            time.sleep(0.2)
        first.send_signal(signal.SIGTERM)  # the driver alone, as a scheduler would
        first.wait(timeout=300)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    stdout, stderr = output()
    assert first.returncode == 130, stdout[-2000:] + stderr[-2000:]
    assert "SIGTERM: each running trial stops at the end of its episode" in stdout + stderr
    assert "preempted by SIGTERM: 1 running trial(s) stopped at the end of an episode" in stderr
    assert "run the same command again to resume" in stderr
    (run_dir,) = (exp / "runs").iterdir()
    episodes = pd.read_csv(run_dir / "episodes.csv")
    stopped_at = int(episodes["step"].iloc[-1])
    assert stopped_at < STEPS and stopped_at % 150 == 0  # at an episode's end
    assert not (exp / "preempt.json").exists()

    second = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-2000:]
    assert [a["resumed_from_step"] for a in _attempts(run_dir)] == [None, stopped_at]
    p = plan("components", "smoke", envs=[ENV], seeds=1, variants=["td3"], steps=STEPS,
             overrides={**SETTINGS, "hidden": (32, 32)})
    whole = tmp_path / "whole"
    train(TD3Config.from_dict({**p.trials[0].config.to_dict(), "torch_threads": 1}), whole,
          show_progress=False)
    pd.testing.assert_frame_equal(pd.read_csv(run_dir / "episodes.csv"),
                                  pd.read_csv(whole / "episodes.csv"))
    timing = ["steps_per_sec", "wall_time_s"]
    pd.testing.assert_frame_equal(pd.read_csv(run_dir / "progress.csv").drop(columns=timing),
                                  pd.read_csv(whole / "progress.csv").drop(columns=timing))
