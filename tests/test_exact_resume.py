"""A run killed at any point and resumed is the uninterrupted run: every row of episodes.csv
and progress.csv (the timing columns aside) and the final actor. Each checkpoint is taken
at the first episode end at or after its step, so no episode is ever cut; SIGTERM stops at
the end of the episode in progress with a checkpoint there. Kill points inside an episode
and at its last step, by SIGTERM and by kill -9, on Pendulum-v1 (200-step episodes, so the
checkpoints due at steps 300 and 900 fall inside one) and BipedalWalker-v3 (episodes that
end where the walker falls)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch

from algos.schema import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--hidden", "16", "16", "--system-hidden", "16", "--reward-hidden", "16",
        "--batch-size", "16", "--eval-episodes", "1", "--no-progress", "--no-tensorboard"]
PENDULUM = ["--env", "Pendulum-v1", "--variant", "td3-fork-bc", "--seed", "3", "--steps", "1200",
            "--warmup", "200", "--eval-every", "300", "--checkpoint-every", "300", *TINY]
# Capped episodes keep the walker's evaluations short; random warm-up steps fall within ~100.
WALKER = ["--env", "BipedalWalker-v3", "--variant", "td3", "--seed", "1", "--steps", "900",
          "--warmup", "300", "--eval-every", "150", "--checkpoint-every", "150",
          "--max-episode-steps", "120", "--buffer-size", "5000", *TINY]


def _train(out: Path, args: list[str], *, signal_at: tuple[int | str, str] | None = None,
           resume: bool = False) -> subprocess.CompletedProcess:
    launcher = (["-m", "tests.signal_at_step", str(signal_at[0]), signal_at[1]] if signal_at
                else ["-m", "algos.train"])
    cmd = [sys.executable, *launcher, *args, "--out", str(out), *(["--resume"] if resume else [])]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The uninterrupted run of each env's settings, trained once for the module."""
    runs = {}

    def get(name: str, args: list[str]) -> Path:
        if name not in runs:
            out = tmp_path_factory.mktemp(name) / "whole"
            done = _train(out, args)
            assert done.returncode == 0, done.stderr[-2000:]
            runs[name] = out
        return runs[name]

    return get


def _without_timing(path: Path) -> pd.DataFrame:
    return pd.read_csv(path).drop(columns=list(TIMING_COLUMNS))


def _assert_same_run(resumed: Path, whole: Path) -> None:
    pd.testing.assert_frame_equal(pd.read_csv(resumed / "episodes.csv"),
                                  pd.read_csv(whole / "episodes.csv"))
    pd.testing.assert_frame_equal(_without_timing(resumed / "progress.csv"),
                                  _without_timing(whole / "progress.csv"))
    for name in ("actor.pt", "best_actor.pt"):
        a, b = (torch.load(d / name, weights_only=True) for d in (resumed, whole))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name


def _kill_and_resume(tmp_path, args, at, signal_name, ends) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path / "cut"
    killed = _train(out, args, signal_at=(at, signal_name))
    if signal_name == "KILL":
        assert killed.returncode == -9
    else:  # the end of the episode the signal came in, with a checkpoint there
        end = next(e for e in ends if e >= at)
        assert killed.returncode == 143, killed.stderr[-2000:]
        last = killed.stderr.strip().splitlines()[-1]
        assert last.startswith(f"stopped by SIGTERM at step {end}, the end of an episode; "
                               f"resume from its checkpoint at step {end} with: "), last
        assert "--resume" in last
    resumed = _train(out, args, resume=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    return out, killed


def _episode_ends(whole: Path) -> list[int]:
    return pd.read_csv(whole / "episodes.csv")["step"].tolist()


@pytest.mark.parametrize("at, signal_name", [
    (350, "TERM"),  # inside episode 2 (steps 201-400), after the checkpoint due at 300
    pytest.param(600, "TERM", marks=pytest.mark.slow),  # episode 3's last step, a checkpoint step
    pytest.param(600, "KILL", marks=pytest.mark.slow),  # at an episode's end, before its row
    pytest.param(950, "KILL", marks=pytest.mark.slow),  # inside episode 5, after step 900
])
def test_a_pendulum_run_killed_and_resumed_is_the_uninterrupted_run(
        tmp_path, uninterrupted, at, signal_name):
    whole = uninterrupted("pendulum", PENDULUM)
    assert set(_episode_ends(whole)) >= {200, 400, 600, 800, 1000}
    out, _ = _kill_and_resume(tmp_path, PENDULUM, at, signal_name, _episode_ends(whole))
    _assert_same_run(out, whole)


@pytest.mark.slow  # BipedalWalker-v3 runs in subprocesses
@pytest.mark.parametrize("signal_name", ["TERM", "KILL"])
@pytest.mark.parametrize("where", ["inside", "end"])
def test_a_walker_run_killed_and_resumed_is_the_uninterrupted_run(
        tmp_path, uninterrupted, where, signal_name):
    whole = uninterrupted("walker", WALKER)
    ends = _episode_ends(whole)
    # the first episode that spans a checkpoint due (a multiple of 150) after step 300, with
    # a checkpoint before it to resume from
    spanning = next(i for i in range(2, len(ends)) if ends[i - 1] > 300
                    and (ends[i] // 150) > (ends[i - 1] // 150) and ends[i] % 150)
    due = (ends[spanning] // 150) * 150
    at = due + 1 if where == "inside" else ends[spanning]
    assert ends[spanning - 1] < at <= ends[spanning]
    out, _ = _kill_and_resume(tmp_path, WALKER, at, signal_name, ends)
    _assert_same_run(out, whole)


def test_a_second_sigterm_stops_at_once_and_the_resume_is_still_exact(tmp_path, uninterrupted):
    """The first SIGTERM at step 350 asks for the end of the episode (step 400); the second,
    at 351, stops the run there, as Ctrl-C does, from the last checkpoint written (step 0:
    the one due at 300 waits for the episode's end)."""
    whole = uninterrupted("pendulum", PENDULUM)
    out = tmp_path / "cut"
    killed = _train(out, PENDULUM, signal_at=("350,351", "TERM"))
    assert killed.returncode == 130, killed.stderr[-2000:]
    last = killed.stderr.strip().splitlines()[-1]
    assert last.startswith("interrupted at step 350; resume from its checkpoint at step 0 with: ")
    resumed = _train(out, PENDULUM, resume=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    _assert_same_run(out, whole)
