"""A budget's episode cap never lengthens an episode, and what it capped is said: in the
grid's header, in meta.json and in the report's setup."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ablations.budgets import BUDGETS
from ablations.studies import plan
from algos.loop import train
from algos.rollout import make_env
from analysis.numbers.load import Study
from analysis.writing.setup_section import setup_section

ROOT = Path(__file__).resolve().parents[1]
ENVS = ["BipedalWalker-v3", "BipedalWalkerHardcore-v3", "Pendulum-v1"]


def test_the_smoke_cap_shortens_the_walkers_and_leaves_pendulum_its_200_steps():
    p = plan("components", "smoke", envs=ENVS)
    caps = {env: p.env_config(env).max_episode_steps for env in ENVS}
    assert caps == {"BipedalWalker-v3": 500, "BipedalWalkerHardcore-v3": 500, "Pendulum-v1": None}
    limits = {}
    for env in ENVS:
        e = make_env(p.env_config(env))
        limits[env] = e.spec.max_episode_steps
        e.close()
    assert limits == {"BipedalWalker-v3": 500, "BipedalWalkerHardcore-v3": 500, "Pendulum-v1": 200}


@pytest.mark.parametrize("cap, expected", [(100, 100), (199, 199), (200, None), (201, None)])
def test_a_cap_applies_only_below_the_envs_own_limit(cap, expected):
    budget = BUDGETS["smoke"].__class__(**{**BUDGETS["smoke"].__dict__, "max_episode_steps": cap})
    assert budget.episode_cap("Pendulum-v1") == expected
    assert budget.episode_cap("BipedalWalker-v3") == cap


def test_a_pendulum_smoke_run_has_200_step_episodes(tmp_path):
    p = plan("components", "smoke", envs=["Pendulum-v1"], variants=["td3"], seeds=1, steps=600,
             overrides={"eval_every": 300, "checkpoint_every": 600, "hidden": (8,)})
    train(p.trials[0].config, tmp_path, show_progress=False)
    assert pd.read_csv(tmp_path / "episodes.csv")["length"].tolist() == [200, 200, 200]


def test_the_grid_header_says_what_the_cap_does_to_each_env(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ablations", "run", "components", "--envs",
                           "BipedalWalker-v3,Pendulum-v1", "--dry-run", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert ("episodes capped at 500 steps (train and eval) to keep it fast: "
            "BipedalWalker-v3 1,600 -> 500, Pendulum-v1 keeps its own 200") in proc.stdout


def _study(meta: dict, envs: list[str]) -> Study:
    tidy = pd.DataFrame([{"study": "s", "variant": "td3", "env": env, "seed": 0, "step": 0,
                          "eval_return_mean": 0.0} for env in envs])
    return Study(tidy=tidy, episodes=None, meta=meta, source=Path("tidy.csv"))


@pytest.mark.parametrize("limit, envs, row", [
    (500, ["BipedalWalker-v3", "BipedalWalkerHardcore-v3"],
     "BipedalWalker-v3: 500 steps (capped from its own 1,600); BipedalWalkerHardcore-v3: 500 "
     "steps (capped from its own 2,000)"),
    ({"BipedalWalker-v3": 500, "Pendulum-v1": None}, ["BipedalWalker-v3", "Pendulum-v1"],
     "BipedalWalker-v3: 500 steps (capped from its own 1,600); Pendulum-v1: its own, 200 steps"),
    (500, ["Pendulum-v1"], "Pendulum-v1: 500 steps (longer than its own 200)"),  # made before
])
def test_the_report_setup_says_what_the_cap_did(limit, envs, row):
    text = setup_section(_study({"eval": {"max_episode_steps": limit}}, envs), "td3")
    assert f"| Episode time limit (training and evaluation) | {row} |" in text


def test_a_report_without_a_cap_has_no_time_limit_row():
    text = setup_section(_study({"eval": {"max_episode_steps": None}}, ["BipedalWalker-v3"]), "td3")
    assert "time limit" not in text
