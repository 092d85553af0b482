"""The agent's wiring on tiny 1-unit networks whose outputs are computed by hand."""

import io
import math

import numpy as np
import pytest
import torch

from algos.agent import TD3Agent
from algos.config import make_config

S, A_REPLAY, GAMMA, W = 0.5, 0.2, 0.5, 0.3


def _set(mlp, first_w, second_w):
    """A 1-hidden-unit MLP: out = second_w * relu(first_w . x), zero biases."""
    first, second = mlp.layers
    with torch.no_grad():
        first.weight.copy_(torch.tensor([first_w], dtype=torch.float32))
        first.bias.zero_()
        second.weight.fill_(second_w)
        second.bias.zero_()


def tiny_agent(variant, **overrides):
    settings = dict(hidden=(1,), system_hidden=(1,), reward_hidden=(1,), gamma=GAMMA,
                    fork_weight=W, adaptive_weight=False, bc_alpha=2.5, init="default")
    settings.update(overrides)
    cfg = make_config(variant, **settings)
    agent = TD3Agent(cfg, obs_dim=1, act_dim=1, action_low=np.array([-1.0]),
                     action_high=np.array([1.0]))
    _set(agent.actor.net, [1.0], 1.0)         # pi(s) = tanh(relu(s))
    _set(agent.q1, [1.0, 1.0], 2.0)           # Q1(s, a) = 2 relu(s + a)
    _set(agent.q2, [1.0, 1.0], 3.0)
    if cfg.fork:
        _set(agent.system_model, [1.0, 1.0], 0.5)       # F(s, a) = 0.5 relu(s + a)
        _set(agent.reward_model, [1.0, 1.0, 1.0], 1.0)  # R(s, a, s') = relu(s + a + s')
        agent.observe_bounds(np.array([-1.0], dtype=np.float32))
        agent.observe_bounds(np.array([1.0], dtype=np.float32))
        agent._sync_bounds()
    return agent


def by_hand():
    pi0 = math.tanh(S)
    q0 = 2 * (S + pi0)
    s1 = 0.5 * (S + pi0)
    pi1 = math.tanh(s1)
    s2 = 0.5 * (s1 + pi1)
    pi2 = math.tanh(s2)
    r0, r1, q2 = S + pi0 + s1, s1 + pi1 + s2, 2 * (s2 + pi2)
    return dict(pi0=pi0, q0=q0, pi1=pi1, pi2=pi2, fork=-(r0 + GAMMA * r1 + GAMMA**2 * q2))


def actor_loss_and_bias_grad(agent, fork_ready=True):
    obs = torch.tensor([[S]])
    action = torch.tensor([[A_REPLAY]])
    agent.actor.zero_grad()
    with agent._frozen_in_actor_step:
        loss = agent.actor_objective(obs, action, fork_ready).total()
        loss.backward()
    return loss.item(), agent.actor.net.layers[1].bias.grad.item()


def actor_step(agent, fork_ready=True):
    agent._actor_step(torch.tensor([[S]]), torch.tensor([[A_REPLAY]]), fork_ready)


def test_td3_actor_loss_and_gradient():
    h = by_hand()
    loss, grad = actor_loss_and_bias_grad(tiny_agent("td3"))
    assert loss == pytest.approx(-h["q0"], rel=1e-6)
    # d/db2 of -2 (s + tanh(z + b2)) = -2 (1 - pi0^2)
    assert grad == pytest.approx(-2 * (1 - h["pi0"] ** 2), rel=1e-5)


def test_fork_actor_loss_eq8_and_gradient():
    h = by_hand()
    loss, grad = actor_loss_and_bias_grad(tiny_agent("td3-fork"))
    assert loss == pytest.approx(-h["q0"] + W * h["fork"], rel=1e-6)
    # predicted states are constants; gradient flows through pi(s), pi(s~'), pi(s~'')
    d = [1 - h[k] ** 2 for k in ("pi0", "pi1", "pi2")]
    expected = -2 * d[0] - W * (d[0] + GAMMA * d[1] + GAMMA**2 * 2 * d[2])
    assert grad == pytest.approx(expected, rel=1e-5)


def test_fork_terms_wait_for_the_system_threshold():
    h = by_hand()
    loss, _ = actor_loss_and_bias_grad(tiny_agent("td3-fork"), fork_ready=False)
    assert loss == pytest.approx(-h["q0"], rel=1e-6)


