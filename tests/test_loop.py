"""The training loop on a tiny env whose episodes end in known ways."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch

from algos.config import make_config
from algos.loop import Trainer, train
from algos.schema import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]


class FallOrWalkEnv(gym.Env):
    """Reward 1 per step. Odd-numbered episodes (1st, 3rd, ...) fall at their 3rd step
    (terminated, reward -100); the others run into the 5-step time limit (truncated)."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.resets = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.t = 0
        return np.array([0.0, self.resets % 2], np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t, self.resets % 2], np.float32)
        falls = self.resets % 2 == 1 and self.t == 3
        return obs, (-100.0 if falls else 1.0), falls, False, {}


gym.register("FallOrWalk-v0", entry_point=FallOrWalkEnv, max_episode_steps=5)

TINY = dict(env="FallOrWalk-v0", hidden=(8,), system_hidden=(8,), reward_hidden=(8,),
            eval_every=8, checkpoint_every=8, eval_episodes=1, batch_size=4)


def run(tmp_path, variant="td3", **overrides):
    cfg = make_config(variant, **{**TINY, **overrides})
    trainer = Trainer(cfg, tmp_path, show_progress=False)
    trainer.run(resume=False)
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    return trainer, episodes


def test_terminated_stops_bootstrapping_truncated_does_not(tmp_path):
    trainer, episodes = run(tmp_path, steps=16, warmup=16, failure_replay=False,
                            reward_shaping=False)
    rows = trainer.buffer.rows[: len(trainer.buffer)].numpy()
    lay = trainer.agent.layout
    # episodes: fall (3 steps), walk (5), fall (3), walk (5) = 16 steps
    assert episodes["length"].tolist() == [3, 5, 3, 5]
    assert episodes["fell"].tolist() == [1, 0, 1, 0]
    not_done = rows[:, lay.not_done].ravel().tolist()
    assert not_done == [1, 1, 0] + [1] * 5 + [1, 1, 0] + [1] * 5
    assert rows[:, lay.reward].ravel().tolist() == [1, 1, -100] + [1] * 5 + [1, 1, -100] + [1] * 5


def test_shaping_changes_stored_rewards_not_logged_returns(tmp_path):
    trainer, episodes = run(tmp_path, steps=16, warmup=16, failure_replay=False,
                            reward_shaping=True)
    rows = trainer.buffer.rows[: len(trainer.buffer)].numpy()
    rewards = rows[:, trainer.agent.layout.reward].ravel().tolist()
    assert rewards == [5, 5, -5] + [5] * 5 + [5, 5, -5] + [5] * 5
    assert episodes["return"].tolist() == [-98.0, 5.0, -98.0, 5.0]  # raw


def test_failure_replay_stages_episodes_and_keeps_the_ratio(tmp_path):
    # falls fail; a walk (return 5 >= 4) succeeds; ratio 2: one walk per two falls
    trainer, episodes = run(tmp_path, steps=32, warmup=32, failure_replay=True,
                            failure_ratio=2, success_return=4.0)
    assert episodes["fell"].tolist() == [1, 0] * 4
    assert episodes["stored"].tolist() == [1, 0, 1, 1, 1, 0, 1, 1]
    assert len(trainer.buffer) == (episodes["length"] * episodes["stored"]).sum()


@pytest.mark.parametrize("seed, stored", [
    # During warm-up only the coin draws from the run's generator; its first draws are
    # seed 0: 0.637, ...; seed 2: 0.262, 0.298, 0.814, ...  Credits (falls earn 1, a
    # stored walk costs 10) run:
    (0, [1, 1, 1, 0, 1, 0, 1, 0]),  # 1; coin 0.637 stores, -9; -8, no coin; -7; -6
    (2, [1, 0, 1, 0, 1, 1, 1, 0]),  # 1; 0.262 drops; 2; 0.298 drops; 3; 0.814 stores, -7; -6
])
def test_notebook_rule_decides_with_the_runs_seeded_coin(tmp_path, seed, stored):
    trainer, episodes = run(tmp_path, steps=32, warmup=32, failure_replay=True,
                            failure_rule="notebook", success_return=4.0, seed=seed)
    assert episodes["fell"].tolist() == [1, 0] * 4
    assert episodes["stored"].tolist() == stored
    assert len(trainer.buffer) == (episodes["length"] * episodes["stored"]).sum()
    progress = pd.read_csv(tmp_path / "progress.csv")  # evaluations at steps 0, 8, 16, 24, 32
    for _, row in progress.iterrows():  # each counts the discards among its finished episodes
        assert row["episodes_discarded"] == stored[:int(row["episode"])].count(0)


