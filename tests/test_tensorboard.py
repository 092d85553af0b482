"""algos.train's TensorBoard scalars: exactly the rows of progress.csv and episodes.csv, at
their env steps, rewritten from the CSVs on resume, and training unchanged by them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from algos.schema import TIMING_COLUMNS
from algos.tensorboard import TensorBoardLog
from algos.train import main as train_main

from .tensorboard_events import read_events, scalars

PROGRESS_HEADER = ("step,episode,eval_return_mean,eval_return_std,train_return_mean_100,"
                   "critic_loss,actor_loss,system_loss,reward_loss,bc_lambda,fork_weight,"
                   "fork_active_frac,replay_size,steps_per_sec,wall_time_s\n")


def _write(path: Path, text: str, mode: str = "w") -> None:
    with path.open(mode) as f:
        f.write(text)


def test_rows_become_scalars_at_their_env_steps_and_only_once(tmp_path):
    _write(tmp_path / "progress.csv", PROGRESS_HEADER
           + "0,0,-120.5,3.25,,,,,,,,,0,,0.5\n")
    _write(tmp_path / "episodes.csv", "episode,step,return,length,fell,stored\n")
    log = TensorBoardLog(tmp_path)
    log()
    _write(tmp_path / "episodes.csv", "1,70,-101.5,70,1,1\n2,150,-95.25,80,1,1\n", "a")
    _write(tmp_path / "progress.csv",
           "200,2,-80.0,1.5,-98.375,2.5,-7.25,0.125,0.0625,0.75,0.5,0.25,200,100.0,2.5\n", "a")
    _write(tmp_path / "episodes.csv", "3,2", "a")  # a row still being written: not yet
    log()
    log.close()

    got = scalars(tmp_path / "tensorboard")
    assert got["eval/return_mean"] == [(0, -120.5), (200, -80.0)]
    assert got["eval/return_std"] == [(0, 3.25), (200, 1.5)]
    assert got["train/episodes"] == [(0, 0.0), (200, 2.0)]
    assert got["train/return_mean_100"] == [(200, -98.375)]  # empty at step 0: skipped
    assert got["loss/critic"] == [(200, 2.5)] and got["loss/actor"] == [(200, -7.25)]
    assert got["loss/system"] == [(200, 0.125)] and got["loss/reward"] == [(200, 0.0625)]
    assert got["agent/bc_lambda"] == [(200, 0.75)] and got["agent/fork_weight"] == [(200, 0.5)]
    assert got["agent/fork_active_frac"] == [(200, 0.25)]
    assert got["agent/replay_size"] == [(0, 0.0), (200, 200.0)]
    assert got["time/steps_per_sec"] == [(200, 100.0)]
    assert got["time/wall_time_s"] == [(0, 0.5), (200, 2.5)]
    assert got["train/episode_return"] == [(70, -101.5), (150, -95.25)]
    assert got["train/episode_length"] == [(70, 70.0), (150, 80.0)]


def test_a_new_session_rewrites_the_log_from_the_restored_csvs(tmp_path):
    _write(tmp_path / "progress.csv", PROGRESS_HEADER + "0,0,-120.5,,,,,,,,,,0,,0.5\n"
           + "200,2,-80.0,,,,,,,,,,200,,2.5\n")
    _write(tmp_path / "episodes.csv", "episode,step,return,length,fell,stored\n"
           "1,70,-101.5,70,1,1\n2,150,-95.25,80,1,1\n")
    first = TensorBoardLog(tmp_path)
    first()
    first.close()
    # A resume from the checkpoint at step 200 restored the CSVs up to it and went on.
    _write(tmp_path / "progress.csv", "400,4,-60.0,,,,,,,,,,400,,4.5\n", "a")
    _write(tmp_path / "episodes.csv", "3,260,-90.0,110,1,1\n4,330,-85.0,70,1,1\n", "a")
    second = TensorBoardLog(tmp_path)
    second()
    second.close()

    files = list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert len(files) == 1  # the earlier session's file is gone
    events = read_events(tmp_path / "tensorboard")
    purge = [e for e in events if e.HasField("session_log")]
    assert len(purge) == 1 and purge[0].step == 0 and purge[0].session_log.status == 1  # START
    got = scalars(tmp_path / "tensorboard")
    assert got["eval/return_mean"] == [(0, -120.5), (200, -80.0), (400, -60.0)]
    assert [s for s, _ in got["train/episode_return"]] == [70, 150, 260, 330]


def _train(out: Path, *flags: str) -> int:
    return train_main(["--env", "Pendulum-v1", "--variant", "td3-fork-bc", "--steps", "600",
                       "--warmup", "200", "--eval-every", "200", "--checkpoint-every", "200",
                       "--eval-episodes", "1", "--hidden", "32", "32", "--system-hidden", "32",
                       "--reward-hidden", "32", "--max-episode-steps", "100", "--no-progress",
                       "--out", str(out), *flags])


@pytest.mark.slow  # two training runs
def test_training_writes_the_csvs_into_tensorboard_and_is_unchanged_by_it(tmp_path):
    assert _train(tmp_path / "with") == 0
    assert _train(tmp_path / "without", "--no-tensorboard") == 0
    assert not (tmp_path / "without" / "tensorboard").exists()
    for name in ("progress.csv", "episodes.csv"):
        a, b = (pd.read_csv(tmp_path / run / name) for run in ("with", "without"))
        a, b = (df.drop(columns=[c for c in TIMING_COLUMNS if c in df]) for df in (a, b))
        pd.testing.assert_frame_equal(a, b)

    got = scalars(tmp_path / "with" / "tensorboard")
    progress = pd.read_csv(tmp_path / "with" / "progress.csv")
    episodes = pd.read_csv(tmp_path / "with" / "episodes.csv")
    assert got["eval/return_mean"] == [
        (s, float(np.float32(r))) for s, r in zip(progress["step"], progress["eval_return_mean"])]
    losses = progress.dropna(subset=["critic_loss"])  # updates start after the warm-up
    assert [s for s, _ in got["loss/critic"]] == losses["step"].tolist() == [400, 600]
    assert got["train/episode_return"] == [
        (s, float(np.float32(r))) for s, r in zip(episodes["step"], episodes["return"])]