def test_bc_actor_loss_eq9_and_gradient():
    h = by_hand()
    lam = 2.5 / abs(h["q0"])
    loss, grad = actor_loss_and_bias_grad(tiny_agent("td3-bc"))
    assert loss == pytest.approx(lam * -h["q0"] + (h["pi0"] - A_REPLAY) ** 2, rel=1e-6)
    d0 = 1 - h["pi0"] ** 2
    assert grad == pytest.approx(lam * -2 * d0 + 2 * (h["pi0"] - A_REPLAY) * d0, rel=1e-5)


def test_fork_bc_actor_loss_scales_only_the_q_term_by_lambda():
    h = by_hand()
    lam = 2.5 / abs(h["q0"])
    loss, _ = actor_loss_and_bias_grad(tiny_agent("td3-fork-bc"))
    expected = lam * -h["q0"] + W * h["fork"] + (h["pi0"] - A_REPLAY) ** 2
    assert loss == pytest.approx(expected, rel=1e-6)


def test_bc_normalise_all_scales_every_term_of_eq9_by_lambda():
    """L = lambda (-Q1(s, pi(s)) - w R - w gamma R - w gamma^2 Q1) + ||pi(s) - a||^2."""
    h = by_hand()
    lam = 2.5 / abs(h["q0"])
    loss, grad = actor_loss_and_bias_grad(tiny_agent("td3-fork-bc", bc_normalise="all"))
    assert loss == pytest.approx(lam * (-h["q0"] + W * h["fork"]) + (h["pi0"] - A_REPLAY) ** 2,
                                 rel=1e-6)
    d = [1 - h[k] ** 2 for k in ("pi0", "pi1", "pi2")]
    rl_grad = -2 * d[0] - W * (d[0] + GAMMA * d[1] + GAMMA**2 * 2 * d[2])
    assert grad == pytest.approx(lam * rl_grad + 2 * (h["pi0"] - A_REPLAY) * d[0], rel=1e-5)
    # The numbers: pi(0.5) = 0.46212, Q1 = 1.92423, lambda = 2.5 / 1.92423 = 1.29922, FORK
    # term -2.58803, BC term 0.06871. all: 1.29922 (-1.92423 + 0.3 (-2.58803)) + 0.06871 =
    # -3.44002; q (lambda on the Q term alone): -2.5 + 0.3 (-2.58803) + 0.06871 = -3.20770.
    assert lam == pytest.approx(1.29922, rel=1e-5) and loss == pytest.approx(-3.44002, rel=1e-5)
    q_loss, _ = actor_loss_and_bias_grad(tiny_agent("td3-fork-bc"))
    assert q_loss == pytest.approx(-3.20770, rel=1e-5)


@pytest.mark.parametrize("variant, fork_ready", [("td3-bc", True), ("td3-fork-bc", False)])
def test_bc_normalise_all_is_q_without_fork_terms(variant, fork_ready):
    q, _ = actor_loss_and_bias_grad(tiny_agent(variant), fork_ready)
    every, _ = actor_loss_and_bias_grad(tiny_agent(variant, bc_normalise="all"), fork_ready)
    assert every == q


def test_each_actor_term_is_logged_before_its_weight_and_lambda():
    h = by_hand()
    agent = tiny_agent("td3-fork-bc")
    actor_step(agent)
    stats = agent.stats.as_floats()
    assert stats["td3_term"] == pytest.approx(-h["q0"], rel=1e-6)
    assert stats["fork_term"] == pytest.approx(h["fork"], rel=1e-6)
    assert stats["bc_term"] == pytest.approx((h["pi0"] - A_REPLAY) ** 2, rel=1e-6)
    assert stats["bc_lambda"] == pytest.approx(2.5 / abs(h["q0"]), rel=1e-6)
    actor_step(agent, fork_ready=False)  # FORK's terms did not apply this time
    assert math.isnan(agent.stats.as_floats()["fork_term"])
    plain = tiny_agent("td3")
    actor_step(plain)
    stats = plain.stats.as_floats()
    assert stats["td3_term"] == pytest.approx(-h["q0"], rel=1e-6)
    assert math.isnan(stats["fork_term"]) and math.isnan(stats["bc_term"])


