"""Episodes in an env: the env a run's settings name, the reset seed of every episode, and
the deterministic evaluation that training (``algos.loop``) and ``algos.evaluate`` run.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from algos.config import TD3Config

# The seed-sequence streams of episode_seed.
TRAIN_STREAM = 0
EVAL_STREAM = 1


def make_env(cfg: TD3Config, render_mode: str | None = None) -> gym.Env:
    """The env ``cfg`` names, with its time limit; a BipedalWalker gets a fresh Box2D world
    at every reset (:class:`FreshBox2DWorld`)."""
    kwargs = {"render_mode": render_mode} if render_mode else {}
    if cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    env = gym.make(cfg.env, **kwargs)
    return FreshBox2DWorld(env) if FreshBox2DWorld.applies(env) else env


class FreshBox2DWorld(gym.Wrapper):
    """Gymnasium's BipedalWalker (Hardcore too) keeps one Box2D world for all its episodes,
    and a world that has simulated earlier episodes orders its contacts otherwise than a new
    one (its broad-phase tree reuses their nodes), so an episode's trajectory drifts with
    the episodes before it: a resumed run's new env, the same seed and actions, walks
    another path. With a new world at every reset, as LunarLander already makes one, an
    episode depends on its reset seed and its actions alone. The first episode of an env is
    unchanged (its world is new anyway)."""

    @staticmethod
    def applies(env: gym.Env) -> bool:
        from gymnasium.envs.box2d.bipedal_walker import BipedalWalker

        return isinstance(env.unwrapped, BipedalWalker)

    def reset(self, **kwargs):
        import Box2D

        walker = self.env.unwrapped
        walker._destroy()  # the bodies of the last episode, from the world that holds them
        walker.world = Box2D.b2World()  # as BipedalWalker.__init__ makes it
        return self.env.reset(**kwargs)


def episode_seed(run_seed: int, stream: int, index: int) -> int:
    """A reset seed for episode ``index`` of ``stream``; training (stream 0) and evaluation
    (stream 1) never share a seed, and each depends only on (run seed, stream, index)."""
    return int(np.random.SeedSequence([run_seed, stream, index]).generate_state(1)[0])


def evaluate_policy(policy: Callable[[np.ndarray], np.ndarray], env, episodes: int,
                    run_seed: int, recorder=None) -> tuple[float, float]:
    """Mean and std of the raw return of ``episodes`` deterministic episodes. Every evaluation
    of a run uses the same reset seeds, so successive evaluations are comparable. A policy
    with a ``reset()`` method (one that keeps an episode history) is reset before each.
    ``recorder`` (an ``algos.gif.GifRecorder``) sees the env after every step."""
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
            if recorder is not None:
                recorder.capture(env)
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))
