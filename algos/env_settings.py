"""What enters the replay buffer, in words: the settings made for the walkers, stated for
whichever env a run is on.

Three defaults come from BipedalWalker: reward shaping stores 5r and the walker's fall
penalty -100 as -5 (``fall_reward`` also marks a fall), and failure replay counts an episode
below a raw return of 250 (``success_return``) as failed. They apply unchanged on every
env, so that a setting means the same wherever it runs and every run made so far keeps its
meaning and its identity for ``--reuse``; what they do there is stated instead, once at the
start of each run (``algos.train``, ``ablations run``) and in each report's Setup. On
Pendulum-v1, whose returns lie below 0, every episode then counts as failed and is stored
(at its end, as failure replay stages it); on Hopper-v5 rewards are still stored x5. Set
``reward_shaping=off``, ``failure_replay=off``, ``success_return`` or ``fall_reward`` to
fit another env. Nothing here imports torch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from algos.config import TD3Config

WALKERS = ("BipedalWalker-v3", "BipedalWalkerHardcore-v3")
REPLAY_SETTINGS = ("reward_shaping", "fall_reward", "failure_replay", "failure_rule",
                   "failure_ratio", "success_return")


def replay_defaults() -> dict[str, Any]:
    """The replay settings' defaults, TD3Config's."""
    fields = TD3Config.__dataclass_fields__
    return {name: fields[name].default for name in REPLAY_SETTINGS}


def is_walker(env: str) -> bool:
    return env in WALKERS


def _number(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def replay_text(settings: Mapping[str, Any], varying: Sequence[str] = ()) -> str:
    """The replay settings in words; ``varying``: those that differ between arms."""
    fall, parts = _number(settings["fall_reward"]), []
    if "reward_shaping" in varying:
        parts.append(f"reward shaping by arm (on: rewards stored x5, {fall} as -5)")
    elif settings["reward_shaping"]:
        parts.append(f"rewards stored x5 and {fall} as -5 (reward shaping)")
    else:
        parts.append("rewards stored as the env gives them (no reward shaping)")
    failure = (f"an episode that fell (a terminal reward of {fall}) or returned below "
               f"{_number(settings['success_return'])} failed, "
               + (f"{settings['failure_ratio']} failures per kept success (bank rule)"
                  if settings["failure_rule"] == "bank"
                  else "a success kept on a coin flip while fall credits remain (notebook rule)"))
    tuned = [k for k in ("failure_rule", "failure_ratio", "success_return") if k in varying]
    if "failure_replay" in varying:
        parts.append(f"failure replay by arm (on: {failure})")
    elif settings["failure_replay"]:
        parts.append(f"failure replay: {failure}" + (f"; by arm: {', '.join(tuned)}"
                                                     if tuned else ""))
    else:
        parts.append("every episode stored (no failure replay)")
    return "; ".join(parts)


def walker_note(env: str, settings: Mapping[str, Any]) -> str:
    """On an env that is no walker, that these are the walkers' settings ("" otherwise)."""
    if is_walker(env) or not (settings["reward_shaping"] or settings["failure_replay"]):
        return ""
    return (f"{env} is no walker: these are BipedalWalker's settings, applied unchanged (set "
            "reward_shaping=off, failure_replay=off, success_return or fall_reward to fit it)")


def run_line(cfg: TD3Config) -> str:
    """What a run prints at its start: its replay settings and, off the walkers, whose they are."""
    settings = {name: getattr(cfg, name) for name in REPLAY_SETTINGS}
    note = walker_note(cfg.env, settings)
    return f"replay on {cfg.env}: {replay_text(settings)}" + (f". {note}" if note else "")


def plan_lines(configs: Sequence[TD3Config]) -> list[str]:
    """One line per env of a grid: its runs' replay settings, those that differ by arm named."""
    lines = []
    for env in dict.fromkeys(c.env for c in configs):
        of_env = [{k: getattr(c, k) for k in REPLAY_SETTINGS} for c in configs if c.env == env]
        varying = [k for k in REPLAY_SETTINGS if len({s[k] for s in of_env}) > 1]
        note = walker_note(env, {k: any(s[k] for s in of_env) if k in varying else of_env[0][k]
                                 for k in REPLAY_SETTINGS})
        lines.append(f"replay on {env}: {replay_text(of_env[0], varying)}"
                     + (f". {note}" if note else ""))
    return lines
