"""The evaluation CLI reloads a saved actor and writes a GIF headless."""

import json
import os
import subprocess
import sys
from pathlib import Path

from PIL import Image

from algos.config import make_config
from algos.loop import train

ROOT = Path(__file__).resolve().parents[1]


def _trained_run(tmp_path, steps, eval_every):
    """A tiny saved Pendulum run (30-step episodes) to evaluate."""
    run = tmp_path / "run"
    cfg = make_config("td3", env="Pendulum-v1", steps=steps, warmup=100, eval_every=eval_every,
                      checkpoint_every=steps, eval_episodes=1, hidden=(8,), max_episode_steps=30)
    train(cfg, run, show_progress=False)
    return run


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
    assert (out / "actor.pt").read_bytes() == (run / "actor.pt").read_bytes()
    assert json.loads((out / "gif.json").read_text())["actor"] == "actor.pt"


def test_evaluate_rejects_a_folder_without_a_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "algos.evaluate", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "config.json" in proc.stderr
