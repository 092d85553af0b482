"""Every TD3Config field's limits, walked one by one, and the combinations that leave a run
unable to do what it asks: each refused in one line naming the value, before any work."""

import dataclasses
import math

import pytest

from algos import components
from algos.config import MAX_SEED, VARIANTS, ConfigError, TD3Config, field_names, make_config

# Room on every side, so that each field can be pushed to its own limits alone.
BASE = dict(env="Pendulum-v1", steps=1000, warmup=100, eval_every=100, batch_size=10,
            buffer_size=1000)
INF, NAN = math.inf, math.nan

# field -> (values refused, values accepted: the limits themselves where there are limits)
LIMITS = {
    "env": (["", "  ", 3], ["Pendulum-v1"]),
    "variant": (["td4", ""], list(VARIANTS)),
    "seed": ([-1, MAX_SEED + 1, True, 1.5], [0, MAX_SEED]),
    "steps": ([0, -1, 2.5, True], [1000, 10**9]),
    "episodes": ([0, -3, 1.5], [None, 1, 10**6]),
    "max_episode_steps": ([0, -1, 1.5], [None, 1, 100_000]),
    "eval_every": ([0, -100, 1.5, 1001], [1, 100, 1000]),
    "eval_episodes": ([0, -1, 2.5], [1, 100]),
    "checkpoint_every": ([0, 150, -200], [None, 100, 10**9]),
    "target_return": ([INF, -INF, NAN, "300", True], [None, 300, -1e6, 0.5]),
    "target_window": ([0, -1, 1.5], [1, 100]),
    "gamma": ([-0.01, 1.01, NAN, INF, True], [0.0, 0.99, 1.0]),
    "tau": ([0.0, -0.1, 1.5, NAN], [1e-9, 0.005, 1.0]),
    "lr": ([0.0, -1e-3, INF, NAN, "fast"], [1e-12, 3e-4, 10.0]),
    "batch_size": ([0, -1, 1001], [1, 10, 1000]),
    "buffer_size": ([0, -5, 9], [10, 10**7]),
    "exploration_noise": ([-0.1, INF, NAN], [0.0, 0.1, 5.0]),
    "policy_noise": ([-0.1, INF, NAN], [0.0, 0.2]),
    "noise_clip": ([-0.5, INF, NAN], [0.0, 0.5]),
    "policy_delay": ([0, -2, 901], [1, 2, 900]),
    "hidden": ([(), (0,), (400, -300)], [(1,), (400, 300), (64, 64, 64)]),
    "init": (["he", ""], ["xavier", "orthogonal", "default"]),
    "warmup": ([-1, 1001, 1.5], [0, 100, 1000]),
    "update_schedule": (["batch"], ["step", "episode"]),
    "fork": (["yes", 1], [True]),
    "system_hidden": ([(), (0, 3)], [(1,), (400, 300)]),
    "reward_hidden": ([(), (-1,)], [(1,), (256, 256)]),
    "fork_threshold": ([0.0, -0.01, NAN], [1e-9, 0.01, INF]),
    "fork_weight": ([0.0, -0.6, INF, NAN], [1e-9, 0.6, 10.0]),
    "adaptive_weight": ([None, 0], [True, False]),
    "adaptive_target": ([0.0, -300.0, INF, NAN], [1e-9, 300.0]),
    "bc": (["on"], [True]),
    "bc_alpha": ([0.0, -2.5, INF, NAN], [1e-9, 2.5, 100.0]),
    "bc_normalise": (["every"], ["q", "all"]),
    "memory": (["gru", "lstm"], ["none"]),  # lstm: the td3-fork-bc preset has no memory
    "history": ([-1, 1.5], [0, 5, 100]),
    "memory_hidden": ([0, -128], [1, 128]),
    "reward_shaping": (["off", 0], [True, False]),
    "failure_replay": ([1], [True, False]),
    "failure_ratio": ([0, -5, 2.5], [1, 5]),
    "failure_rule": (["coin"], ["bank", "notebook"]),
    "success_return": ([INF, NAN, None], [-1e9, 250.0, 0]),
    "fall_reward": ([-INF, NAN], [-100.0, 0.0]),
    "device": (["gpu", "cuda:0", ""], ["cpu", "cuda"]),
    "torch_threads": ([0, -1], [1, 64]),
}




def _declared_limits(s):
    """A declared component setting's limits, read from its declaration (algos.components)."""
    if s.choices:
        return ([f"not-{s.choices[0]}", ""], list(s.choices))
    if s.kind is bool:
        return (["on", 1], [True, False])
    if s.low is not None:
        return ([s.low - 1, INF, NAN], [s.low, s.low + 1])
    return ([], [s.default])