def test_step_schedule_updates_once_per_step_after_warmup(tmp_path):
    trainer, _ = run(tmp_path, steps=24, warmup=8, failure_replay=False)
    assert trainer.agent.updates == 24 - 8


def test_run_steps_takes_the_loops_steps_and_writes_no_rows(tmp_path):
    # Evaluations and checkpoints beyond the steps taken, as in the benchmark.
    cfg = make_config("td3", **{**TINY, "eval_every": 1000, "checkpoint_every": 1000,
                                "steps": 1000, "warmup": 8, "failure_replay": False})
    trainer = Trainer(cfg, tmp_path / "run", show_progress=False)
    trainer.run_steps(10)  # fall (3 steps), walk (5), then a fall cut off after 2 steps
    assert (trainer.step, trainer.episode, trainer.agent.updates) == (10, 2, 2)
    trainer.run_steps(6)  # a new episode: walk (5), then one step of the next, cut off
    assert (trainer.step, trainer.episode, trainer.agent.updates) == (16, 3, 8)
    assert trainer.returns == [-98.0, 5.0, 5.0]
    trainer.close()
    assert not (tmp_path / "run").exists()


def test_episode_schedule_updates_after_each_episode(tmp_path):
    trainer, episodes = run(tmp_path, steps=32, warmup=8, update_schedule="episode", batch_size=2,
                            failure_replay=True, failure_ratio=2, success_return=4.0)
    after = episodes[episodes["step"] >= 8]
    expected = sum(n if stored else 100 for n, stored in zip(after["length"], after["stored"]))
    assert trainer.agent.updates == expected


def test_episode_schedule_runs_critic_only_updates_after_a_discarded_episode(tmp_path):
    # bank rule, ratio 2: stored 1, 0, 1, 1, 1, 0, 1, 1 (as above); episodes end at steps
    # 3, 8, 11, 16, 19, 24, 27, 32, so from warm-up's end (8): episode 2 (discarded),
    # 3 (3 steps), 4 (5), 5 (3), 6 (discarded), 7 (3), 8 (5)
    cfg = make_config("td3-fork-bc", **{**TINY, **dict(
        steps=32, warmup=8, update_schedule="episode", batch_size=2, failure_replay=True,
        failure_ratio=2, success_return=4.0)})
    trainer = Trainer(cfg, tmp_path, show_progress=False)
    calls = []
    update = trainer.agent.update

    def spy(*args, critic_only=False):
        calls.append(critic_only)
        update(*args, critic_only=critic_only)

    trainer.agent.update = spy
    trainer.run(resume=False)
    assert pd.read_csv(tmp_path / "episodes.csv")["stored"].tolist() == [1, 0, 1, 1, 1, 0, 1, 1]
    assert calls == [True] * 100 + [False] * 11 + [True] * 100 + [False] * 8
    # the actor steps on the even calls that are not critic-only: 102, ..., 110 and
    # 212, ..., 218
    assert trainer.agent.actor_updates == 5 + 4 and trainer.agent.updates == 219


def test_progress_rows_and_files(tmp_path):
    run(tmp_path, "td3-fork-bc", steps=20, warmup=8)
    progress = pd.read_csv(tmp_path / "progress.csv")
    assert progress["step"].tolist() == [0, 8, 16, 20]  # step 0, every 8, and the end
    for name in ("config.json", "best_actor.pt", "actor.pt", "checkpoint/replay.pt"):
        assert (tmp_path / name).exists()
    assert progress["fork_weight"].notna().all()
    trained = progress[progress["step"] > 8]  # after the first actor steps
    for column in ("td3_term", "bc_term", "bc_lambda"):
        assert trained[column].notna().all(), column
    assert "fork_term" in progress and (progress["episodes_discarded"] == 0).all()


