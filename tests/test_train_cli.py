"""The training CLI loses nothing and says what it refuses in one line, without a traceback:
an existing run folder, a changed setting on resume, a damaged checkpoint, no checkpoint,
Ctrl-C; and a resume to a larger budget continues the run, keeping every earlier row once."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from algos.train import main

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--env", "Pendulum-v1", "--variant", "td3", "--steps", "400", "--warmup", "100",
         "--eval-every", "100", "--eval-episodes", "1", "--checkpoint-every", "100",
         "--hidden", "16", "--max-episode-steps", "30", "--no-progress"]


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "algos.train", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _one_error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished 400-step run (episodes of 30 steps, so the last one is cut off)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main([*FLAGS, "--out", str(out)]) == 0
    return out


@pytest.fixture
def run(finished_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(finished_run, copy)
    return copy


def test_second_train_into_a_run_folder_is_refused_and_changes_nothing(run):
    before = _snapshot(run)
    proc = _cli(*FLAGS, "--out", run)
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr)
    assert f"{run} already holds a run" in line and "--resume" in line
    assert _snapshot(run) == before


def test_resume_with_changed_settings_names_them(run, capsys):
    before = _snapshot(run)
    proc = _cli("--out", run, "--resume", "--bc-alpha", "1.0", "--hidden", "32", "--steps", "300")
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr)
    assert line == (f"error: cannot resume {run}: settings differ from the run's: steps 400 -> "
                    "300 (a budget may only grow), hidden 16 -> 32, bc_alpha 2.5 -> 1.0")
    assert _snapshot(run) == before


def test_truncated_checkpoint_is_named_and_the_folder_left_as_it_was(run):
    agent = run / "checkpoint" / "agent.pt"
    agent.write_bytes(agent.read_bytes()[: agent.stat().st_size // 2])
    before = _snapshot(run)
    proc = _cli("--out", run, "--resume", "--steps", "600")
    assert proc.returncode == 1
    line = _one_error_line(proc.stderr)
    assert line.startswith(f"error: cannot resume from {agent}: the file is damaged")
    assert line.endswith(f"nothing in {run} was changed")
    assert _snapshot(run) == before


@pytest.mark.parametrize("name, damage", [
    ("replay.pt", lambda b: b[:100]),
    ("state.json", lambda b: b[: len(b) // 2]),
    ("progress.csv", lambda b: b.splitlines(keepends=True)[0]),  # the header alone
    ("config.json", lambda b: b"{"),
])
def test_each_damaged_checkpoint_file_is_named(run, capsys, name, damage):
    path = run / "checkpoint" / name
    path.write_bytes(damage(path.read_bytes()))
    before = _snapshot(run)
    assert main(["--out", str(run), "--resume", "--steps", "600", "--no-progress"]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert line.startswith(f"error: cannot resume from {path}: ")
    assert _snapshot(run) == before


def test_resume_needs_a_checkpoint(run, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--out", str(tmp_path / "new"), "--resume"])
    assert exit_.value.code == 2
    assert "nothing to resume" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "new").exists()

    shutil.rmtree(run / "checkpoint")  # e.g. an ablation trial's folder: Tune keeps them
    before = _snapshot(run)
    with pytest.raises(SystemExit):
        main(["--out", str(run), "--resume"])
    assert "holds a run but no checkpoint" in _one_error_line(capsys.readouterr().err)
    assert _snapshot(run) == before


def test_resume_to_a_larger_budget_keeps_every_earlier_row_once(run, finished_run):
    assert main(["--out", str(run), "--resume", "--steps", "700", "--no-progress"]) == 0
    progress = pd.read_csv(run / "progress.csv")
    assert progress["step"].tolist() == list(range(0, 701, 100))
    for name in ("progress.csv", "episodes.csv"):  # the earlier rows, byte for byte, once
        earlier = (finished_run / name).read_text().splitlines()
        assert (run / name).read_text().splitlines()[: len(earlier)] == earlier
    episodes = pd.read_csv(run / "episodes.csv")
    assert episodes["episode"].tolist() == list(range(1, len(episodes) + 1))
    assert episodes["step"].is_monotonic_increasing and episodes["step"].iloc[-1] <= 700
    assert len(episodes) > len(pd.read_csv(finished_run / "episodes.csv"))
    assert json.loads((run / "config.json").read_text())["steps"] == 700
    assert json.loads((run / "checkpoint" / "config.json").read_text())["steps"] == 700
    # The run's settings apply unless given: the same resume again has nothing left to do.
    assert main(["--out", str(run), "--resume", "--no-progress"]) == 0
    assert pd.read_csv(run / "progress.csv")["step"].tolist() == list(range(0, 701, 100))


@pytest.mark.slow  # a training run, interrupted and resumed
def test_ctrl_c_ends_with_one_line_and_the_command_that_resumes(tmp_path):
    out = tmp_path / "run"
    flags = [*FLAGS, "--steps", "3000", "--eval-every", "200", "--checkpoint-every", "200",
             "--out", str(out)]
    # SIGINT restored to its default: a test runner started in the background ignores it.
    proc = subprocess.Popen([sys.executable, "-m", "algos.train", *flags], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        try:
            if json.loads((out / "checkpoint" / "state.json").read_text())["step"] > 0:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and stderr.count("\n") == 1
    assert stdout.startswith("replay on Pendulum-v1: ") and stdout.count("\n") == 1  # at its start
    resumes_at = json.loads((out / "checkpoint" / "state.json").read_text())["step"]
    command = f"python -m algos.train --out {out} --resume"
    assert stderr.startswith("interrupted at step ")
    assert stderr.endswith(f"; resume from its checkpoint at step {resumes_at} with: {command}\n")
    assert int(stderr.split()[3].rstrip(";")) >= resumes_at

    done = _cli(*command.split()[3:], "--no-progress")
    assert done.returncode == 0, done.stderr
    assert pd.read_csv(out / "progress.csv")["step"].tolist() == list(range(0, 3001, 200))


# ---- the OS: an unwritable or full --out, no CUDA ------------------------------------------


@pytest.mark.parametrize("out, reason", [
    ("/sys/walkbench-run", "cannot write to --out /sys/walkbench-run: "),  # sysfs: no new files
    ("{tmp}/a-file/run", "cannot write to --out {tmp}/a-file/run: Not a directory"),
    ("{tmp}/a-file", "--out {tmp}/a-file is a file, not a folder"),
])
def test_an_unwritable_out_is_refused_in_one_line_before_any_work(tmp_path, out, reason):
    (tmp_path / "a-file").write_text("x")
    out = out.format(tmp=tmp_path)
    proc = _cli(*FLAGS, "--out", out, timeout=120)
    assert proc.returncode == 2
    assert reason.format(tmp=tmp_path) in _one_error_line(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing left behind


def test_device_cuda_without_cuda_is_one_line(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    proc = _cli(*FLAGS, "--device", "cuda", "--out", tmp_path / "run", timeout=120)
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr)
    assert "device 'cuda' is not available here: this torch build has no CUDA" in line
    assert not (tmp_path / "run").exists()


def _full_disk_at(monkeypatch, name: str, after: int):
    """Make the run's torch saves of ``name`` fail as on a full disk after ``after`` good ones."""
    import algos.checkpoint

    save, calls = algos.checkpoint.save_torch, []

    def failing(obj, path):
        if Path(path).name == name:
            calls.append(path)
            if len(calls) > after:
                raise OSError(28, "No space left on device", str(path))
        save(obj, path)

    monkeypatch.setattr(algos.checkpoint, "save_torch", failing)