def test_flags_off_give_plain_td3_gradient_on_real_sizes():
    torch.manual_seed(0)
    obs = torch.randn(16, 5)
    action = torch.rand(16, 2) * 2 - 1
    grads = {}
    for variant in ("td3", "td3-fork", "td3-bc"):
        torch.manual_seed(1)
        cfg = make_config(variant, hidden=(8, 8), system_hidden=(8,), reward_hidden=(8,))
        agent = TD3Agent(cfg, 5, 2, -np.ones(2), np.ones(2))
        # same actor and critic weights in every agent
        torch.manual_seed(2)
        for net in (agent.actor, agent.q1, agent.q2):
            for p in net.parameters():
                p.data.normal_()
        agent.actor.zero_grad()
        with agent._frozen_in_actor_step:
            agent.actor_objective(obs, action, fork_ready=False).total().backward()
        grads[variant] = [p.grad.clone() for p in agent.actor.parameters()]
        assert all(p.grad is None for p in agent.q1.parameters())  # no critic weight grads
    for a, b in zip(grads["td3"], grads["td3-fork"]):
        assert torch.equal(a, b)
    assert any(not torch.allclose(a, b) for a, b in zip(grads["td3"], grads["td3-bc"]))


def _batch(agent, n=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    rows = torch.randn(n, agent.layout.width, generator=g)
    rows[:, agent.layout.not_done] = 1.0
    rows[:, agent.layout.action] = rows[:, agent.layout.action].clamp(-1, 1)
    return rows


def test_delayed_actor_and_polyak_targets():
    cfg = make_config("td3", hidden=(4,), tau=0.25, policy_delay=2)
    agent = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    actor0 = [p.detach().clone() for p in agent.actor.parameters()]
    target0 = [p.detach().clone() for p in agent.actor_target.parameters()]
    q_target0 = [p.detach().clone() for p in agent.q1_target.parameters()]
    agent.update(_batch(agent))  # update 1: critics only
    assert all(torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(target0, agent.actor_target.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(q_target0, agent.q1_target.parameters()))
    assert agent.actor_updates == 0
    agent.update(_batch(agent, seed=1))  # update 2: actor, then targets
    assert agent.actor_updates == 1
    assert any(not torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))
    for old, online, new in zip(target0, agent.actor.parameters(), agent.actor_target.parameters()):
        assert torch.allclose(new, 0.75 * old + 0.25 * online.detach(), atol=1e-7)
    for old, online, new in zip(q_target0, agent.q1.parameters(), agent.q1_target.parameters()):
        assert torch.allclose(new, 0.75 * old + 0.25 * online.detach(), atol=1e-7)
    # The targets stay constants: no autograd history grows on them update after update.
    for net in (agent.actor_target, agent.q1_target, agent.q2_target):
        assert all(p.grad_fn is None and not p.requires_grad for p in net.parameters())


def test_critic_only_updates_leave_the_actor_and_its_target_alone():
    cfg = make_config("td3-fork", hidden=(4,), system_hidden=(4,), reward_hidden=(4,), tau=0.25,
                      policy_delay=2)
    agent = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    agent.observe_bounds(np.full(3, -5.0, np.float32))
    agent.observe_bounds(np.full(3, 5.0, np.float32))

    def params(net):
        return [p.detach().clone() for p in net.parameters()]

    actor0, target0, sys0 = params(agent.actor), params(agent.actor_target), params(agent.system_model)
    q1_0, q_target0 = params(agent.q1), params(agent.q1_target)
    agent.update(_batch(agent), critic_only=True)
    q1_1 = params(agent.q1)
    agent.update(_batch(agent, seed=1), critic_only=True)  # a delayed call: critic targets only
    assert all(torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(target0, agent.actor_target.parameters()))
    assert agent.actor_updates == 0 and agent.updates == 2
    assert any(not torch.equal(a, b) for a, b in zip(q1_0, q1_1))  # the critics learn
    assert any(not torch.equal(a, b) for a, b in zip(sys0, agent.system_model.parameters()))
    for old, online, new in zip(q_target0, agent.q1.parameters(), agent.q1_target.parameters()):
        assert torch.allclose(new, 0.75 * old + 0.25 * online.detach(), atol=1e-7)
    agent.update(_batch(agent, seed=2))
    agent.update(_batch(agent, seed=3))  # the 4th call: the actor's turn again
    assert agent.actor_updates == 1
    assert any(not torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))


