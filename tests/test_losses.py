"""Each formula of algos.losses pinned with hand-computed numbers."""

import math

import pytest
import torch

from algos import losses
from algos.components import TermValue, bc


def t(*values):
    return torch.tensor(values, dtype=torch.float32).reshape(-1, 1)


def test_clipped_double_q_target_takes_min_and_stops_at_termination():
    # y = r + gamma * not_done * min(q1', q2')
    y = losses.clipped_double_q_target(
        reward=t(1.0, 2.0, -1.0), not_done=t(1.0, 0.0, 1.0),
        next_q1=t(10.0, 5.0, -4.0), next_q2=t(8.0, 7.0, -3.0), gamma=0.5)
    assert y.flatten().tolist() == [1.0 + 0.5 * 8.0, 2.0, -1.0 + 0.5 * -4.0]


def test_smoothing_noise_is_clipped_then_action_is_clipped():
    target_action = torch.tensor([[0.9, -0.2, 0.0]])
    noise = torch.tensor([[0.7, -0.1, -0.8]])
    a = losses.smoothed_target_action(target_action, noise, noise_clip=0.5, low=-1.0, high=1.0)
    # 0.9 + clip(0.7) = 1.4 -> 1.0; -0.2 - 0.1 = -0.3; 0 + clip(-0.8) = -0.5
    assert a.flatten().tolist() == pytest.approx([1.0, -0.3, -0.5])


def test_smoothing_noise_clip_scales_per_dimension():
    half_range = torch.tensor([1.0, 2.0])
    a = losses.smoothed_target_action(torch.zeros(1, 2), torch.tensor([[0.9, 0.9]]),
                                      noise_clip=0.5 * half_range, low=-2.0 * half_range,
                                      high=2.0 * half_range)
    assert a.flatten().tolist() == pytest.approx([0.5, 0.9])


def test_critic_loss_is_sum_of_both_mse():
    loss = losses.critic_loss(t(1.0, 2.0), t(0.0, 0.0), t(0.0, 4.0))
    assert loss.item() == pytest.approx((1 + 4) / 2 + (0 + 16) / 2)


def test_system_loss_is_smooth_l1():
    # |d| = 0.5 -> 0.5 d^2 = 0.125 ; |d| = 2 -> |d| - 0.5 = 1.5 ; mean = 0.8125
    loss = losses.system_loss(torch.tensor([[0.0, 2.0]]), torch.tensor([[0.5, 0.0]]))
    assert loss.item() == pytest.approx(0.8125)


def test_reward_loss_is_mse():
    assert losses.reward_loss(t(1.0, 3.0), t(0.0, 0.0)).item() == pytest.approx(5.0)


def test_fork_actor_term_eq8():
    # -(mean of r0 + g r1 + g^2 q2) with g = 0.5: (1 + 1 + 2.5, 3 + 1 + 5) -> mean 6.75
    term = losses.fork_actor_term(t(1.0, 3.0), t(2.0, 2.0), t(10.0, 20.0), gamma=0.5)
    assert term.item() == pytest.approx(-6.75)


def test_bc_lambda_and_term():
    q = torch.tensor([[2.0], [-6.0]], requires_grad=True)
    lam = bc.bc_lambda(q, alpha=2.5)
    assert lam.item() == pytest.approx(2.5 / 4.0)
    assert not lam.requires_grad  # lambda is a constant for the gradient
    pi = torch.tensor([[0.5, -0.5]])
    a = torch.tensor([[0.0, 0.5]])
    # mean over batch and action dims: (0.25 + 1.0) / 2
    assert bc.bc_term(pi, a).item() == pytest.approx(0.625)


TD3, FORK, LAMBDA, BC = torch.tensor(-3.0), torch.tensor(-10.0), torch.tensor(0.5), torch.tensor(2.0)


def actor_loss(bc_normalise="q", declared=None, **terms) -> float:
    if "bc" in terms:
        bc_value = TermValue(terms.pop("bc"), terms.pop("bc_lambda"), bc_normalise == "all")
        declared = {"bc": bc_value, **(declared or {})}
    return losses.ActorTerms(TD3, declared=declared or {}, **terms).total().item()


def test_actor_loss_sums_only_enabled_terms():
    assert actor_loss() == -3.0
    assert actor_loss(fork=FORK, fork_weight=0.3) == pytest.approx(-3.0 - 3.0)
    assert actor_loss(bc=BC, bc_lambda=LAMBDA) == pytest.approx(-1.5 + 2.0)
    assert actor_loss(fork=FORK, fork_weight=0.3, bc=BC, bc_lambda=LAMBDA) == pytest.approx(
        0.5 * -3.0 - 3.0 + 2.0)


def test_actor_loss_with_lambda_over_every_term():
    # lambda * (td3 + w fork) + bc = 0.5 * (-3 - 3) + 2 = -1
    assert actor_loss(fork=FORK, fork_weight=0.3, bc=BC, bc_lambda=LAMBDA,
                      bc_normalise="all") == pytest.approx(-1.0)
    # without FORK's term, or without BC's lambda, "all" is "q"
    assert actor_loss(bc=BC, bc_lambda=LAMBDA, bc_normalise="all") == pytest.approx(-1.5 + 2.0)
    assert actor_loss(fork=FORK, fork_weight=0.3, bc_normalise="all") == pytest.approx(-6.0)


def test_a_declared_term_without_a_scale_adds_its_loss_alone():
    penalty = {"extra": TermValue(loss=torch.tensor(0.25))}
    assert actor_loss(declared=penalty) == pytest.approx(-3.0 + 0.25)
    # with BC: lambda scales the Q term once, and both losses add
    assert actor_loss(bc=BC, bc_lambda=LAMBDA, declared=penalty) == pytest.approx(
        -1.5 + 2.0 + 0.25)


@pytest.mark.parametrize("returns, expected", [
    ([], 0.6),
    ([150.0] * 100, 0.3),
    ([400.0] * 10, 0.0),
    ([-50.0] * 10, 0.6),
    ([1000.0] * 5 + [75.0] * 100, 0.6 * 0.75),  # only the last 100 count
])
def test_adaptive_weight_eq7(returns, expected):
    w = losses.adaptive_fork_weight(returns, base_weight=0.6, target_return=300.0)
    assert w == pytest.approx(expected)


def test_polyak_step():
    target = [torch.tensor([1.0, 2.0])]
    online = [torch.tensor([3.0, -2.0])]
    losses.polyak_update(target, online, tau=0.25)
    # 0.25 * online + 0.75 * target
    assert target[0].tolist() == pytest.approx([1.5, 1.0])
    assert math.isclose(online[0][0].item(), 3.0)


def test_polyak_step_records_no_graph_on_the_targets():
    # Targets are updated from parameters that require grad; the update must not make them
    # part of an autograd graph (it would grow by one node per update: a memory leak).
    target = [torch.zeros(2)]
    online = [torch.ones(2, requires_grad=True)]
    for _ in range(3):
        losses.polyak_update(target, online, tau=0.5)
    assert target[0].grad_fn is None and not target[0].requires_grad
    assert target[0].tolist() == pytest.approx([0.875, 0.875])