LIMITS.update({s.name: _declared_limits(s) for s in components.settings() if s.name not in LIMITS})


def _with(name, value):
    if name == "variant":
        return make_config(value, **BASE)
    extra = {"checkpoint_every": None} if name == "eval_every" else {}  # the default follows it
    return dataclasses.replace(make_config("td3-fork-bc", **BASE), **{name: value, **extra})


def test_every_field_has_its_limits_walked():
    assert sorted(LIMITS) == sorted(field_names())


@pytest.mark.parametrize("name, value", [(n, v) for n, (bad, _) in LIMITS.items() for v in bad],
                         ids=lambda x: repr(x))
def test_a_value_outside_its_limits_is_refused_naming_it(name, value):
    with pytest.raises(ConfigError) as err:
        _with(name, value)
    message = str(err.value)
    assert "\n" not in message
    assert name.replace("_", " ") in message or name in message, message
    if not (isinstance(value, (str, tuple)) or value is None):
        assert repr(value) in message or str(value) in message, message


@pytest.mark.parametrize("name, value", [(n, v) for n, (_, good) in LIMITS.items() for v in good],
                         ids=lambda x: repr(x))
def test_a_value_at_its_limits_is_accepted(name, value):
    cfg = _with(name, value)
    if name != "checkpoint_every" or value is not None:
        assert getattr(cfg, name) == (tuple(value) if isinstance(value, tuple) else value)


@pytest.mark.parametrize("overrides, words", [
    (dict(buffer_size=10, batch_size=100, steps=257_000, warmup=1000, eval_every=1000),
     ["batch_size 100 is above buffer_size 10", "no update"]),
    (dict(steps=3000, warmup=10_000), ["warmup 10000 is above the step budget 3000"]),
    (dict(steps=500, eval_every=1000, checkpoint_every=None),
     ["eval_every 1000 is above the step budget 500"]),
    (dict(steps=50, warmup=10, eval_every=50, batch_size=100),
     ["batch_size 100 is above the step budget 50"]),
    (dict(steps=1000, warmup=990, policy_delay=20), ["policy_delay 20", "never be updated"]),
    (dict(target_return=300.0, episodes=50, target_window=100),
     ["target_window 100 is above the episode budget 50"]),
    (dict(target_return=300.0, target_window=2000), ["target_window 2000", "step budget 1000"]),
    (dict(eval_every=300, checkpoint_every=1000), ["multiple of eval_every (300)", "1000"]),
    (dict(steps=None, episodes=None), ["give --steps or --episodes"]),
    (dict(fork_threshold=0.0), ["fork_threshold must be > 0 with FORK on"]),
    (dict(bc_alpha=0.0), ["bc_alpha must be > 0 with BC on"]),
])
def test_settings_that_together_cannot_run_are_refused(overrides, words):
    with pytest.raises(ConfigError) as err:
        make_config("td3-fork-bc", **{**BASE, **overrides})
    for w in words:
        assert w in str(err.value), str(err.value)


@pytest.mark.parametrize("variant, overrides", [
    ("td3-fork-bc", dict(steps=100, warmup=100, batch_size=1000)),  # all random: no update asked
    ("td3-fork-bc", dict(steps=100, warmup=100, eval_every=100, policy_delay=50)),
    ("td3-fork-bc", dict(steps=None, episodes=20, eval_every=10**6)),  # no step budget to compare
    ("td3-fork-bc", dict(target_return=-100.0, steps=None, episodes=100, target_window=100)),
    ("td3", dict(fork_threshold=0.0, fork_weight=0.0, bc_alpha=0.0)),  # FORK and BC off
])
def test_their_neighbours_within_the_limits_run(variant, overrides):
    make_config(variant, **{**BASE, **overrides})


def test_the_checkpoint_interval_defaults_to_a_multiple_of_the_eval_interval():
    assert TD3Config().checkpoint_every == 5000
    for eval_every, expected in ((2000, 6000), (1000, 5000), (5000, 5000), (7000, 7000),
                                 (1, 5000), (4999, 9998)):
        cfg = make_config("td3", eval_every=eval_every)
        assert cfg.checkpoint_every == expected, eval_every
    cfg = make_config("td3", eval_every=2000, checkpoint_every=4000)  # given: kept
    assert cfg.checkpoint_every == 4000
    assert TD3Config.from_dict(cfg.to_dict()) == cfg  # stored as the number it resolved to
