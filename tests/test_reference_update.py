"""The optimised update equals a straightforward reference update on a fixed batch.

The reference below is written the plain way (separate calls per term, unfused Adam, every
parameter requiring grad, no batching of calls): values and gradients must match within
float32 tolerance, for every variant.
"""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from algos.agent import TD3Agent
from algos.config import make_config

OBS, ACT, B = 6, 2, 32


class Reference:
    def __init__(self, agent: TD3Agent):
        self.cfg = agent.cfg
        self.actor = copy.deepcopy(agent.actor)
        self.actor_t = copy.deepcopy(agent.actor_target)
        self.q1, self.q2 = copy.deepcopy(agent.q1), copy.deepcopy(agent.q2)
        self.q1_t, self.q2_t = copy.deepcopy(agent.q1_target), copy.deepcopy(agent.q2_target)
        nets = [self.actor, self.q1, self.q2]
        if self.cfg.fork:
            self.sys = copy.deepcopy(agent.system_model)
            self.rew = copy.deepcopy(agent.reward_model)
            nets += [self.sys, self.rew]
        for net in nets:
            net.requires_grad_(True)
        adam = lambda params: torch.optim.Adam(params, lr=self.cfg.lr, foreach=False)  # noqa: E731
        self.actor_opt = adam(self.actor.parameters())
        self.critic_opt = adam([*self.q1.parameters(), *self.q2.parameters()])
        if self.cfg.fork:
            self.sys_opt, self.rew_opt = adam(self.sys.parameters()), adam(self.rew.parameters())
        self.low, self.high = agent.obs_low.clone(), agent.obs_high.clone()
        self.w = agent.fork_weight
        self.updates = 0

    def update(self, batch):
        cfg = self.cfg
        self.updates += 1
        s, a = batch[:, :OBS], batch[:, OBS:OBS + ACT]
        s2, r, nd = batch[:, OBS + ACT:2 * OBS + ACT], batch[:, -2:-1], batch[:, -1:]
        with torch.no_grad():
            noise = (torch.randn_like(a) * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
            a2 = (self.actor_t(s2) + noise).clamp(-1.0, 1.0)
            x2 = torch.cat([s2, a2], 1)
            y = r + nd * cfg.gamma * torch.min(self.q1_t(x2), self.q2_t(x2))
        x = torch.cat([s, a], 1)
        critic_loss = F.mse_loss(self.q1(x), y) + F.mse_loss(self.q2(x), y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        ready = False
        if cfg.fork:
            sys_loss = F.smooth_l1_loss(self.sys(x).clamp(self.low, self.high), s2)
            self.sys_opt.zero_grad()
            sys_loss.backward()
            self.sys_opt.step()
            rew_loss = F.mse_loss(self.rew(torch.cat([s, a, s2], 1)), r)
            self.rew_opt.zero_grad()
            rew_loss.backward()
            self.rew_opt.step()
            ready = sys_loss.item() < cfg.fork_threshold
        out = {"critic_loss": critic_loss.item()}
        if self.updates % cfg.policy_delay == 0:
            loss = self.actor_loss(s, a, ready)
            self.actor_opt.zero_grad()
            loss.backward()
            out["actor_loss"] = loss.item()
            out["actor_grads"] = [p.grad.clone() for p in self.actor.parameters()]
            self.actor_opt.step()
            with torch.no_grad():
                for net, tgt in ((self.q1, self.q1_t), (self.q2, self.q2_t), (self.actor, self.actor_t)):
                    for p, tp in zip(net.parameters(), tgt.parameters()):
                        tp.mul_(1 - cfg.tau).add_(cfg.tau * p)
        return out

    def actor_loss(self, s, a, ready):
        cfg = self.cfg
        pi = self.actor(s)
        q = self.q1(torch.cat([s, pi], 1))
        lam = cfg.bc_alpha / q.abs().mean().detach() if cfg.bc else 1.0
        loss = -lam * q.mean()
        if cfg.fork and ready:
            s1 = self.sys(torch.cat([s, self.actor(s)], 1)).clamp(self.low, self.high).detach()
            p1 = self.actor(s1)
            s2 = self.sys(torch.cat([s1, p1], 1)).clamp(self.low, self.high).detach()
            p2 = self.actor(s2)
            r0 = self.rew(torch.cat([s, self.actor(s), s1], 1))
            r1 = self.rew(torch.cat([s1, p1, s2], 1))
            q2 = self.q1(torch.cat([s2, p2], 1))
            loss = loss - self.w * (r0 + cfg.gamma * r1 + cfg.gamma**2 * q2).mean()
        if cfg.bc:
            loss = loss + ((pi - a) ** 2).mean()
        return loss


def _agent_and_batch(variant):
    torch.manual_seed(0)
    cfg = make_config(variant, hidden=(16, 12), system_hidden=(16, 12), reward_hidden=(8, 8),
                      fork_threshold=1e9, adaptive_weight=False)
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


@pytest.mark.parametrize("variant", ["td3", "td3-fork", "td3-bc", "td3-fork-bc"])
def test_update_matches_reference(variant):
    agent, batch = _agent_and_batch(variant)
    ref = Reference(agent)
    for k in range(4):  # two critic-only updates and two with the actor
        torch.manual_seed(100 + k)
        expected = ref.update(batch)
        torch.manual_seed(100 + k)
        agent.update(batch)
        assert agent.stats.critic_loss.item() == pytest.approx(expected["critic_loss"], rel=1e-5)
        if "actor_loss" in expected:
            assert agent.stats.actor_loss.item() == pytest.approx(expected["actor_loss"], rel=1e-5)
    pairs = [(agent.actor, ref.actor), (agent.q1, ref.q1), (agent.q2, ref.q2),
             (agent.actor_target, ref.actor_t), (agent.q1_target, ref.q1_t)]
    if agent.cfg.fork:
        pairs += [(agent.system_model, ref.sys), (agent.reward_model, ref.rew)]
    for mine, theirs in pairs:
        for p, q in zip(mine.parameters(), theirs.parameters()):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("variant", ["td3", "td3-fork", "td3-bc", "td3-fork-bc"])
def test_actor_gradient_matches_reference(variant):
    agent, batch = _agent_and_batch(variant)
    ref = Reference(agent)
    s, a = batch[:, :OBS], batch[:, OBS:OBS + ACT]
    ref.actor_loss(s, a, ready=True).backward()
    agent.actor.zero_grad()
    with agent._frozen_in_actor_step:
        agent.actor_objective(s, a, fork_ready=True).total().backward()
    for p, q in zip(agent.actor.parameters(), ref.actor.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-4, atol=1e-7)
