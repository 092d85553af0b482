"""Bad input fails fast with one line naming the value and the valid choices."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from algos.config import ConfigError, TD3Config, make_config
from algos.settings_text import SettingTextError, parse_setting

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("flags, names", [
    (["--variant", "td4"], ["td4", "td3-fork-bc"]),
    (["--env", "BipedalWalker-v9"], ["BipedalWalker-v9", "BipedalWalker-v3"]),
    (["--init", "he"], ["he", "xavier, orthogonal, default"]),
    (["--warmup", "-5"], ["-5", ">= 0"]),
    (["--hidden", "400", "0"], ["400 0", "positive"]),
    (["--env", "CartPole-v1"], ["CartPole-v1", "Discrete", "Box"]),
    (["--update-schedule", "batch"], ["batch", "step, episode"]),
    (["--failure-rule", "coin"], ["coin", "bank, notebook"]),
    (["--bc-normalise", "every"], ["every", "q, all"]),
    (["--variant", "td3", "--fork"], ["'td3'", "fork off", "fork on", "td3-fork"]),
    (["--env", "bipedalwalker-v3"], ["(did you mean BipedalWalker-v3, "]),
    (["--lr", "fast"], ["--lr", "float", "'fast'"]),
    (["--buffer-size", "10", "--batch-size", "100"], ["batch_size 100", "buffer_size 10"]),
    (["--steps", "3000", "--eval-every", "1000"], ["warmup 10000 is above the step budget 3000"]),
    (["--device", "gpu"], ["'gpu'", "cpu, cuda"]),
])
def test_bad_input_fails_in_one_line_before_torch_loads(tmp_path, flags, names):
    # The command runs as `python -m algos.train`; on its exit the wrapper prints which heavy
    # modules were imported by then (stdout), so "before any expensive work" is checked
    # directly rather than by a wall-clock limit that a loaded machine would break.
    wrapper = ("import runpy, sys\n"
               "sys.argv = ['algos.train', *sys.argv[1:]]\n"
               "try:\n"
               "    runpy.run_module('algos.train', run_name='__main__', alter_sys=True)\n"
               "finally:\n"
               "    print(sorted(m for m in ('torch', 'ray') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", wrapper, "--out", str(tmp_path), *flags],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for name in names:
        assert name in lines[0]
    assert proc.stdout.strip() == "[]"  # neither torch nor Ray was imported
    assert not (tmp_path / "config.json").exists()


@pytest.mark.parametrize("module, flags, message", [
    ("bench", ["--steps", "0"], "--steps >= 1, got 2000 and 0"),
    ("bench", ["--variants", "td4"], "unknown variant 'td4'; valid: td3, "),
    ("bench.concurrency", ["--trials", "1"], "--trials must be >= 2"),
    ("bench.concurrency", ["--min-speedup", "0"], "--min-speedup must be > 0, got 0.0"),
    ("algos.evaluate", [str(ROOT / "reports" / "walker")], "is not a run folder"),
])
def test_the_other_commands_refuse_bad_input_in_one_line(tmp_path, module, flags, message):
    proc = subprocess.run([sys.executable, "-m", module, *flags, "--out", str(tmp_path)]
                          if module == "bench" else [sys.executable, "-m", module, *flags],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], proc.stderr
    assert not list(tmp_path.iterdir())


def test_presets_differ_only_in_fork_and_bc():
    base = make_config("td3").to_dict()
    for variant in ("td3-fork", "td3-bc", "td3-fork-bc"):
        diff = {k for k, v in make_config(variant).to_dict().items() if base[k] != v}
        assert diff <= {"variant", "fork", "bc"}
    study_agent = make_config("td3-fork-bc")
    assert (study_agent.init, study_agent.warmup, study_agent.hidden) == ("xavier", 10000, (400, 300))
    assert study_agent.reward_shaping and study_agent.failure_replay and study_agent.adaptive_weight


def test_config_round_trips_through_json():
    cfg = make_config("td3-bc", hidden=[256, 256], seed=3)
    assert TD3Config.from_dict(json.loads(cfg.to_json())) == cfg


def test_unknown_setting_is_named():
    with pytest.raises(ConfigError, match="'hiden'"):
        TD3Config.from_dict({"hiden": [1]})


def test_eval_every_alone_takes_a_checkpoint_interval_that_fits_it(tmp_path):
    from algos.train import build_parser, config_from_args

    args = build_parser().parse_args(["--out", str(tmp_path), "--eval-every", "2000"])
    cfg = config_from_args(args)
    assert (cfg.eval_every, cfg.checkpoint_every) == (2000, 6000)


def test_flags_override_the_preset(tmp_path):
    from algos.train import build_parser, config_from_args

    args = build_parser().parse_args(["--out", str(tmp_path), "--variant", "td3-fork", "--fork",
                                      "--no-reward-shaping", "--hidden", "256", "256"])
    cfg = config_from_args(args)
    assert cfg.fork and not cfg.bc and not cfg.reward_shaping and cfg.hidden == (256, 256)


def test_each_flag_says_what_its_setting_means_and_its_default():
    from algos.train import build_parser

    helps = {a.dest: a.help for a in build_parser()._actions}
    for f in dataclasses.fields(TD3Config):
        assert helps[f.name].startswith(f.metadata["help"] + " (default"), f.name
    assert helps["lr"].endswith("(default 0.0003)")
    assert helps["hidden"].endswith("(default 400 300)")
    assert helps["adaptive_weight"].endswith("(default on)")
    assert helps["max_episode_steps"].endswith("(default: the env's)")


@pytest.mark.parametrize("flags, item", [
    (["--lr", "1e-3"], "lr=1e-3"),
    (["--hidden", "64", "32"], "hidden=64,32"),
    (["--hidden", "64", "32"], "hidden=64-32"),
    (["--init", "orthogonal"], "init=orthogonal"),
    (["--target-return", "300"], "target_return=300"),
    (["--no-reward-shaping"], "reward_shaping=off"),
    (["--max-episode-steps", "500"], "max-episode-steps=500"),
])
def test_a_flag_and_set_read_a_setting_alike(tmp_path, flags, item):
    from ablations.studies import parse_set
    from algos.train import build_parser, given_settings

    args = build_parser().parse_args(["--out", str(tmp_path), *flags])
    assert given_settings(args) == parse_set([item])


@pytest.mark.parametrize("name, text, value", [
    ("fork", "Off", False), ("fork", "yes", True), ("steps", "none", None),
    ("target_return", "NULL", None), ("target_return", "300", 300.0), ("hidden", "400-300", (400, 300)),
    ("hidden", "64,", (64,)), ("hidden", ["256", "256"], (256, 256)), ("warmup", "7", 7),
    ("lr", "3e-4", 3e-4), ("init", "orthogonal", "orthogonal"),
])
def test_parse_setting_follows_the_fields_type(name, text, value):
    parsed = parse_setting(name, text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("name, text, bad, expected", [
    ("lr", "fast", "fast", "a float, e.g. lr=0.0003"),
    ("episodes", "many", "many", "an integer or none, e.g. episodes=1000"),
    ("hidden", ["64", "x"], "x", "integers joined by commas or dashes, e.g. hidden=400,300"),
    ("bc", "maybe", "maybe", "on or off (also true/false, yes/no, 1/0), e.g. bc=off"),
])
def test_parse_setting_names_the_bad_text_and_what_it_takes(name, text, bad, expected):
    with pytest.raises(SettingTextError) as error:
        parse_setting(name, text)
    assert (error.value.text, error.value.expected) == (bad, expected)
    assert str(error.value) == f"bad value {bad!r} for {name}: expected {expected}"


@pytest.mark.parametrize("variant, overrides, message", [
    ("td3", {"fork": True}, "variant 'td3' has fork off, but fork on was asked; use variant td3-fork"),
    ("td3-fork-bc", {"bc": False}, "has bc on, but bc off was asked; use variant td3-fork"),
    ("td3-fork-bc", {"fork": False, "bc": False}, "has fork on, bc on, but fork off, bc off was "
                                                  "asked; use variant td3"),
    ("td3", {"memory": "lstm"}, "memory none, but memory lstm was asked; use variant lstm-td3"),
    ("lstm-td3", {"bc": True}, "no variant has fork off, bc on, memory lstm; valid: td3, "),
])
def test_a_preset_overridden_against_itself_is_refused(variant, overrides, message):
    """The variant label always says what ran: FORK, BC and memory come from the preset."""
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        make_config(variant, **overrides)
    with pytest.raises(ConfigError, match="has fork on"):  # a saved config that lies, too
        TD3Config.from_dict({"variant": "td3-fork-bc", "fork": False})
    assert make_config(variant, **{k: v for k, v in make_config(variant).to_dict().items()
                                   if k in overrides}).variant == variant  # agreeing is fine
