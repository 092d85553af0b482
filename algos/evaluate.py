"""Evaluate a saved actor: ``python -m algos.evaluate RUN_DIR --episodes N [--gif out.gif]``.

Also home of ``evaluate_policy``, the deterministic evaluation the training loop runs.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

EVAL_STREAM = 1  # seed-sequence stream of evaluation episodes (training episodes use 0)


def episode_seed(run_seed: int, stream: int, index: int) -> int:
    """A reset seed for episode ``index`` of ``stream``; training (stream 0) and evaluation
    (stream 1) never share a seed, and each depends only on (run seed, stream, index)."""
    return int(np.random.SeedSequence([run_seed, stream, index]).generate_state(1)[0])


def evaluate_policy(policy: Callable[[np.ndarray], np.ndarray], env, episodes: int,
                    run_seed: int, frames: list | None = None) -> tuple[float, float]:
    """Mean and std of the raw return of ``episodes`` deterministic episodes. Every evaluation
    of a run uses the same reset seeds, so successive evaluations are comparable. A policy
    with a ``reset()`` method (one that keeps an episode history) is reset before each."""
    returns = []
    reset = getattr(policy, "reset", None)
    for k in range(episodes):
        obs, _ = env.reset(seed=episode_seed(run_seed, EVAL_STREAM, k))
        if reset is not None:
            reset()
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
            if frames is not None:
                frames.append(env.render())
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


def actor_path(run_dir: Path, which: str = "best") -> Path:
    return run_dir / ("best_actor.pt" if which == "best" else "actor.pt")


def load_actor(run_dir: Path, which: str = "best"):
    """The actor saved in ``run_dir`` (``best_actor.pt`` or ``actor.pt``) and its config."""
    import torch

    from algos.config import TD3Config
    from algos.loop import make_env
    from algos.networks import Actor

    cfg = TD3Config.from_dict(json.loads((run_dir / "config.json").read_text()))
    path = actor_path(run_dir, which)
    if not path.exists():
        raise FileNotFoundError(f"no {path.name} in {run_dir}; valid runs hold config.json "
                                "and best_actor.pt / actor.pt")
    env = make_env(cfg)
    space = env.action_space
    obs_dim, act_dim = env.observation_space.shape[0], space.shape[0]
    memory = (obs_dim + act_dim, cfg.memory_hidden) if uses_memory(cfg) else None
    actor = Actor(obs_dim, act_dim, cfg.hidden, torch.as_tensor(space.low),
                  torch.as_tensor(space.high), memory)
    actor.load_state_dict(torch.load(path, weights_only=True, map_location="cpu"))
    actor.eval()
    env.close()
    return actor, cfg


def uses_memory(cfg) -> bool:
    return cfg.memory == "lstm" and cfg.history > 0


class ActorPolicy:
    """A saved actor as a policy for :func:`evaluate_policy` (keeping the episode's history
    when the actor has memory)."""

    def __init__(self, actor, cfg, obs_dim: int, act_dim: int) -> None:
        from algos.memory import HistoryWindow

        self.actor, self.memory = actor, uses_memory(cfg)
        self.window = HistoryWindow(obs_dim, act_dim, cfg.history if self.memory else 0)

    def reset(self) -> None:
        self.window.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
            history = self.window.as_history(x.device) if self.memory else None
            action = self.actor(x, history)[0].numpy()
        self.window.push(obs, action)
        return action


def write_gif(frames: list, path: Path, fps: int = 50, every: int = 2,
              width: int | None = None) -> None:
    """Frames (H, W, 3 uint8) to an animated GIF with Pillow (matplotlib's own dependency):
    every ``every``-th frame, scaled down to ``width`` pixels (None: full size)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames[::every]]
    if width is not None and images and images[0].width > width:
        height = round(images[0].height * width / images[0].width)
        images = [im.resize((width, height), Image.Resampling.LANCZOS) for im in images]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=int(1000 * every / fps), loop=0, optimize=True)


def main(argv: list[str] | None = None) -> int:
    from algos.train import OneLineParser

    parser = OneLineParser(prog="python -m algos.evaluate", description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--actor", choices=("best", "final"), default="best")
    parser.add_argument("--gif", type=Path, default=None,
                        help="write the first episode as an animated GIF, with gif.json (its "
                             "return, length and this command) beside it")
    parser.add_argument("--gif-every", type=int, default=2, help="keep every Nth frame (2)")
    parser.add_argument("--gif-width", type=int, default=None,
                        help="scale the GIF down to this width in pixels (default: full size)")
    parser.add_argument("--export-actor", type=Path, default=None,
                        help="also copy the evaluated actor's weights to this file")
    parser.add_argument("--seed", type=int, default=None,
                        help="evaluation seed (default: the run's seed)")
    args = parser.parse_args(argv)
    if not (args.run_dir / "config.json").exists():
        parser.error(f"{args.run_dir} is not a run folder (no config.json)")
    if args.episodes <= 0:
        parser.error(f"--episodes must be positive, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.gif_every <= 0 or (args.gif_width is not None and args.gif_width <= 0):
        parser.error(f"--gif-every and --gif-width must be positive, got {args.gif_every} "
                     f"and {args.gif_width}")

    from algos.loop import make_env

    actor, cfg = load_actor(args.run_dir, args.actor)
    seed = cfg.seed if args.seed is None else args.seed
    env = make_env(cfg)
    policy = ActorPolicy(actor, cfg, env.observation_space.shape[0], env.action_space.shape[0])

    if args.export_actor is not None:
        args.export_actor.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(actor_path(args.run_dir, args.actor), args.export_actor)
    if args.gif is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        frames: list = []
        render_env = make_env(cfg, render_mode="rgb_array")
        ret, _ = evaluate_policy(policy, render_env, 1, seed, frames=frames)
        render_env.close()
        write_gif(frames, args.gif, every=args.gif_every, width=args.gif_width)
        actor_name = (os.path.relpath(args.export_actor, args.gif.parent)
                      if args.export_actor is not None else f"{args.actor} actor of {args.run_dir}")
        (args.gif.parent / "gif.json").write_text(json.dumps({
            "gif": args.gif.name, "seed": cfg.seed, "evaluation_seed": seed,
            "return": round(ret, 1), "length": len(frames), "actor": actor_name,
            "command": "python -m algos.evaluate " + shlex.join(sys.argv[1:] if argv is None else argv),
        }, indent=2) + "\n")
        print(f"wrote {args.gif} ({len(frames)} frames, return {ret:.1f}) and gif.json")
    mean, std = evaluate_policy(policy, env, args.episodes, seed)
    env.close()
    print(json.dumps({"env": cfg.env, "variant": cfg.variant, "actor": args.actor,
                      "episodes": args.episodes, "return_mean": round(mean, 3),
                      "return_std": round(std, 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
