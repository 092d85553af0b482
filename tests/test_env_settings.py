"""The replay settings made for the walkers (reward shaping x5 with the fall penalty -100
stored as -5, failure replay's success return 250) are stated wherever they apply: once at
the start of a training run, in ablations' header and in a report's Setup, with a note on
an env that is no walker. Their defaults are unchanged, so every run made so far keeps its
meaning."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from algos.config import make_config
from algos.env_settings import plan_lines, run_line

ROOT = Path(__file__).resolve().parents[1]


def test_a_walker_run_states_its_replay_settings_without_a_note():
    line = run_line(make_config("td3-fork-bc", env="BipedalWalker-v3"))
    assert line == ("replay on BipedalWalker-v3: rewards stored x5 and -100 as -5 (reward "
                    "shaping); failure replay: an episode that fell (a terminal reward of -100) "
                    "or returned below 250 failed, 5 failures per kept success (bank rule)")


def test_another_env_is_told_these_are_the_walkers_settings():
    line = run_line(make_config("td3", env="Hopper-v5"))
    assert line.startswith("replay on Hopper-v5: rewards stored x5")
    assert "Hopper-v5 is no walker: these are BipedalWalker's settings, applied unchanged" in line
    off = run_line(make_config("td3", env="Hopper-v5", reward_shaping=False,
                               failure_replay=False))
    assert off == ("replay on Hopper-v5: rewards stored as the env gives them (no reward "
                   "shaping); every episode stored (no failure replay)")


def test_a_grid_names_the_settings_its_arms_vary():
    configs = [make_config("td3-fork-bc", env="Pendulum-v1", reward_shaping=flag)
               for flag in (True, False)]
    (line,) = plan_lines(configs)
    assert line.startswith("replay on Pendulum-v1: reward shaping by arm (on: rewards stored x5")
    assert "Pendulum-v1 is no walker" in line


def test_algos_train_prints_what_applies_once_at_its_start(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "algos.train", "--env", "Pendulum-v1", "--variant", "td3",
         "--steps", "200", "--warmup", "200", "--eval-every", "200", "--eval-episodes", "1",
         "--hidden", "8", "--max-episode-steps", "50", "--no-progress", "--no-tensorboard",
         "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("replay on Pendulum-v1: rewards stored x5")
    assert "Pendulum-v1 is no walker" in lines[0]
    assert sum(line.startswith("replay on") for line in lines) == 1


def test_ablations_header_states_each_envs_replay_settings(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ablations", "run", "shaping", "--envs", "Pendulum-v1",
         "BipedalWalker-v3", "--dry-run", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("replay on")]
    assert [line.split(":")[0] for line in lines] == ["replay on Pendulum-v1",
                                                      "replay on BipedalWalker-v3"]
    assert "reward shaping by arm" in lines[0] and "is no walker" in lines[0]
    assert "is no walker" not in lines[1]


def test_a_reports_setup_states_the_replay_settings_and_no_episode_budget(tmp_path):
    from analysis.__main__ import main

    from .conftest_analysis import components_meta, components_tables, write_study

    tidy, episodes = components_tables(seeds=2)
    results = write_study(tmp_path / "study", tidy, episodes, components_meta(tidy))
    out = tmp_path / "report"
    assert main(["report", str(results), "--out", str(out), "--reference", "none",
                 "--threshold", "-200"]) == 0
    rows = {line.split(" | ")[0].strip("| "): line for line in
            (out / "README.md").read_text().split("## Setup", 1)[1].splitlines()
            if line.startswith("| ")}
    assert rows["Episodes"] == "| Episodes | none: the runs had a step budget alone |"
    assert "rewards stored x5 and -100 as -5 (reward shaping)" in rows["Replay"]
    assert "Pendulum-v1 is no walker" in rows["Replay"] and "BipedalWalker-v3 is" not in rows["Replay"]