def test_resume_keeps_the_columns_a_progress_file_began_with(tmp_path):
    """A run begun before a column was added resumes without misaligning its rows."""

    class Crash(Exception):
        pass

    def crash_at_300(row, checkpoint_dir):
        if row["step"] == 300:
            raise Crash

    with pytest.raises(Crash):
        train(_pendulum(steps=600), tmp_path, on_evaluation=crash_at_300, show_progress=False)
    for folder in (tmp_path, tmp_path / "checkpoint"):  # as an older version wrote them
        old = pd.read_csv(folder / "progress.csv").drop(columns=["td3_term", "episodes_discarded"])
        old.to_csv(folder / "progress.csv", index=False)
    train(_pendulum(steps=600), tmp_path, resume=True, show_progress=False)
    with (tmp_path / "progress.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(old.columns) and all(len(r) == len(rows[0]) for r in rows)
    assert [r[0] for r in rows[1:]] == ["0", "300", "600"]


def _pendulum(**overrides):
    return make_config("td3-fork-bc", **{**dict(
        env="Pendulum-v1", steps=900, warmup=300, eval_every=300, checkpoint_every=300,
        eval_episodes=1, hidden=(32, 32), system_hidden=(32,), reward_hidden=(32,)),
        **overrides})


def _without_timing(path):
    df = pd.read_csv(path)
    return df.drop(columns=list(TIMING_COLUMNS))


@pytest.mark.slow  # three training runs
def test_same_seed_same_progress(tmp_path):
    train(_pendulum(), tmp_path / "a", show_progress=False)
    train(_pendulum(), tmp_path / "b", show_progress=False)
    a, b = _without_timing(tmp_path / "a/progress.csv"), _without_timing(tmp_path / "b/progress.csv")
    pd.testing.assert_frame_equal(a, b)
    other = _without_timing(train(_pendulum(seed=1), tmp_path / "c", show_progress=False)
                            and tmp_path / "c/progress.csv")
    assert not a["eval_return_mean"].equals(other["eval_return_mean"])


@pytest.mark.slow  # training in subprocesses, killed and resumed
def test_resume_after_kill_loses_and_duplicates_nothing(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "algos.train", "--env", "Pendulum-v1", "--variant", "td3",
            "--steps", "3000", "--warmup", "200", "--eval-every", "200", "--eval-episodes", "1",
            "--checkpoint-every", "200", "--hidden", "32", "32", "--out", str(out),
            "--no-progress"]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        if (out / "progress.csv").exists() and len((out / "progress.csv").read_text().splitlines()) >= 5:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = pd.read_csv(out / "progress.csv")["step"].max()
    assert 0 < killed_at < 3000
    done = subprocess.run(args + ["--resume"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    steps = pd.read_csv(out / "progress.csv")["step"].tolist()
    assert steps == list(range(0, 3001, 200))
    episodes = pd.read_csv(out / "episodes.csv")
    assert episodes["episode"].tolist() == list(range(1, len(episodes) + 1))
    assert episodes["step"].is_monotonic_increasing
    with (out / "progress.csv").open() as f:
        assert len(list(csv.reader(f))) == len(steps) + 1


def test_resume_with_other_settings_is_refused(tmp_path):
    # Settings a 200-step run can have too, so that only the resume check refuses it.
    small = dict(warmup=100, eval_every=100, checkpoint_every=100)
    train(_pendulum(steps=300, **small), tmp_path, show_progress=False)
    with pytest.raises(ValueError, match="settings differ from the run's: bc_alpha 2.5 -> 1.0$"):
        train(_pendulum(steps=300, bc_alpha=1.0, **small), tmp_path, resume=True,
              show_progress=False)
    with pytest.raises(ValueError, match=r"steps 300 -> 200 \(a budget may only grow\)$"):
        train(_pendulum(steps=200, **small), tmp_path, resume=True, show_progress=False)


def test_target_return_stops_once_the_window_mean_reaches_it(tmp_path):
    # Returns alternate -98 (fall) and 5 (walk): every full 2-episode window averages -46.5.
    trainer, episodes = run(tmp_path / "reached", steps=40, warmup=40, target_window=2,
                            target_return=-46.5, eval_every=6, checkpoint_every=6)
    assert len(episodes) == 2 and trainer.step == 8  # stops after the first full window
    progress = pd.read_csv(tmp_path / "reached" / "progress.csv")
    assert progress["step"].tolist() == [0, 6, 8]  # a final evaluation where it stopped
    assert progress["train_return_mean_100"].iloc[-1] == -46.5

    trainer, episodes = run(tmp_path / "missed", steps=16, warmup=16, target_window=2,
                            target_return=-46.4)
    assert len(episodes) == 4 and trainer.step == 16  # a hair above: the step budget ends it


def test_target_return_needs_a_full_window(tmp_path):
    # One walk-like episode alone would exceed the target, but the window is not yet full.
    trainer, episodes = run(tmp_path, steps=16, warmup=16, target_window=3, target_return=-1e9)
    assert len(episodes) == 3 and trainer.step == 11


OLD_CHECKPOINT = ROOT / "tests" / "data" / "checkpoint-mid-episode"


def test_a_checkpoint_written_inside_an_episode_by_older_code_still_resumes(tmp_path):
    """Older code wrote a checkpoint at its step, inside an episode. Such a run folder
    resumes: every row written before the checkpoint is kept once, the episode in progress
    starts again (same episode number and reset seed) and the run goes on to its budget."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(OLD_CHECKPOINT, run)
    (run / "README.md").unlink()
    cfg = make_config("td3", env="Pendulum-v1", seed=2, steps=600, warmup=250, eval_every=300,
                      checkpoint_every=300, eval_episodes=1, hidden=(8, 8), batch_size=16,
                      buffer_size=2000)
    before = pd.read_csv(OLD_CHECKPOINT / "episodes.csv")
    train(cfg, run, resume=True, show_progress=False)
    episodes = pd.read_csv(run / "episodes.csv")
    pd.testing.assert_frame_equal(episodes.iloc[:len(before)], before)
    restarted = episodes.iloc[len(before)]
    assert restarted["episode"] == 2 and restarted["step"] - restarted["length"] == 300
    assert episodes["episode"].tolist() == list(range(1, len(episodes) + 1))
    progress = pd.read_csv(run / "progress.csv")
    assert progress["step"].tolist() == [0, 300, 600]
    pd.testing.assert_frame_equal(progress.iloc[:2], pd.read_csv(OLD_CHECKPOINT / "progress.csv"))


def _first_episode_end(env: str, seed: int, tmp_path, **settings) -> int:
    """The env step at which a run's first training episode ends under the random warm-up
    (the loop's own steps: a trainer that runs one episode and writes nothing)."""
    probe = make_config("td3", env=env, seed=seed, steps=None, episodes=1, warmup=10**6,
                        eval_every=10**6, hidden=(8,), buffer_size=10_000, **settings)
    trainer = Trainer(probe, tmp_path / "probe", show_progress=False)
    trainer.run_steps(10**6)
    trainer.close()
    assert trainer.episode == 1
    return trainer.step


@pytest.mark.parametrize("env, cap", [
    ("BipedalWalker-v3", 100),  # the first episode falls (terminated) before the cap
    ("BipedalWalkerHardcore-v3", 100),  # likewise; the cap keeps the evaluations short
    ("Pendulum-v1", None),  # its 200-step time limit ends the episode (truncated)
])
def test_an_episode_ending_on_the_checkpoint_step_is_kept_once_by_a_resume(tmp_path, env, cap):
    """The first episode ends exactly on the first checkpoint's step. A run stopped right
    after that checkpoint (the episode's row already written) and resumed keeps that row
    once and goes on with the next episode instead of running it again: every row is an
    uninterrupted run's (the walkers' too, each episode in a fresh Box2D world)."""

    class Stop(Exception):
        pass

    boundary = _first_episode_end(env, 0, tmp_path, max_episode_steps=cap)
    # td3 with the base agent's failure replay: an episode's rows enter replay at its end
    cfg = make_config("td3", env=env, steps=boundary + 30, warmup=boundary,
                      eval_every=boundary, checkpoint_every=boundary, eval_episodes=1,
                      max_episode_steps=cap, batch_size=16, buffer_size=10_000, hidden=(8, 8))

    def stop_at_the_boundary(row, checkpoint_dir):
        if row["step"] == boundary:
            assert checkpoint_dir is not None  # the checkpoint of this step was written
            assert len(pd.read_csv(tmp_path / "cut/episodes.csv")) == 1  # the row, before it
            raise Stop

    whole = Trainer(cfg, tmp_path / "whole", show_progress=False)
    whole.run(resume=False)
    whole.close()
    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", on_evaluation=stop_at_the_boundary, show_progress=False)
    resumed = Trainer(cfg, tmp_path / "cut", show_progress=False)
    resumed.run(resume=True)
    resumed.close()

    whole_ep, cut_ep = (pd.read_csv(tmp_path / d / "episodes.csv") for d in ("whole", "cut"))
    assert whole_ep["step"].iloc[0] == boundary
    assert (cut_ep["step"] == boundary).sum() == 1 and cut_ep["step"].is_monotonic_increasing
    assert cut_ep["episode"].tolist() == list(range(1, len(cut_ep) + 1))
    pd.testing.assert_frame_equal(cut_ep.iloc[:1], whole_ep.iloc[:1])
    assert torch.equal(resumed.buffer.rows[:boundary], whole.buffer.rows[:boundary])
    whole_rows, cut_rows = (_without_timing(tmp_path / d / "progress.csv") for d in ("whole", "cut"))
    assert cut_rows["step"].tolist() == whole_rows["step"].tolist()
    pd.testing.assert_frame_equal(cut_rows[cut_rows["step"] <= boundary],
                                  whole_rows[whole_rows["step"] <= boundary])
    assert cut_rows["episode"].tolist() == whole_rows["episode"].tolist()
    pd.testing.assert_frame_equal(cut_ep, whole_ep)
    pd.testing.assert_frame_equal(cut_rows, whole_rows)