def test_a_full_disk_keeps_the_last_checkpoint_and_no_half_written_one(tmp_path, monkeypatch,
                                                                       capsys):
    out = tmp_path / "run"
    # checkpoints at steps 0 and 120 (the first episode end after 100), not at 240
    _full_disk_at(monkeypatch, "replay.pt", after=2)
    assert main([*FLAGS, "--out", str(out)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert f"cannot write the run folder {out}: No space left on device (" in line
    assert "checkpoint.tmp/replay.pt)" in line
    assert "keeps its checkpoint at step 120: once that is fixed, resume with: " in line
    assert line.endswith(f"--out {out} --resume")
    assert not (out / "checkpoint.tmp").exists() and not (out / "checkpoint.old").exists()
    monkeypatch.undo()
    assert main([*FLAGS, "--out", str(out), "--resume"]) == 0  # once there is room again
    assert pd.read_csv(out / "progress.csv")["step"].tolist() == [0, 100, 200, 300, 400]


def test_a_full_disk_before_the_first_checkpoint_leaves_nothing_behind(tmp_path, monkeypatch,
                                                                       capsys):
    out = tmp_path / "new" / "run"
    _full_disk_at(monkeypatch, "replay.pt", after=0)
    assert main([*FLAGS, "--out", str(out)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line and "nothing of it is left in" in line
    assert list(tmp_path.iterdir()) == []  # the folders this command made are gone too
