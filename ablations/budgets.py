"""The budgets of the ablation studies, as data: how long each run is, how often it is
evaluated and checkpointed, and how many seeds a study runs (see ablations/README.md)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from algos.config import env_time_limit


@dataclass(frozen=True)
class Budget:
    name: str
    description: str
    seeds: int
    # env -> (steps, episodes); training stops at whichever limit comes first (None: no limit)
    limits: Mapping[str, tuple[int | None, int | None]]
    default_limits: tuple[int | None, int | None]  # any other env (e.g. Pendulum-v1 in tests)
    eval_every: int
    eval_episodes: int
    checkpoint_every: int
    max_episode_steps: int | None = None  # cap on every episode (train and eval); None: env's
    scale_warmup: bool = False  # warm-up x (steps / paper steps) so that it keeps its share

    def env_limits(self, env: str) -> tuple[int | None, int | None]:
        return self.limits.get(env, self.default_limits)

    def episode_cap(self, env: str) -> int | None:
        """The time limit this budget gives ``env``'s episodes: its cap where that is below
        the env's own limit, else None (the env's own). A cap never lengthens an episode:
        Pendulum-v1 keeps its 200 steps under the smoke budget's cap of 500."""
        if self.max_episode_steps is None:
            return None
        own = env_time_limit(env)
        return self.max_episode_steps if own is None or self.max_episode_steps < own else None


PAPER_LIMITS = {"BipedalWalker-v3": (1_000_000, 800), "BipedalWalkerHardcore-v3": (3_000_000, 1800)}
PAPER_DEFAULT_LIMITS = (1_000_000, None)

BUDGETS: dict[str, Budget] = {
    "smoke": Budget(
        "smoke", "a real but tiny run: 3000 steps, 2 seeds, episodes capped at 500 steps (an "
        "env's shorter limit is kept), 2 evaluation episodes every 1000 steps, warm-up scaled "
        "to its paper share",
        seeds=2, limits={}, default_limits=(3000, None), eval_every=1000, eval_episodes=2,
        checkpoint_every=1000, max_episode_steps=500, scale_warmup=True),
    "quick": Budget(
        "quick", "100k steps, 3 seeds, 10 evaluation episodes every 5000 steps",
        seeds=3, limits={}, default_limits=(100_000, None), eval_every=5000, eval_episodes=10,
        checkpoint_every=10_000),
    "paper": Budget(
        "paper", "the study's scale: BipedalWalker-v3 800 episodes or 1M steps, Hardcore 1800 "
        "episodes or 3M steps (whichever first), 5 seeds, 10 evaluation episodes every 5000 "
        "steps",
        seeds=5, limits=PAPER_LIMITS, default_limits=PAPER_DEFAULT_LIMITS, eval_every=5000,
        eval_episodes=10, checkpoint_every=25_000),
}


def paper_steps(env: str) -> int:
    return (PAPER_LIMITS.get(env) or PAPER_DEFAULT_LIMITS)[0]


def scaled_warmup(warmup: int, steps: int, env: str) -> int:
    """The warm-up that keeps the paper budget's warm-up/steps share at ``steps`` steps."""
    if warmup == 0:
        return 0
    return max(1, round(warmup * steps / paper_steps(env)))
