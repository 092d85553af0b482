"""The single source of every switch: a frozen, validated config and the variant presets.

Nothing here imports torch, so bad input is rejected in well under a second.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from algos import components
from algos.cli import one_of, similar_names, unknown_name

INIT_SCHEMES = ("xavier", "orthogonal", "default")
UPDATE_SCHEDULES = ("step", "episode")
DEVICES = ("cpu", "cuda")
MEMORIES = ("none", "lstm")
FAILURE_RULES = ("bank", "notebook")
PRESET_FLAGS = ("fork", "bc", "memory")  # what a variant preset fixes
CHECKPOINT_EVERY = 5000  # the default checkpoint interval is its eval interval's first multiple >= this
MAX_SEED = 2**32 - 1  # numpy's and most libraries' seed range; the tidy tables store it as int64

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


def _setting(default: Any, help: str, *, default_text: str | None = None,
             example: Any = None) -> Any:
    """A TD3Config field and what its flag's help says: ``help``, its meaning, then the
    default, or ``default_text`` where the default is no plain value ("the env's");
    ``example``: the value a parse error suggests where the default is None."""
    meta = {"help": help}
    if default_text is not None:
        meta["default_text"] = default_text
    if example is not None:
        meta["example"] = example
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class _CoreConfig:
    """The settings of the agent's core; :class:`TD3Config` adds the components' own."""

    # What to run
    env: str = _setting("BipedalWalker-v3", "any Gymnasium id with a Box action space")
    variant: str = _setting(
        "td3-fork-bc", f"preset of --fork/--bc/--memory: {', '.join(VARIANTS)}; a flag that "
        "contradicts it is refused")
    seed: int = _setting(0, "seeds torch, numpy, env resets and the action space")
    steps: int | None = _setting(1_000_000, "stop after this many env steps")
    episodes: int | None = _setting(
        None, "stop after this many episodes; whichever of steps/episodes comes first ends the run",
        default_text="no limit", example=1000)
    max_episode_steps: int | None = _setting(None, "time limit per episode",
                                             default_text="the env's", example=1000)
    eval_every: int = _setting(5000, "env steps between evaluations")
    eval_episodes: int = _setting(10, "deterministic episodes per evaluation")
    checkpoint_every: int | None = _setting(
        None, "env steps between checkpoints, a multiple of --eval-every",
        default_text=f"the smallest multiple of --eval-every at or above {CHECKPOINT_EVERY}",
        example=CHECKPOINT_EVERY)
    # The study's "solved" criterion: 300 over 100 episodes.
    target_return: float | None = _setting(
        None, "stop once the mean raw return of the last --target-window training episodes "
        "reaches this", default_text="never; the study's criterion is 300", example=300)
    target_window: int = _setting(100, "training episodes averaged for --target-return")

    # TD3 (Fujimoto et al. 2018)
    gamma: float = _setting(0.99, "discount")
    tau: float = _setting(0.005, "Polyak rate of the target networks")
    lr: float = _setting(3e-4, "Adam learning rate of every network")
    batch_size: int = _setting(100, "replay batch size")
    buffer_size: int = _setting(1_000_000, "replay capacity")
    exploration_noise: float = _setting(
        0.1, "std of the Gaussian exploration noise / action half-range")
    policy_noise: float = _setting(0.2, "std of the target smoothing noise / action half-range")
    noise_clip: float = _setting(0.5, "clip of the target smoothing noise / action half-range")
    policy_delay: int = _setting(2, "critic updates per actor and target update")
    hidden: tuple[int, ...] = _setting(
        (400, 300), "actor and critic hidden sizes; FORK used 256 256")
    init: str = _setting("xavier", "weight init: xavier (bias 0.001), orthogonal (gain sqrt 2) or "
                         "default, PyTorch's")
    warmup: int = _setting(10_000, "uniform-random steps before the policy acts and updates start")
    update_schedule: str = _setting(
        "step", "step: one update per env step; episode: after each episode as many as it had "
        "steps, or 100 critic-only ones if it was discarded")

    # FORK (Wei & Ying 2021)
    fork: bool = _setting(
        True, "FORK's system and reward networks and forward-looking actor loss, eq. 8",
        default_text="the variant's")
    system_hidden: tuple[int, ...] = _setting((400, 300), "system network hidden sizes")
    reward_hidden: tuple[int, ...] = _setting((256, 256), "reward network hidden sizes")
    fork_threshold: float = _setting(0.010, "FORK terms apply while the system loss is below this")
    fork_weight: float = _setting(0.6, "w0, the FORK weight")
    adaptive_weight: bool = _setting(
        True, "eq. 7: w = w0 (1 - clip(mean return of last 100 episodes / r0, 0, 1))")
    adaptive_target: float = _setting(
        300.0, "r0 of eq. 7; the FORK authors' BipedalWalker script used 320")

    # Behaviour cloning (TD3+BC) and every other actor-loss component: declared in
    # algos/components, their fields added below (TD3Config).

    # Memory (LSTM-TD3, Meng et al. 2021)
    memory: str = _setting(
        "none", "none, or lstm: an LSTM branch over the recent history in actor and critics",
        default_text="the variant's")
    history: int = _setting(
        5, "past (observation, action) pairs of the episode the memory branch reads; 0: no "
        "branch")
    memory_hidden: int = _setting(128, "width of the memory branch's Linear and LSTM")

    # What enters the replay buffer (the rules: algos.replay)
    reward_shaping: bool = _setting(True, "store 5r, and -100 as -5; logged returns stay raw")
    failure_replay: bool = _setting(
        True, "stage each episode and let --failure-rule decide whether it is stored")
    failure_ratio: int = _setting(5, "failed episodes per kept successful one, bank rule")
    failure_rule: str = _setting(
        "bank", "bank: each failure earns a credit, a success spends --failure-ratio; "
        "notebook: the FORK authors' Hardcore rule, where falls earn credits and a success "
        "enters on a coin flip while credits remain, costing 10")
    success_return: float = _setting(250.0, "an episode with a raw return below this failed")
    fall_reward: float = _setting(
        -100.0, "the env's fall penalty; a terminal step with it means the walker fell")

    # Where it runs
    device: str = _setting("cpu", "cpu or cuda")
    torch_threads: int = _setting(1, "torch intra-op threads")

    def __post_init__(self) -> None:
        # Lists arrive from JSON and Ray Tune; keep the dataclass hashable and comparable.
        for name in SIZE_SETTINGS:
            object.__setattr__(self, name, tuple(int(h) for h in getattr(self, name)))
        if self.checkpoint_every is None and _is_int(self.eval_every) and self.eval_every > 0:
            object.__setattr__(self, "checkpoint_every", default_checkpoint_every(self.eval_every))
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for name in SIZE_SETTINGS:
            d[name] = list(d[name])
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TD3Config:
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(unknown_name("setting", unknown[0], field_names()))
        return cls(**d)


def _component_field(s: components.Setting) -> tuple[str, type, Any]:
    return (s.name, s.kind, _setting(s.default, s.help, default_text=s.default_text))


# The core's fields, then each declared component's (algos/components), in declaration order.
TD3Config = dataclasses.make_dataclass(
    "TD3Config", [_component_field(s) for s in components.settings()], bases=(_CoreConfig,),
    frozen=True)
TD3Config.__module__ = __name__  # so that pickle (Ray, checkpoints) finds it here
TD3Config.__doc__ = """Every setting of one training run. Field names are the CLI flags
(``_`` -> ``-``); each field's type is how its value is written as text (see
:func:`algos.settings_text.parse_setting`). The actor-loss components' fields (``bc``,
``bc_alpha``, ...) come from their declarations in ``algos/components``."""


def default_checkpoint_every(eval_every: int) -> int:
    """The smallest multiple of ``eval_every`` at or above CHECKPOINT_EVERY (5000), so that
    ``--eval-every 2000`` alone checkpoints every 6000 steps."""
    return -(-CHECKPOINT_EVERY // eval_every) * eval_every


def field_names() -> list[str]:
    return [f.name for f in fields(TD3Config)]


# The fields written as sizes (tuple[int, ...]) and the switches (bool, or bool | None):
# what __post_init__, to_dict and validation treat apart. How every field is written as
# text: algos.settings_text.
_HINTS = typing.get_type_hints(TD3Config)
SIZE_SETTINGS = tuple(name for name, t in _HINTS.items() if typing.get_origin(t) is tuple)
SWITCHES = tuple(name for name, t in _HINTS.items() if bool in (t, *typing.get_args(t)))


def make_config(variant: str = "td3-fork-bc", **overrides: Any) -> TD3Config:
    """The preset ``variant`` with ``overrides`` applied on top (``None`` values are ignored
    except for ``steps``/``episodes``/``max_episode_steps``/``target_return``, where ``None``
    means no limit)."""
    if variant not in VARIANTS:
        raise ConfigError(unknown_name("variant", variant, VARIANTS))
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


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive_int(name: str, value: Any, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    _check(_is_int(value) and value > 0, f"{name} must be a positive integer, got {value!r}")


def _finite(name: str, value: Any, low: float = -math.inf, what: str = "a finite number",
            *, low_open: bool = False, allow_inf: bool = False) -> None:
    """``value`` is a number (not a bool, not NaN), finite unless ``allow_inf``, and at or
    above ``low`` (above it with ``low_open``)."""
    ok = (_is_number(value) and not math.isnan(value)
          and (allow_inf or math.isfinite(value))
          and (value > low if low_open else value >= low))
    _check(ok, f"{name} must be {what}, got {value!r}")


def _one_of(what: str, value: Any, valid: Sequence[str]) -> None:
    _check(value in valid, unknown_name(what, value, valid))


def validate(cfg: TD3Config) -> None:
    """Raise ConfigError with one line naming the first bad value and the valid ones: each
    setting alone (:func:`_validate_fields`), then the combinations that make a run unable
    to do what it asks (:func:`_validate_combinations`)."""
    _validate_choices(cfg)
    _validate_fields(cfg)
    _validate_combinations(cfg)


def _validate_choices(cfg: TD3Config) -> None:
    """The named choices and switches."""
    _one_of("variant", cfg.variant, tuple(VARIANTS))
    _one_of("init", cfg.init, INIT_SCHEMES)
    _one_of("update schedule", cfg.update_schedule, UPDATE_SCHEDULES)
    _one_of("memory", cfg.memory, MEMORIES)
    _one_of("failure rule", cfg.failure_rule, FAILURE_RULES)
    for s in components.settings():
        if s.choices is not None:
            _one_of(s.name.replace("_", " "), getattr(cfg, s.name), s.choices)
    _one_of("device", cfg.device, DEVICES)
    for name in SWITCHES:
        value = getattr(cfg, name)
        _check(isinstance(value, bool), f"{name} must be on or off (a bool), got {value!r}")
    mismatch = _preset_mismatch(cfg)
    _check(mismatch is None, mismatch or "")
    _check(isinstance(cfg.env, str) and cfg.env.strip() != "",
           f"env must be a Gymnasium id, got {cfg.env!r}")


def _validate_fields(cfg: TD3Config) -> None:
    """Each number within its own limits."""
    _check(_is_int(cfg.seed) and 0 <= cfg.seed <= MAX_SEED,
           f"seed must be an integer from 0 to {MAX_SEED}, got {cfg.seed!r}")
    for name in ("warmup", "history"):
        value = getattr(cfg, name)
        _check(_is_int(value) and value >= 0, f"{name} must be an integer >= 0, got {value!r}")
    for name in SIZE_SETTINGS:
        sizes = getattr(cfg, name)
        _check(
            len(sizes) > 0 and all(h > 0 for h in sizes),
            f"{name} sizes must be positive integers, got {' '.join(map(str, sizes)) or 'nothing'}",
        )
    _check(
        cfg.steps is not None or cfg.episodes is not None,
        "give --steps or --episodes (or both; training stops at whichever comes first)",
    )
    for name in ("steps", "episodes", "max_episode_steps"):
        _positive_int(name, getattr(cfg, name), allow_none=True)
    for name in ("eval_every", "eval_episodes", "checkpoint_every", "batch_size", "buffer_size",
                 "policy_delay", "failure_ratio", "torch_threads", "target_window",
                 "memory_hidden"):
        _positive_int(name, getattr(cfg, name))
    _finite("gamma", cfg.gamma, 0.0, "in [0, 1]")
    _check(cfg.gamma <= 1.0, f"gamma must be in [0, 1], got {cfg.gamma!r}")
    _finite("tau", cfg.tau, 0.0, "in (0, 1]", low_open=True)
    _check(cfg.tau <= 1.0, f"tau must be in (0, 1], got {cfg.tau!r}")
    _finite("lr", cfg.lr, 0.0, "a finite number > 0", low_open=True)
    for name in ("exploration_noise", "policy_noise", "noise_clip", "fork_weight"):
        _finite(name, getattr(cfg, name), 0.0, "a finite number >= 0")
    for s in components.settings():
        if s.low is not None:
            _finite(s.name, getattr(cfg, s.name), s.low, f"a finite number >= {s.low:g}")
    _finite("fork_threshold", cfg.fork_threshold, 0.0, "a number >= 0 (inf: always)",
            allow_inf=True)
    _finite("adaptive_target", cfg.adaptive_target, 0.0, "a finite number > 0", low_open=True)
    for name in ("success_return", "fall_reward"):
        _finite(name, getattr(cfg, name))
    if cfg.target_return is not None:
        _finite("target_return", cfg.target_return, what="a finite number or none")


def _validate_combinations(cfg: TD3Config) -> None:
    """Settings that are each valid but together leave a run unable to do what it asks:
    refused before any work, rather than found out after hours of a run that never learns."""
    _check(cfg.batch_size <= cfg.buffer_size,
           f"batch_size {cfg.batch_size} is above buffer_size {cfg.buffer_size}: the replay "
           "buffer would never hold a batch, so no update would run")
    if cfg.fork:
        _check(cfg.fork_threshold > 0,
               f"fork_threshold must be > 0 with FORK on, got {cfg.fork_threshold!r}: FORK's "
               "terms apply while the system loss is below it, which is never below 0")
        _check(cfg.fork_weight > 0,
               f"fork_weight must be > 0 with FORK on, got {cfg.fork_weight!r}: 0 removes "
               "FORK's actor terms (use a variant without fork)")
    for component in components.COMPONENTS:
        reason = component.check(cfg)
        _check(reason is None, reason or "")
    if cfg.steps is not None:
        _validate_step_budget(cfg, cfg.steps)
    _check(cfg.checkpoint_every % cfg.eval_every == 0,
           f"checkpoint_every must be a multiple of eval_every ({cfg.eval_every}), "
           f"got {cfg.checkpoint_every}")
    if cfg.target_return is not None and cfg.episodes is not None:
        _check(cfg.target_window <= cfg.episodes,
               f"target_window {cfg.target_window} is above the episode budget "
               f"{cfg.episodes}: the target needs a full window of episodes")


def _validate_step_budget(cfg: TD3Config, steps: int) -> None:
    """What must fit in a budget of ``steps`` env steps."""
    _check(cfg.eval_every <= steps,
           f"eval_every {cfg.eval_every} is above the step budget {steps}: no evaluation "
           "would fall between the first and the last; give a smaller --eval-every")
    _check(cfg.warmup <= steps,
           f"warmup {cfg.warmup} is above the step budget {steps}: the run would end in "
           "its random warm-up (warmup = steps runs the random policy alone)")
    if cfg.warmup < steps:  # the run asks for updates: they must be able to happen
        _check(cfg.batch_size <= steps,
               f"batch_size {cfg.batch_size} is above the step budget {steps}: the replay "
               "buffer would never hold a batch, so no update would run")
        _check(cfg.policy_delay <= steps - cfg.warmup,
               f"policy_delay {cfg.policy_delay} is above the {steps - cfg.warmup} steps after "
               f"warm-up: the actor would never be updated")
    if cfg.target_return is not None:
        _check(cfg.target_window <= steps,
               f"target_window {cfg.target_window} is above the step budget {steps}: the "
               "target needs a full window of episodes, each at least one step")


def env_time_limit(env_id: str) -> int | None:
    """The time limit Gymnasium registers for ``env_id`` (what ``gym.make`` applies by
    default), or None when it registers none or does not know the id."""
    import gymnasium as gym

    spec = gym.envs.registry.get(env_id)
    return None if spec is None else spec.max_episode_steps


def check_device(device: str) -> None:
    """Fail fast on ``cuda`` where torch cannot use CUDA (a CPU build, or no visible GPU).
    Imports torch, so only for ``cuda``: ``cpu`` is always there."""
    if device != "cuda":
        return
    import torch

    if not torch.cuda.is_available():
        why = ("this torch build has no CUDA" if torch.version.cuda is None
               else "no CUDA device is visible")
        raise ConfigError(f"device 'cuda' is not available here: {why} (torch "
                          f"{torch.__version__}); use --device cpu")


def check_env(env_id: str) -> None:
    """Fail fast on an env id Gymnasium does not know or an env without a Box action space."""
    import gymnasium as gym

    if env_id not in gym.envs.registry:
        close = similar_names(env_id, gym.envs.registry)
        hint = f" (did you mean {one_of(close)}?)" if close else ""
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

