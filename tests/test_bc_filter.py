"""The Q-filtered behaviour-cloning term (Nair et al. 2018) on the 1-unit networks of
tests/test_agent.py, whose outputs are computed by hand."""

import math

import pytest
import torch

from algos.components import bc
from algos.config import ConfigError, make_config
from tests.test_agent import S, tiny_agent

# Two rows at the same s = 0.5: pi(s) = tanh(0.5) = 0.46212 and Q1(s, pi(s)) = 2 (s + pi) =
# 1.92423. Replay action 0.2: Q1 = 2 (0.5 + 0.2) = 1.4, below, so it is not cloned; 0.9:
# Q1 = 2.8, above, so it is.
PI = math.tanh(S)
Q_PI = 2 * (S + PI)
ACTIONS = (0.2, 0.9)


def _loss_grad_and_stats(agent):
    obs = torch.full((2, 1), S)
    action = torch.tensor([[a] for a in ACTIONS])
    agent.actor.zero_grad()
    with agent._frozen_in_actor_step:
        terms = agent.actor_objective(obs, action, fork_ready=False)
        loss = terms.total()
        loss.backward()
    agent.stats.record_actor_step(terms, loss)
    return loss.item(), agent.actor.net.layers[1].bias.grad.item(), agent.stats.as_floats()


def test_the_filter_keeps_the_rows_whose_replay_action_the_critic_rates_higher():
    passes = bc.q_filter(torch.tensor([[1.4], [2.8]]), torch.tensor([[Q_PI], [Q_PI]]))
    assert passes.flatten().tolist() == [0.0, 1.0]
    assert not passes.requires_grad


def test_the_masked_term_counts_a_filtered_row_as_zero():
    pi = torch.tensor([[PI], [PI]])
    a = torch.tensor([[0.2], [0.9]])
    # mean over the 2 rows x 1 action dim of (pi - a)^2 * mask = (0.46212 - 0.9)^2 / 2
    term = bc.filtered_bc_term(pi, a, torch.tensor([[0.0], [1.0]]))
    assert term.item() == pytest.approx((PI - 0.9) ** 2 / 2, rel=1e-6)
    assert term.item() == pytest.approx(0.095867, rel=1e-4)
    everyone = bc.filtered_bc_term(pi, a, torch.ones(2, 1))
    assert everyone.item() == pytest.approx(bc.bc_term(pi, a).item(), rel=1e-7)


def test_q_filtered_actor_loss_gradient_and_logged_fraction_by_hand():
    loss, grad, stats = _loss_grad_and_stats(tiny_agent("td3-bc", bc_filter="q"))
    lam = 2.5 / Q_PI  # 1.29922
    assert loss == pytest.approx(-lam * Q_PI + (PI - 0.9) ** 2 / 2, rel=1e-5)
    assert loss == pytest.approx(-2.404133, rel=1e-5)
    # d/db2 with dpi/db2 = 1 - pi^2: lambda * -2 (1 - pi^2) from the Q term, and from the
    # one cloned row (pi - 0.9)(1 - pi^2) (2 (pi - a) / 2 rows); the filter passes no gradient
    dpi = 1 - PI**2
    assert grad == pytest.approx(-2 * lam * dpi + (PI - 0.9) * dpi, rel=1e-5)
    assert stats["bc_filter_frac"] == pytest.approx(0.5)
    assert stats["bc_term"] == pytest.approx((PI - 0.9) ** 2 / 2, rel=1e-5)


def test_without_the_filter_every_row_is_cloned_and_no_fraction_is_logged():
    loss, _, stats = _loss_grad_and_stats(tiny_agent("td3-bc"))
    unfiltered = ((PI - 0.2) ** 2 + (PI - 0.9) ** 2) / 2
    assert loss == pytest.approx(-2.5 + unfiltered, rel=1e-5)
    assert math.isnan(stats["bc_filter_frac"])


@pytest.mark.parametrize("variant", ["td3", "td3-fork", "lstm-td3"])
def test_a_filter_without_bc_is_refused_in_one_line(variant):
    with pytest.raises(ConfigError, match=r"^bc_filter 'q' needs BC on: .*variant") as e:
        make_config(variant, bc_filter="q")
    assert "\n" not in str(e.value)


def test_an_unknown_filter_names_the_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown bc filter 'Q'.*valid: none, q"):
        make_config("td3-fork-bc", bc_filter="Q")


def test_the_declaration_gives_its_study_flag_and_column():
    from ablations.studies import STUDIES
    from algos.schema import PROGRESS_COLUMNS

    assert STUDIES["bc-filter"].variant_names == ["bc_filter=none", "bc_filter=q"]
    assert "bc_filter_frac" in PROGRESS_COLUMNS
    assert make_config("td3-fork-bc").bc_filter == "none"


def test_at_its_default_the_filter_is_no_part_of_an_experiment_s_identity():
    """So an experiment stored before the filter existed still resumes, and its runs are
    still reused; a run that uses the filter is told apart."""
    from ablations.studies import plan

    before = plan("components", "smoke", envs=["Pendulum-v1"], variants=["td3-fork-bc"],
                  check_envs=False).identity()
    assert all("bc_filter" not in c for c in before["configs"].values())
    filtered = plan("bc-filter", "smoke", envs=["Pendulum-v1"], check_envs=False).identity()
    assert [c.get("bc_filter") for c in filtered["configs"].values()] == [None, None, "q", "q"]
