"""TD3-FORK+BC's update written the plain way: the specification of the fast path.

``ReferenceTD3.train`` follows ``train()`` of the TD3 authors' ``TD3.py`` (Fujimoto et al.
2018) line by line; FORK (Wei & Ying 2021) and TD3+BC (Fujimoto & Gu 2021) enter as small,
marked deltas, as TD3_BC.py adds its term to TD3.py. Every network is called on its own,
every network has its own unfused Adam and every parameter requires grad: slow, and easy to
check against the equations. ``algos.agent.TD3Agent.update`` is the same update made fast
(``algos.fast_update``); ``tests/test_reference_update.py`` checks that the two give the
same losses, actor gradients and weights for every feed-forward variant. No memory branch
here (LSTM-TD3): its networks take a history, the update is otherwise the same.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from algos import components

if TYPE_CHECKING:
    from algos.agent import TD3Agent


class ReferenceTD3:
    """A copy of a feed-forward agent's networks, trained by :meth:`train`."""

    def __init__(self, agent: TD3Agent) -> None:
        if agent.uses_memory:
            raise ValueError("the reference update is written for feed-forward agents")
        self.cfg = cfg = agent.cfg
        self.layout = agent.layout
        self.actor = copy.deepcopy(agent.actor)
        self.actor_target = copy.deepcopy(agent.actor_target)
        self.critic1, self.critic2 = copy.deepcopy(agent.q1), copy.deepcopy(agent.q2)
        self.critic1_target = copy.deepcopy(agent.q1_target)
        self.critic2_target = copy.deepcopy(agent.q2_target)
        nets = [self.actor, self.critic1, self.critic2]
        if cfg.fork:  # FORK: the system network F(s, a) and the reward network R(s, a, s')
            self.system, self.reward = copy.deepcopy(agent.system_model), copy.deepcopy(agent.reward_model)
            nets += [self.system, self.reward]
        for net in nets:
            net.requires_grad_(True)

        def adam(params):
            return torch.optim.Adam(params, lr=cfg.lr, foreach=False)

        self.actor_optimizer = adam(self.actor.parameters())
        self.critic_optimizer = adam([*self.critic1.parameters(), *self.critic2.parameters()])
        if cfg.fork:
            self.system_optimizer = adam(self.system.parameters())
            self.reward_optimizer = adam(self.reward.parameters())
        self.action_low, self.action_high = agent.action_low, agent.action_high
        self.policy_noise, self.noise_clip = agent.policy_noise, agent.noise_clip
        self.obs_low, self.obs_high = agent.obs_low.clone(), agent.obs_high.clone()
        self.fork_weight = agent.fork_weight
        self.total_it = 0

    def train(self, batch: torch.Tensor, critic_only: bool = False) -> dict:
        """One update on a replay batch of rows ``[s | a | s' | r | not_done]``; returns the
        losses and, on an actor step, the actor's gradients. ``critic_only``: as
        ``TD3Agent.update(critic_only=True)``, neither the actor nor its target moves."""
        cfg, lay = self.cfg, self.layout
        self.total_it += 1
        state, action, next_state = batch[:, lay.obs], batch[:, lay.action], batch[:, lay.next_obs]
        reward, not_done = batch[:, lay.reward], batch[:, lay.not_done]

        with torch.no_grad():
            # Select action according to policy and add clipped noise
            noise = (torch.randn_like(action) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            next_action = (self.actor_target(next_state) + noise).clamp(self.action_low, self.action_high)
            # Compute the target Q value
            target_Q1 = self.critic1_target(torch.cat([next_state, next_action], 1))
            target_Q2 = self.critic2_target(torch.cat([next_state, next_action], 1))
            target_Q = reward + not_done * cfg.gamma * torch.min(target_Q1, target_Q2)

        # Get current Q estimates
        current_Q1 = self.critic1(torch.cat([state, action], 1))
        current_Q2 = self.critic2(torch.cat([state, action], 1))
        # Compute critic loss
        critic_loss = F.mse_loss(current_Q1, target_Q) + F.mse_loss(current_Q2, target_Q)
        # Optimize the critic
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        out = {"critic_loss": critic_loss.item()}

        # FORK: fit the system network (eq. 4) and the reward network (eqs. 5-6)
        fork_ready = False
        if cfg.fork:
            system_loss = F.smooth_l1_loss(self.predict(state, action), next_state)
            self.system_optimizer.zero_grad()
            system_loss.backward()
            self.system_optimizer.step()
            reward_loss = F.mse_loss(self.reward(torch.cat([state, action, next_state], 1)), reward)
            self.reward_optimizer.zero_grad()
            reward_loss.backward()
            self.reward_optimizer.step()
            fork_ready = system_loss.item() < cfg.fork_threshold
            out.update(system_loss=system_loss.item(), reward_loss=reward_loss.item())

        # Delayed policy updates
        if self.total_it % cfg.policy_delay == 0:
            if not critic_only:
                actor_loss = self.actor_loss(state, action, fork_ready)
                # Optimize the actor
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                out["actor_loss"] = actor_loss.item()
                out["actor_grads"] = [p.grad.clone() for p in self.actor.parameters()]
                self.actor_optimizer.step()
            # Update the frozen target models
            pairs = [(self.critic1, self.critic1_target), (self.critic2, self.critic2_target)]
            if not critic_only:
                pairs.append((self.actor, self.actor_target))
            for net, target in pairs:
                for param, target_param in zip(net.parameters(), target.parameters()):
                    target_param.data.copy_(cfg.tau * param.data + (1 - cfg.tau) * target_param.data)
        return out

    def actor_loss(self, state: torch.Tensor, action: torch.Tensor, fork_ready: bool) -> torch.Tensor:
        """TD3's -mean Q1(s, pi(s)), plus FORK's look-ahead (eq. 8) while the system network
        is accurate enough, plus each enabled declared component (TD3+BC's lambda and
        penalty, eq. 9, ...)."""
        cfg = self.cfg
        pi = self.actor(state)
        Q = self.critic1(torch.cat([state, pi], 1))
        actor_loss = -Q.mean()

        # FORK: two steps ahead along pi through F and R; the predicted states are constants
        fork_loss = 0.0
        if cfg.fork and fork_ready:
            s1 = self.predict(state, pi).detach()
            pi1 = self.actor(s1)
            s2 = self.predict(s1, pi1).detach()
            pi2 = self.actor(s2)
            look_ahead = (self.reward(torch.cat([state, pi, s1], 1))
                          + cfg.gamma * self.reward(torch.cat([s1, pi1, s2], 1))
                          + cfg.gamma**2 * self.critic1(torch.cat([s2, pi2], 1)))
            fork_loss = -self.fork_weight * look_ahead.mean()

        # The declared components (algos.components; TD3+BC's behaviour cloning, ...): each
        # adds its loss, and a Q scale (TD3+BC's lambda) normalises the Q term, or with
        # scale_all every Q and reward term (bc_normalise "all")
        declared = components.actor_terms(components.ActorBatch(
            state, action, pi, Q, lambda s, a: self.critic1(torch.cat([s, a], 1)), cfg))
        for term in declared.values():
            if term.q_scale is not None:
                actor_loss = term.q_scale * actor_loss
                if term.scale_all:
                    fork_loss = term.q_scale * fork_loss
        for term in declared.values():
            if term.loss is not None:
                actor_loss = actor_loss + term.loss
        return actor_loss + fork_loss

    def predict(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """FORK's s~' = F(s, a), clipped to the observation bounds seen so far."""
        return self.system(torch.cat([state, action], 1)).clamp(self.obs_low, self.obs_high)
