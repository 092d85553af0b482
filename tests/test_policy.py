"""The policy file: self-describing, weights_only-loadable, and the same actions as the agent."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from algos import Policy
from algos.agent import TD3Agent
from algos.config import VARIANTS, make_config
from algos.policy import PolicyFileError
from algos.rollout import EVAL_STREAM, episode_seed

ROOT = Path(__file__).resolve().parents[1]
WALKER_ACTORS = [ROOT / "reports/walker/actor_seed0.pt", ROOT / "reports/walker/actor_seed1.pt"]
OBS_DIM, ACT_DIM = 3, 2
LOW, HIGH = np.array([-2.0, -0.5], np.float32), np.array([2.0, 1.5], np.float32)


def _agent(variant: str) -> TD3Agent:
    torch.manual_seed(0)
    cfg = make_config(variant, env="Pendulum-v1", hidden=(8, 8), system_hidden=(8,),
                      reward_hidden=(8,), memory_hidden=4, history=3)
    return TD3Agent(cfg, OBS_DIM, ACT_DIM, LOW, HIGH)


def _episode(rng, n=6):
    return [rng.normal(size=OBS_DIM).astype(np.float32) for _ in range(n)]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_saved_policy_acts_as_the_agent_every_variant(tmp_path, variant):
    agent = _agent(variant)
    path = tmp_path / "policy.pt"
    agent.policy().save(path)
    loaded = Policy.load(path)
    rng = np.random.default_rng(1)
    for _ in range(2):  # two episodes: reset() must forget the first one's history
        window = agent.new_window()
        loaded.reset()
        for obs in _episode(rng):
            expected = agent.act(obs, window)
            window.push(obs, expected)
            action, state = loaded.predict(obs, deterministic=True)
            assert state is None
            assert action.dtype == np.float32 and action.shape == (ACT_DIM,)
            np.testing.assert_array_equal(action, expected)
            assert np.all(action >= LOW) and np.all(action <= HIGH)
    assert loaded.uses_memory == (VARIANTS[variant]["memory"] == "lstm")


def test_memory_policy_reads_its_own_history(tmp_path):
    """With memory the same observation gets another action once the history differs, and
    the same one again after reset()."""
    agent = _agent("lstm-td3")
    agent.policy().save(tmp_path / "p.pt")
    policy = Policy.load(tmp_path / "p.pt")
    obs = np.ones(OBS_DIM, np.float32)
    first = policy(obs)
    second = policy(obs)
    assert not np.array_equal(first, second)
    policy.reset()
    np.testing.assert_array_equal(policy(obs), first)
    policy(obs)  # SB3's episode_start flag resets the history as reset() does
    np.testing.assert_array_equal(policy.predict(obs, episode_start=np.array([True]))[0], first)


def test_predict_is_called_as_stable_baselines3s(tmp_path):
    """(action, None) for one observation or a batch; deterministic is the only mode."""
    agent = _agent("td3-fork-bc")
    agent.policy().save(tmp_path / "p.pt")
    policy = Policy.load(tmp_path / "p.pt")
    batch = np.random.default_rng(0).normal(size=(5, OBS_DIM)).astype(np.float32)
    actions, state = policy.predict(batch, deterministic=True)
    assert state is None and actions.shape == (5, ACT_DIM) and actions.dtype == np.float32
    for obs, action in zip(batch, actions):
        np.testing.assert_allclose(action, policy.predict(obs)[0], rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(policy.predict(obs)[0], policy(obs))
    with pytest.raises(ValueError, match="deterministic only .* got deterministic=False"):
        policy.predict(batch[0], deterministic=False)
    with pytest.raises(ValueError, match="pass state=None"):
        policy.predict(batch[0], state=(np.zeros(1),))


def test_a_memory_policy_refuses_a_batch_it_cannot_keep_one_history_for(tmp_path):
    agent = _agent("lstm-td3")
    agent.policy().save(tmp_path / "p.pt")
    policy = Policy.load(tmp_path / "p.pt")
    with pytest.raises(ValueError, match="one episode's history: predict one observation"):
        policy.predict(np.zeros((2, OBS_DIM), np.float32))


def test_agent_policy_follows_the_agents_weights():
    """Evaluation during training acts with the actor as it is now, not a copy."""
    agent = _agent("td3")
    policy = agent.policy()
    obs = np.ones(OBS_DIM, np.float32)
    before = policy(obs)
    with torch.no_grad():
        agent.actor.net.layers[-1].bias.add_(0.5)
    assert not np.array_equal(policy(obs), before)
    np.testing.assert_array_equal(policy(obs), agent.act(obs))


def test_policy_file_is_plain_data_for_weights_only(tmp_path):
    agent = _agent("td3-fork-bc")
    agent.policy().save(tmp_path / "p.pt")
    blob = torch.load(tmp_path / "p.pt", weights_only=True)
    assert blob["format"] == "walkbench-policy" and blob["version"] == 1
    assert (blob["obs_dim"], blob["act_dim"]) == (OBS_DIM, ACT_DIM)
    assert blob["action_low"] == [-2.0, -0.5] and blob["action_high"] == [2.0, 1.5]
    assert blob["config"] == agent.cfg.to_dict()
    assert set(blob["state_dict"]) == set(agent.actor.state_dict())


def test_weights_only_and_damaged_files_are_named_in_one_line(tmp_path):
    agent = _agent("td3")
    torch.save(agent.actor.state_dict(), tmp_path / "weights.pt")
    with pytest.raises(PolicyFileError, match="weights only") as err:
        Policy.load(tmp_path / "weights.pt")
    assert "\n" not in str(err.value)
    agent.policy().save(tmp_path / "p.pt")
    data = (tmp_path / "p.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="cannot read .*cut.pt") as err:
        Policy.load(tmp_path / "cut.pt")
    assert "\n" not in str(err.value)
    with pytest.raises(PolicyFileError, match="no policy file"):
        Policy.load(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        Policy.load(tmp_path / "p.pt").predict(np.zeros(4))
    with pytest.raises(ValueError, match=r"shape \(3,\) or a batch of shape \(n, 3\)"):
        Policy.load(tmp_path / "p.pt").predict(np.zeros((2, 4)))


def test_run_folder_loads_as_a_policy(tmp_path):
    from algos.loop import train

    cfg = make_config("td3", env="Pendulum-v1", steps=60, warmup=30, eval_every=30,
                      checkpoint_every=60, eval_episodes=1, hidden=(8,), max_episode_steps=30,
                      batch_size=16)
    train(cfg, tmp_path, show_progress=False)
    final = torch.load(tmp_path / "actor.pt", weights_only=True)
    for source in (tmp_path, tmp_path / "actor.pt"):
        which = "final" if source == tmp_path else "best"
        policy = Policy.load(source, which=which)
        assert policy.config == cfg.to_dict() and policy.obs_dim == 3 and policy.act_dim == 1
        state = policy.actor.state_dict()
        assert all(torch.equal(state[k], final[k]) for k in final)


@pytest.mark.parametrize("path", WALKER_ACTORS, ids=lambda p: p.name)
def test_committed_walker_actor_walks(path):
    """Three lines of use on the committed actor: one seeded BipedalWalker-v3 episode."""
    policy = Policy.load(path)
    assert policy.env_id == "BipedalWalker-v3" and policy.config["variant"] == "td3-fork-bc"
    env = gym.make(policy.env_id)
    seed = policy.config["seed"]
    obs, _ = env.reset(seed=episode_seed(seed, EVAL_STREAM, 0))
    policy.reset()
    total, done = 0.0, False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    env.close()
    assert total >= 250, f"{path.name}: return {total:.1f}"


@pytest.mark.parametrize("name, content", [
    ("notes.pt", b"hello world\n"),  # a text file named like a policy
    ("scores.csv", b"variant,seed,return\ntd3,0,301.5\n"),
    ("empty.pt", b""),
])
def test_a_file_that_is_not_a_policy_is_refused_in_one_line(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(PolicyFileError) as err:
        Policy.load(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and "not a policy file" in message


def test_a_torch_file_of_something_else_is_refused_in_one_line(tmp_path):
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    with pytest.raises(PolicyFileError, match=r"tensor.pt is not a policy file: it holds a Tensor"):
        Policy.load(tmp_path / "tensor.pt")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("variant", ["td3", "lstm-td3"])
def test_predict_refuses_a_non_finite_observation_and_keeps_its_history(tmp_path, variant, bad):
    agent = _agent(variant)
    agent.policy().save(tmp_path / "p.pt")
    policy, fresh = Policy.load(tmp_path / "p.pt"), Policy.load(tmp_path / "p.pt")
    rng = np.random.default_rng(3)
    episode = _episode(rng, 4)
    broken = episode[1].copy()
    broken[0] = bad
    for obs in episode[:1]:
        policy.predict(obs)
        fresh.predict(obs)
    for call in (policy.predict, policy.act):
        with pytest.raises(ValueError, match="not finite") as err:
            call(broken)
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="not finite"):
        policy.predict(np.stack([episode[0], broken])) if variant == "td3" else policy.predict(broken)
    for obs in episode[1:]:  # the refused observation never entered the history
        np.testing.assert_array_equal(policy.predict(obs)[0], fresh.predict(obs)[0])
