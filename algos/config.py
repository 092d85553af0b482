"""The single source of every switch: a frozen, validated config and the variant presets.

Nothing here imports torch, so bad input is rejected in well under a second.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
from dataclasses import dataclass, fields
from typing import Any

INIT_SCHEMES = ("xavier", "orthogonal", "default")
UPDATE_SCHEDULES = ("step", "episode")
DEVICES = ("cpu", "cuda")
MEMORIES = ("none", "lstm")
FAILURE_RULES = ("bank", "notebook")
BC_NORMALISATIONS = ("q", "all")
PRESET_FLAGS = ("fork", "bc", "memory")  # what a variant preset fixes

# The presets differ only in FORK, BC and memory; every other default is the study's final
# agent (xavier, warm-up 10000, 400-300, shaping, failure replay, adaptive weight), so an
# ablation flips exactly one switch away from it.
VARIANTS: dict[str, dict[str, Any]] = {
    "td3": {"fork": False, "bc": False, "memory": "none"},
    "td3-fork": {"fork": True, "bc": False, "memory": "none"},
    "td3-bc": {"fork": False, "bc": True, "memory": "none"},
    "td3-fork-bc": {"fork": True, "bc": True, "memory": "none"},
    # LSTM-TD3 (the study's future work): the same agents with a memory branch.
    "lstm-td3": {"fork": False, "bc": False, "memory": "lstm"},
    "lstm-td3-fork": {"fork": True, "bc": False, "memory": "lstm"},
    "lstm-td3-fork-bc": {"fork": True, "bc": True, "memory": "lstm"},
}
FEED_FORWARD_VARIANTS = tuple(k for k, v in VARIANTS.items() if v["memory"] == "none")


class ConfigError(ValueError):
    """An invalid setting; the message is one line naming the value and the valid ones."""


@dataclass(frozen=True)
class TD3Config:
    """Every setting of one training run. Field names are the CLI flags (``_`` -> ``-``)."""

    # What to run
    env: str = "BipedalWalker-v3"
    variant: str = "td3-fork-bc"
    seed: int = 0
    steps: int | None = 1_000_000
    episodes: int | None = None
    max_episode_steps: int | None = None
    eval_every: int = 5000
    eval_episodes: int = 10
    checkpoint_every: int = 5000
    # Stop early once the mean raw return of the last `target_window` training episodes
    # reaches this (the study's "solved" criterion: 300 over 100 episodes); None: never.
    target_return: float | None = None
    target_window: int = 100

    # TD3 (Fujimoto et al. 2018)
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    batch_size: int = 100
    buffer_size: int = 1_000_000
    exploration_noise: float = 0.1
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    hidden: tuple[int, ...] = (400, 300)
    init: str = "xavier"
    warmup: int = 10_000
    update_schedule: str = "step"

    # FORK (Wei & Ying 2021)
    fork: bool = True
    system_hidden: tuple[int, ...] = (400, 300)
    reward_hidden: tuple[int, ...] = (256, 256)
    fork_threshold: float = 0.010
    fork_weight: float = 0.6
    adaptive_weight: bool = True
    adaptive_target: float = 300.0

    # Behaviour cloning (TD3+BC, Fujimoto & Gu 2021)
    bc: bool = True
    bc_alpha: float = 2.5
    # q: lambda scales -Q1(s, pi(s)) alone (TD3+BC); all: every Q and reward term of eq. 9,
    # FORK's included, so BC keeps its relative strength with FORK on
    bc_normalise: str = "q"

    # Memory (LSTM-TD3, Meng et al. 2021): an LSTM branch over the last `history`
    # (observation, action) pairs of the episode in the actor and both critics
    memory: str = "none"
    history: int = 5
    memory_hidden: int = 128

    # What enters the replay buffer
    reward_shaping: bool = True
    failure_replay: bool = True
    failure_ratio: int = 5
    # bank: every failed episode earns a credit, a success needs and spends failure_ratio of
    # them; notebook: the FORK authors' Hardcore rule (only falls earn credits, a success
    # enters on a coin flip while credits remain and costs 10); see algos.replay
    failure_rule: str = "bank"
    success_return: float = 250.0
    fall_reward: float = -100.0

    # Where it runs
    device: str = "cpu"
    torch_threads: int = 1

    def __post_init__(self) -> None:
        # Lists arrive from JSON and Ray Tune; keep the dataclass hashable and comparable.
        for name in ("hidden", "system_hidden", "reward_hidden"):
            object.__setattr__(self, name, tuple(int(h) for h in getattr(self, name)))
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for name in ("hidden", "system_hidden", "reward_hidden"):
            d[name] = list(d[name])
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TD3Config:
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(f"unknown setting {unknown[0]!r}; valid: {', '.join(field_names())}")
        return cls(**d)


def field_names() -> list[str]:
    return [f.name for f in fields(TD3Config)]


def make_config(variant: str = "td3-fork-bc", **overrides: Any) -> TD3Config:
    """The preset ``variant`` with ``overrides`` applied on top (``None`` values are ignored
    except for ``steps``/``episodes``/``max_episode_steps``/``target_return``, where ``None``
    means no limit)."""
    if variant not in VARIANTS:
        raise ConfigError(f"unknown variant {variant!r}; valid: {', '.join(VARIANTS)}")
    settings: dict[str, Any] = {"variant": variant, **VARIANTS[variant]}
    settings.update(overrides)
    return TD3Config.from_dict(settings)


def _preset_mismatch(cfg: TD3Config) -> str | None:
    """One line saying how ``cfg``'s FORK/BC/memory flags contradict its variant's preset,
    or None when they agree (the variant label never lies about what ran)."""
    preset = VARIANTS[cfg.variant]
    wrong = [f for f in PRESET_FLAGS if getattr(cfg, f) != preset[f]]
    if not wrong:
        return None

    def show(name: str, value: Any) -> str:
        return f"{name} {'on' if value is True else 'off' if value is False else value}"

    flags = {f: getattr(cfg, f) for f in PRESET_FLAGS}
    match = [k for k, v in VARIANTS.items() if v == flags]
    fix = (f"use variant {match[0]}" if match
           else f"no variant has {', '.join(show(f, v) for f, v in flags.items())}; "
                f"valid: {', '.join(VARIANTS)}")
    return (f"variant {cfg.variant!r} has {', '.join(show(f, preset[f]) for f in wrong)}, "
            f"but {', '.join(show(f, flags[f]) for f in wrong)} was asked; {fix}")


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def _positive_int(name: str, value: Any, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    _check(
        isinstance(value, int) and not isinstance(value, bool) and value > 0,
        f"{name} must be a positive integer, got {value!r}",
    )


def validate(cfg: TD3Config) -> None:
    """Raise ConfigError with one line naming the first bad value and the valid ones."""
    _check(cfg.variant in VARIANTS, f"unknown variant {cfg.variant!r}; valid: {', '.join(VARIANTS)}")
    _check(cfg.init in INIT_SCHEMES, f"unknown init {cfg.init!r}; valid: {', '.join(INIT_SCHEMES)}")
    _check(
        cfg.update_schedule in UPDATE_SCHEDULES,
        f"unknown update schedule {cfg.update_schedule!r}; valid: {', '.join(UPDATE_SCHEDULES)}",
    )
    _check(cfg.memory in MEMORIES, f"unknown memory {cfg.memory!r}; valid: {', '.join(MEMORIES)}")
    mismatch = _preset_mismatch(cfg)
    _check(mismatch is None, mismatch or "")
    _check(
        cfg.failure_rule in FAILURE_RULES,
        f"unknown failure rule {cfg.failure_rule!r}; valid: {', '.join(FAILURE_RULES)}",
    )
    _check(
        cfg.bc_normalise in BC_NORMALISATIONS,
        f"unknown bc normalise {cfg.bc_normalise!r}; valid: {', '.join(BC_NORMALISATIONS)}",
    )
    _check(
        isinstance(cfg.history, int) and not isinstance(cfg.history, bool) and cfg.history >= 0,
        f"history must be an integer >= 0, got {cfg.history!r}",
    )
    _positive_int("memory_hidden", cfg.memory_hidden)
    _check(cfg.device in DEVICES, f"unknown device {cfg.device!r}; valid: {', '.join(DEVICES)}")
    _check(isinstance(cfg.env, str) and cfg.env != "", f"env must be a Gymnasium id, got {cfg.env!r}")
    _check(
        isinstance(cfg.warmup, int) and not isinstance(cfg.warmup, bool) and cfg.warmup >= 0,
        f"warmup must be an integer >= 0, got {cfg.warmup!r}",
    )
    _check(isinstance(cfg.seed, int) and cfg.seed >= 0, f"seed must be an integer >= 0, got {cfg.seed!r}")
    for name in ("hidden", "system_hidden", "reward_hidden"):
        sizes = getattr(cfg, name)
        _check(
            len(sizes) > 0 and all(h > 0 for h in sizes),
            f"{name} sizes must be positive integers, got {' '.join(map(str, sizes)) or 'nothing'}",
        )
    _check(
        cfg.steps is not None or cfg.episodes is not None,
        "give --steps or --episodes (or both; training stops at whichever comes first)",
    )
    _positive_int("steps", cfg.steps, allow_none=True)
    _positive_int("episodes", cfg.episodes, allow_none=True)
    _positive_int("max_episode_steps", cfg.max_episode_steps, allow_none=True)
    for name in ("eval_every", "eval_episodes", "checkpoint_every", "batch_size", "buffer_size",
                 "policy_delay", "failure_ratio", "torch_threads", "target_window"):
        _positive_int(name, getattr(cfg, name))
    _check(0.0 <= cfg.gamma <= 1.0, f"gamma must be in [0, 1], got {cfg.gamma!r}")
    _check(0.0 < cfg.tau <= 1.0, f"tau must be in (0, 1], got {cfg.tau!r}")
    _check(cfg.lr > 0, f"lr must be > 0, got {cfg.lr!r}")
    for name in ("exploration_noise", "policy_noise", "noise_clip", "fork_weight",
                 "fork_threshold", "bc_alpha"):
        _check(getattr(cfg, name) >= 0, f"{name} must be >= 0, got {getattr(cfg, name)!r}")
    _check(
        cfg.target_return is None or (isinstance(cfg.target_return, (int, float))
                                      and not isinstance(cfg.target_return, bool)),
        f"target_return must be a number or None, got {cfg.target_return!r}",
    )
    _check(cfg.adaptive_target > 0, f"adaptive_target must be > 0, got {cfg.adaptive_target!r}")
    _check(
        cfg.checkpoint_every % cfg.eval_every == 0,
        f"checkpoint_every must be a multiple of eval_every ({cfg.eval_every}), "
        f"got {cfg.checkpoint_every}",
    )


def similar_names(name: str, valid, n: int = 3) -> list[str]:
    """The valid names closest to a mistyped one (difflib, ignoring case), best first."""
    by_lower = {str(v).lower(): str(v) for v in valid}
    return [by_lower[m] for m in difflib.get_close_matches(str(name).lower(), by_lower, n=n)]


def _one_of(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def check_env(env_id: str) -> None:
    """Fail fast on an env id Gymnasium does not know or an env without a Box action space."""
    import gymnasium as gym

    if env_id not in gym.envs.registry:
        close = similar_names(env_id, gym.envs.registry)
        hint = f" (did you mean {_one_of(close)}?)" if close else ""
        raise ConfigError(
            f"unknown env {env_id!r}{hint}; any Gymnasium id with a Box action space works, "
            "e.g. BipedalWalker-v3, BipedalWalkerHardcore-v3, Pendulum-v1"
        )
    env = gym.make(env_id)
    try:
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise ConfigError(
                f"env {env_id!r} has a {type(space).__name__} action space; TD3 needs a "
                "continuous Box action space (e.g. BipedalWalker-v3, Pendulum-v1)"
            )
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise ConfigError(
                f"env {env_id!r} has a {type(env.observation_space).__name__} observation space; "
                "a flat Box observation space is needed"
            )
    finally:
        env.close()

