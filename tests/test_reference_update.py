"""The fast update (algos.agent) equals the plain reference update (algos.reference).

The reference is written the plain way (separate calls per term, unfused Adam, every
parameter requiring grad, no batching of calls): losses, actor gradients and weights must
match within float32 tolerance, for every feed-forward variant.
"""

import numpy as np
import pytest
import torch

from algos import components
from algos.agent import TD3Agent
from algos.config import make_config
from algos.reference import ReferenceTD3

OBS, ACT, B = 6, 2, 32


def _agent_and_batch(variant, **overrides):
    torch.manual_seed(0)
    cfg = make_config(variant, hidden=(16, 12), system_hidden=(16, 12), reward_hidden=(8, 8),
                      fork_threshold=1e9, adaptive_weight=False, **overrides)
    agent = TD3Agent(cfg, OBS, ACT, -np.ones(ACT), np.ones(ACT))
    g = torch.Generator().manual_seed(1)
    batch = torch.randn(B, agent.layout.width, generator=g)
    batch[:, OBS:OBS + ACT] = batch[:, OBS:OBS + ACT].clamp(-1, 1)
    batch[:, -1] = (torch.rand(B, generator=g) > 0.1).float()
    obs = batch[:, :OBS]
    agent.observe_bounds((obs.min(0).values * 0.8).numpy())
    agent.observe_bounds((obs.max(0).values * 0.8).numpy())
    agent._sync_bounds()
    return agent, batch


def _declared_cases():
    """Each declared component's other choices and switches on the study's agent, read from
    its declaration: a new component is checked against the reference without a new case."""
    cases = []
    for component in components.COMPONENTS:
        for s in component.settings:
            others = ([c for c in s.choices if c != s.default] if s.choices
                      else [True] if s.kind is bool and s.default is False else [])
            cases += [pytest.param("td3-fork-bc", {s.name: value}, id=f"{s.name}={value}")
                      for value in others]
    return cases


CASES = [pytest.param(v, {}, id=v) for v in ("td3", "td3-fork", "td3-bc", "td3-fork-bc")] + [
    *_declared_cases()]


def _pairs(agent, ref):
    pairs = [(agent.actor, ref.actor), (agent.q1, ref.critic1), (agent.q2, ref.critic2),
             (agent.actor_target, ref.actor_target), (agent.q1_target, ref.critic1_target),
             (agent.q2_target, ref.critic2_target)]
    if agent.cfg.fork:
        pairs += [(agent.system_model, ref.system), (agent.reward_model, ref.reward)]
    return pairs


def _assert_same_weights(agent, ref):
    for mine, theirs in _pairs(agent, ref):
        for p, q in zip(mine.parameters(), theirs.parameters()):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)


def _train_both(agent, ref, batch, updates, critic_only=False):
    for k in range(updates):
        torch.manual_seed(100 + k)
        expected = ref.train(batch, critic_only=critic_only)
        torch.manual_seed(100 + k)
        agent.update(batch, critic_only=critic_only)
        stats = agent.stats
        assert stats.critic_loss.item() == pytest.approx(expected["critic_loss"], rel=1e-5)
        if agent.cfg.fork:
            assert stats.system_loss.item() == pytest.approx(expected["system_loss"], rel=1e-5)
            assert stats.reward_loss.item() == pytest.approx(expected["reward_loss"], rel=1e-5)
        if "actor_loss" in expected:
            assert stats.actor_loss.item() == pytest.approx(expected["actor_loss"], rel=1e-5)
            for p, g in zip(agent.actor.parameters(), expected["actor_grads"]):
                torch.testing.assert_close(p.grad, g, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("variant, overrides", CASES)
def test_update_matches_reference(variant, overrides):
    agent, batch = _agent_and_batch(variant, **overrides)
    assert all(c.enabled(agent.cfg) for c in components.COMPONENTS if set(overrides) &
               {s.name for s in c.settings}), "the case leaves its component off"
    ref = ReferenceTD3(agent)
    _train_both(agent, ref, batch, updates=4)  # two critic-only updates and two with the actor
    assert agent.actor_updates == 2
    _assert_same_weights(agent, ref)


@pytest.mark.parametrize("variant", ["td3", "td3-fork-bc"])
def test_critic_only_update_matches_reference(variant):
    agent, batch = _agent_and_batch(variant)
    ref = ReferenceTD3(agent)
    _train_both(agent, ref, batch, updates=2)  # one actor step: the actor leaves its target
    actor_target = [p.clone() for p in agent.actor_target.parameters()]
    _train_both(agent, ref, batch, updates=4, critic_only=True)
    assert agent.actor_updates == 1
    _assert_same_weights(agent, ref)
    for p, q in zip(agent.actor_target.parameters(), actor_target):
        assert torch.equal(p, q)


@pytest.mark.parametrize("variant, overrides", CASES)
def test_actor_gradient_matches_reference(variant, overrides):
    agent, batch = _agent_and_batch(variant, **overrides)
    ref = ReferenceTD3(agent)
    s, a = batch[:, :OBS], batch[:, OBS:OBS + ACT]
    ref.actor_loss(s, a, fork_ready=True).backward()
    agent.actor.zero_grad()
    with agent._frozen_in_actor_step:
        agent.actor_objective(s, a, fork_ready=True).total().backward()
    for p, q in zip(agent.actor.parameters(), ref.actor.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-4, atol=1e-7)


def test_the_reference_refuses_a_memory_agent():
    cfg = make_config("lstm-td3", hidden=(8,), history=2, memory_hidden=4)
    with pytest.raises(ValueError, match="feed-forward"):
        ReferenceTD3(TD3Agent(cfg, OBS, ACT, -np.ones(ACT), np.ones(ACT)))
