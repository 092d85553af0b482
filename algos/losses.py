"""Every formula of the TD3 family as a small function, named after what it computes.

Equation numbers refer to the study ("Learning to walk with TD3-FORK+BC"); the same
formulas appear in Fujimoto et al. 2018 (TD3), Wei & Ying 2021 (FORK) and Fujimoto & Gu
2021 (TD3+BC). The declared actor-loss components (behaviour cloning, eq. 9, and any other)
keep their terms in ``algos.components``; :class:`ActorTerms` sums them with TD3's and
FORK's. ``algos.agent`` only wires these together.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from algos.components import TermValue


def smoothed_target_action(target_action: torch.Tensor, noise: torch.Tensor,
                           noise_clip: torch.Tensor | float, low: torch.Tensor | float,
                           high: torch.Tensor | float) -> torch.Tensor:
    """Target policy smoothing: a' = clip(pi'(s') + clip(eps, -c, c), low, high).

    ``noise`` is eps ~ N(0, sigma) already drawn (sigma = 0.2 x the action half-range);
    ``noise_clip`` is c (0.5 x the action half-range).
    """
    return (target_action + noise.clamp(-noise_clip, noise_clip)).clamp(low, high)


def clipped_double_q_target(reward: torch.Tensor, not_done: torch.Tensor,
                            next_q1: torch.Tensor, next_q2: torch.Tensor,
                            gamma: float) -> torch.Tensor:
    """Eq. 2: y = r + gamma * (1 - terminated) * min(Q1'(s', a'), Q2'(s', a')).

    ``not_done`` is 0 only for a true termination; a time-limit truncation keeps
    bootstrapping (Gymnasium's ``terminated`` vs ``truncated``).
    """
    return reward + not_done * gamma * torch.minimum(next_q1, next_q2)


def critic_loss(q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Both critics regress onto the one clipped double-Q target."""
    return F.mse_loss(q1, target) + F.mse_loss(q2, target)


def system_loss(predicted_next_obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """Eq. 4: smooth-L1 between F(s, a) (clipped to the observation bounds) and s'."""
    return F.smooth_l1_loss(predicted_next_obs, next_obs)


def reward_loss(predicted_reward: torch.Tensor, reward: torch.Tensor) -> torch.Tensor:
    """Eqs. 5-6: mean squared error between R(s, a, s') and the stored reward."""
    return F.mse_loss(predicted_reward, reward)


def td3_actor_term(q1_of_policy: torch.Tensor) -> torch.Tensor:
    """TD3's deterministic policy gradient objective: -mean Q1(s, pi(s))."""
    return -q1_of_policy.mean()


def fork_actor_term(reward_now: torch.Tensor, reward_next: torch.Tensor,
                    q1_two_ahead: torch.Tensor, gamma: float) -> torch.Tensor:
    """The forward-looking part of eq. 8, before the weight w:

    -mean[ R(s, pi(s), s~') + gamma R(s~', pi(s~'), s~'') + gamma^2 Q1(s~'', pi(s~'')) ]

    with s~' = F(s, pi(s)) and s~'' = F(s~', pi(s~')).
    """
    return -(reward_now + gamma * reward_next + gamma**2 * q1_two_ahead).mean()


@dataclass
class ActorTerms:
    """The terms of the actor's loss, each before its weight: ``td3`` -mean Q1(s, pi(s));
    ``fork`` eq. 8's look-ahead, weighted by w (``fork_weight``), None while it does not
    apply; ``declared`` the declared components' terms (``algos.components``), by name."""

    td3: torch.Tensor
    fork: torch.Tensor | None = None
    fork_weight: float = 0.0
    declared: Mapping[str, TermValue] = field(default_factory=dict)

    def total(self) -> torch.Tensor:
        """The actor's loss, the sum of the enabled terms:

        TD3:           L = td3
        FORK (eq. 8):  L = td3 + w * fork
        a declared term with a Q scale (BC's lambda, eq. 9):
                       L = lambda * td3 [+ w * fork] + its loss
                       or, with ``scale_all``, L = lambda * (td3 [+ w * fork]) + its loss
        any other declared term adds its loss.

        With BC's ``bc_normalise="q"`` lambda normalises the Q term exactly as in TD3+BC (it
        replaces -Q1(s, pi(s)) by -lambda Q1(s, pi(s))) and the FORK terms keep their own
        weight w; with ``all`` lambda scales every Q and reward term of eq. 9, so that the
        BC term keeps its relative strength when FORK is on.
        """
        td3, fork, w = self.td3, self.fork, self.fork_weight
        scale, scale_all = None, False
        for value in self.declared.values():
            if value.q_scale is not None:
                scale = value.q_scale if scale is None else scale * value.q_scale
                scale_all = scale_all or value.scale_all
        rl = td3 if scale is None else scale * td3
        if fork is not None:
            rl = scale * (td3 + w * fork) if scale is not None and scale_all else rl + w * fork
        for value in self.declared.values():
            if value.loss is not None:
                rl = rl + value.loss
        return rl


def adaptive_fork_weight(recent_returns: Sequence[float], base_weight: float,
                         target_return: float) -> float:
    """Eq. 7: w = w0 * (1 - clip(mean of the last 100 raw episode returns / r0, 0, 1)).

    Before any episode has finished the mean is taken as 0, so w = w0. The FORK authors'
    code rounds (1 - clip(.)) to 4 decimals; we do not, it changes nothing of substance.
    """
    window = list(recent_returns)[-100:]
    mean_return = sum(window) / len(window) if window else 0.0
    progress = min(max(mean_return / target_return, 0.0), 1.0)
    return base_weight * (1.0 - progress)


@torch.no_grad()
def polyak_update(target_params: Sequence[torch.Tensor], params: Sequence[torch.Tensor],
                  tau: float) -> None:
    """theta' <- tau * theta + (1 - tau) * theta', in one fused op over all tensors.

    Without ``no_grad`` the in-place update of a target from parameters that require grad
    records an autograd node on the target every call: the targets then carry an ever
    longer graph, and memory grows with every update (about 28 MB per 1000 updates even
    with 32-wide networks)."""
    torch._foreach_lerp_(target_params, params, tau)
