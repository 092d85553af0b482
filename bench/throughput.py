"""Env steps/s of one variant's training loop, the time inside its updates, and its floor.

The loop runs on BipedalWalker-v3 at the paper's settings (batch 100, 400-300, one update
per env step, 1 torch thread), after a warm-up that fills the replay buffer. FORK's actor
terms are forced on (``fork_threshold`` = inf) so the FORK variants are timed in their
steady state, where the system model is accurate enough for them to apply.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from algos.config import VARIANTS, make_config
from algos.loop import Trainer
from bench.floor import flops, time_gemms, update_gemms

MEMORY_SHARE = 3  # LSTM variants: windows of steps // 3 (they run ~5x slower)


class _TimedEnv:
    """Forwards to an env and times its ``step`` calls (the env part of the floor is the env
    step along the trajectories the run actually takes)."""

    def __init__(self, env) -> None:
        self._env = env
        self.reset_timer()

    def reset_timer(self) -> None:
        self.seconds, self.calls = 0.0, 0

    def mean(self) -> float:
        return self.seconds / max(self.calls, 1)

    def step(self, action):
        t0 = time.perf_counter()
        out = self._env.step(action)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out

    def __getattr__(self, name):
        return getattr(self._env, name)


class _TimedTrainer(Trainer):
    """The training loop as :class:`algos.loop.Trainer` runs it, adding up the time spent in
    its updates (:meth:`update`) and in its env steps (a :class:`_TimedEnv`)."""

    def __init__(self, cfg, device: str) -> None:
        super().__init__(cfg, Path("/nonexistent"), show_progress=False)
        self.env = _TimedEnv(self.env)
        self._sync = device == "cuda"
        self.reset_timers()

    def reset_timers(self) -> None:
        self.env.reset_timer()
        self.update_seconds, self.update_calls = 0.0, 0

    def update(self, critic_only: bool = False) -> None:
        t0 = time.perf_counter()
        super().update(critic_only)
        if self._sync:
            torch.cuda.synchronize()
        self.update_seconds += time.perf_counter() - t0
        self.update_calls += 1


def bench_variant(variant: str, warmup: int, steps: int, device: str) -> dict:
    """One variant's row of the table: the best of two windows of ``steps`` env steps."""
    if VARIANTS[variant]["memory"] != "none":  # keeps make bench under 10 minutes
        steps = max(1, steps // MEMORY_SHARE)
    # Only the loop is timed: no evaluations or checkpoints fall in it, and a trainer
    # outside Trainer.run writes no rows. run_steps gives the steps; the episode limit only
    # leaves the config a budget that no evaluation interval exceeds.
    cfg = make_config(variant, env="BipedalWalker-v3", steps=None, episodes=10**9,
                      warmup=warmup, eval_every=10**9, checkpoint_every=10**9,
                      fork_threshold=float("inf"), torch_threads=1, device=device)
    trainer = _TimedTrainer(cfg, device)
    trainer.run_steps(warmup)  # random actions fill the buffer, no updates
    for _ in range(50):  # allocator and optimizer state warm
        trainer.update()
    # The update is timed inside the loop, over every update of the window: the same updates
    # (same buffer, same cache state) as the whole step, so it is a part of the step's time.
    # Best of two windows of `steps` steps: the first can pay one-off costs.
    windows = []
    for _ in range(2):
        trainer.reset_timers()
        step0, t0 = trainer.step, time.perf_counter()
        trainer.run_steps(steps)
        windows.append((time.perf_counter() - t0, trainer.step - step0, trainer.env.mean(),
                        trainer.update_seconds / max(trainer.update_calls, 1)))
    loop_seconds, loop_steps, env_time, update_seconds = min(windows, key=lambda w: w[0] / w[1])
    trainer.close()

    obs_dim = trainer.env.observation_space.shape[0]
    act_dim = trainer.env.action_space.shape[0]
    every, actor_step = update_gemms(cfg, obs_dim, act_dim)
    gemm_seconds = time_gemms(every) + time_gemms(actor_step) / cfg.policy_delay
    update_flops = flops(every) + flops(actor_step) / cfg.policy_delay
    floor = gemm_seconds + env_time
    per_step = loop_seconds / loop_steps
    return {
        "variant": variant, "steps_per_sec": loop_steps / loop_seconds,
        "ms_per_step": 1e3 * per_step, "ms_per_update": 1e3 * update_seconds,
        "env_ms_per_step": 1e3 * env_time, "update_mflop": update_flops / 1e6,
        "gemm_floor_ms": 1e3 * gemm_seconds, "floor_ms": 1e3 * floor,
        "gemm_gflops": update_flops / gemm_seconds / 1e9,
        "pct_of_floor": 100.0 * floor / per_step, "measured_steps": loop_steps,
    }
