"""The evaluation CLI reloads a saved actor and writes a GIF headless."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from PIL import Image

from algos.config import make_config
from algos.gif import GifRecorder
from algos.loop import train
from algos.rollout import evaluate_policy

ROOT = Path(__file__).resolve().parents[1]


def _trained_run(tmp_path, steps, eval_every):
    """A tiny saved Pendulum run (30-step episodes) to evaluate."""
    run = tmp_path / "run"
    cfg = make_config("td3", env="Pendulum-v1", steps=steps, warmup=100, eval_every=eval_every,
                      checkpoint_every=steps, eval_episodes=1, hidden=(8,), max_episode_steps=30)
    train(cfg, run, show_progress=False)
    return run


@pytest.mark.slow  # a training run, then evaluation with a GIF
def test_evaluate_saved_actor_and_gif(tmp_path):
    run = _trained_run(tmp_path, steps=300, eval_every=150)
    gif = tmp_path / "pendulum.gif"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(run), "--episodes", "2",
                           "--gif", str(gif)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["return_mean"] < 0
    with Image.open(gif) as image:
        assert image.n_frames == 15  # 30 steps, every 2nd frame
        assert image.size[0] >= 100
    meta = json.loads((tmp_path / "gif.json").read_text())
    assert meta["gif"] == "pendulum.gif" and meta["length"] == 30 and meta["seed"] == 0
    assert meta["command"].startswith("python -m algos.evaluate ")


@pytest.mark.slow  # a training run, then evaluation with a GIF
def test_gif_options_scale_skip_and_export_the_actor(tmp_path):
    run = _trained_run(tmp_path, steps=200, eval_every=100)
    out = tmp_path / "report"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(run), "--episodes", "1",
                           "--actor", "final", "--gif", str(out / "walker.gif"), "--gif-every",
                           "3", "--gif-width", "120", "--export-actor", str(out / "actor.pt")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    with Image.open(out / "walker.gif") as image:
        assert image.n_frames == 10 and image.size[0] == 120
    exported = torch.load(out / "actor.pt", weights_only=True)
    final = torch.load(run / "actor.pt", weights_only=True)
    assert exported["format"] == "walkbench-policy"
    assert exported["config"] == json.loads((run / "config.json").read_text())
    assert all(torch.equal(exported["state_dict"][k], final[k]) for k in final)
    assert json.loads((out / "gif.json").read_text())["actor"] == "actor.pt"

    # The exported file evaluates on its own, with the same return as its run folder.
    by_file = _evaluate(out / "actor.pt", "--episodes", "2")
    by_run = _evaluate(run, "--actor", "final", "--episodes", "2")
    assert by_file["return_mean"] == by_run["return_mean"]
    assert by_file["env"] == "Pendulum-v1" and by_file["actor"] == str(out / "actor.pt")


def _evaluate(*args) -> dict:
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_gif_frames_are_subsampled_while_the_episode_runs(tmp_path):
    """The recorder holds only the kept frames, as 1-byte palette images, and writes the GIF
    Pillow makes from every full-size frame subsampled afterwards."""
    env = gym.make("Pendulum-v1", render_mode="rgb_array", max_episode_steps=7)
    recorder = GifRecorder(every=3, width=64)
    everything = []

    class Both:
        def capture(self, env):
            recorder.capture(env)
            everything.append(env.render())

    evaluate_policy(lambda obs: np.zeros(1, np.float32), env, 1, 0, recorder=Both())
    env.close()
    assert recorder.steps == 7 and len(recorder.frames) == 3  # steps 1, 4, 7
    assert all(f.mode == "P" and f.size == (64, 64) for f in recorder.frames)
    recorder.save(tmp_path / "kept.gif")
    images = [Image.fromarray(f).resize((64, 64), Image.Resampling.LANCZOS)
              for f in everything[::3]]
    images[0].save(tmp_path / "all.gif", save_all=True, append_images=images[1:],
                   duration=60, loop=0, optimize=True)
    assert (tmp_path / "kept.gif").read_bytes() == (tmp_path / "all.gif").read_bytes()


def test_evaluate_rejects_a_folder_without_a_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "config.json" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_evaluate_names_a_file_that_is_no_policy(tmp_path):
    (tmp_path / "weights.pt").write_bytes(b"not a torch file")
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(tmp_path / "weights.pt")],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot read ") and "weights.pt" in lines[0]


@pytest.mark.parametrize("name, content", [("notes.pt", "hello world\n"),
                                           ("scores.csv", "variant,seed\ntd3,0\n")])
def test_evaluate_refuses_a_text_file_in_one_line(tmp_path, name, content):
    (tmp_path / name).write_text(content)
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(tmp_path / name)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "not a policy file" in lines[0], lines


def test_files_it_cannot_write_or_read_are_one_line_and_leave_nothing(tmp_path, monkeypatch,
                                                                      capsys):
    from algos.evaluate import main

    run = _trained_run(tmp_path, steps=300, eval_every=150)
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(run), "--gif",
                           "/sys/walkbench/x.gif"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("error: cannot write to --gif /sys/walkbench/x.gif: its folder")

    def full_disk(obj, f, *args, **kwargs):
        f.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    exported = tmp_path / "out" / "policy.pt"
    assert main([str(run), "--export-actor", str(exported)]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "error: cannot write or read a file: No space left on device"
    assert not (tmp_path / "out").exists()  # no half-written policy file, nor its new folder
    monkeypatch.undo()

    (run / "config.json").write_text("{not json")
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(run)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert f"cannot read {run / 'config.json'}: " in proc.stderr