def test_critic_update_regresses_on_clipped_double_q_target():
    """One critic step moves Q1 and Q2 toward y computed independently from the targets."""
    torch.manual_seed(0)
    cfg = make_config("td3", hidden=(16,), policy_noise=0.0, lr=1e-2)
    agent = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    batch = _batch(agent, n=32)
    lay = agent.layout
    with torch.no_grad():
        na = agent.actor_target(batch[:, lay.next_obs])
        nsa = torch.cat([batch[:, lay.next_obs], na], 1)
        y = batch[:, lay.reward] + cfg.gamma * batch[:, lay.not_done] * torch.minimum(
            agent.q1_target(nsa), agent.q2_target(nsa))
        sa = batch[:, lay.obs_action]
        before = ((agent.q1(sa) - y) ** 2).mean()
        expected_loss = before + ((agent.q2(sa) - y) ** 2).mean()
    agent.update(batch)
    after = ((agent.q1(batch[:, lay.obs_action]) - y) ** 2).mean()
    assert agent.stats.critic_loss.item() == pytest.approx(expected_loss.item(), rel=1e-6)
    assert after < before


def test_fork_models_train_every_update_and_gate_on_threshold():
    torch.manual_seed(0)
    cfg = make_config("td3-fork", hidden=(8,), system_hidden=(8,), reward_hidden=(8,),
                      fork_threshold=1e-12)  # never accurate enough
    agent = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    batch = _batch(agent)
    agent.observe_bounds(batch[:, agent.layout.obs].min(0).values.numpy())
    agent.observe_bounds(batch[:, agent.layout.obs].max(0).values.numpy())
    sys0 = [p.detach().clone() for p in agent.system_model.parameters()]
    for _ in range(4):
        agent.update(batch)
    assert any(not torch.equal(a, b) for a, b in zip(sys0, agent.system_model.parameters()))
    assert agent.actor_updates == 2 and agent.fork_actor_updates == 0
    object.__setattr__(agent.cfg, "fork_threshold", 1e9)  # always accurate enough
    for _ in range(2):
        agent.update(batch)
    assert agent.fork_actor_updates == 1


def test_predicted_states_are_clipped_to_seen_bounds():
    agent = tiny_agent("td3-fork")
    agent.observe_bounds(np.array([-0.1], dtype=np.float32))  # bounds stay [-1, 1]
    agent._sync_bounds()
    out = agent.predict_next_obs(torch.tensor([[3.0, 1.0], [0.2, 0.2]]))
    # 0.5 * relu(4) = 2 -> 1 ; 0.5 * 0.4 = 0.2
    assert out.flatten().tolist() == pytest.approx([1.0, 0.2])


def test_adaptive_weight_switch():
    agent = tiny_agent("td3-fork", adaptive_weight=True, fork_weight=0.6)
    agent.set_fork_weight_from_returns([150.0] * 3)
    assert agent.fork_weight == pytest.approx(0.3)
    fixed = tiny_agent("td3-fork", adaptive_weight=False, fork_weight=0.6)
    fixed.set_fork_weight_from_returns([150.0] * 3)
    assert fixed.fork_weight == pytest.approx(0.6)


def test_state_dict_round_trip():
    torch.manual_seed(0)
    cfg = make_config("td3-fork-bc", hidden=(8,), system_hidden=(8,), reward_hidden=(8,))
    a = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    batch = _batch(a)
    a.observe_bounds(np.zeros(3, np.float32))
    for _ in range(3):
        a.update(batch)
    b = TD3Agent(cfg, 3, 1, -np.ones(1), np.ones(1))
    saved = io.BytesIO()
    torch.save(a.state_dict(), saved)  # as the checkpoint does (optimizer state is aliased
    saved.seek(0)                      # by an in-memory load_state_dict)
    b.load_state_dict(torch.load(saved, weights_only=True))
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(pa, pb)
    assert b.updates == 3 and b.actor_updates == 1
    torch.manual_seed(5)
    a.update(batch)
    torch.manual_seed(5)
    b.update(batch)
    for pa, pb in zip(a.q1.parameters(), b.q1.parameters()):
        assert torch.equal(pa, pb)
