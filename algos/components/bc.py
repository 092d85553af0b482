"""Behaviour cloning (TD3+BC, Fujimoto & Gu 2021; the study's eq. 9), optionally Q-filtered
(Nair et al. 2018, "Overcoming Exploration in Reinforcement Learning with Demonstrations").

Online, the replay holds every warm-up action (uniform random) and, with failure replay,
five failed episodes per kept success: unfiltered BC pulls the actor toward all of them.
The Q-filter clones a replay action only where the critic rates it above the policy's own.
"""

from __future__ import annotations

from algos.components import ActorBatch, Component, Logged, Setting, Study, TermValue


def bc_lambda(q1_of_policy, alpha: float):
    """Eq. 9's normaliser (TD3+BC): lambda = alpha / mean|Q1(s, pi(s))|, not differentiated."""
    return alpha / q1_of_policy.abs().mean().detach()


def bc_term(policy_action, replay_action):
    """Eq. 9's behaviour-cloning penalty ||pi(s) - a||^2, as the TD3+BC reference code
    computes it: ``F.mse_loss(pi, a)``, the mean over batch *and* action dimensions.

    The study prints eq. 9 with "- ||pi(s) - a||^2" inside an objective that is maximised;
    as a loss to minimise the distance enters with a plus sign, so that behaviour cloning
    penalises (never rewards) moving away from the replayed actions.
    """
    import torch.nn.functional as F  # here, not above: the declaration stays torch-free

    return F.mse_loss(policy_action, replay_action)


def q_filter(q_of_replay_action, q_of_policy):
    """Nair et al.'s Q-filter, 1[Q1(s, a) > Q1(s, pi(s))] per row: 1 where the critic rates
    the replay action above the policy's own; a constant for the actor's gradient."""
    return (q_of_replay_action > q_of_policy).to(q_of_policy.dtype).detach()


def filtered_bc_term(policy_action, replay_action, passes):
    """||pi(s) - a||^2 * 1[Q1(s, a) > Q1(s, pi(s))], the mean over batch and action
    dimensions. A row that fails the filter counts as 0, not as absent (Nair et al. sum over
    the batch): the term weakens as fewer actions pass, and equals :func:`bc_term` when
    every row passes."""
    return ((policy_action - replay_action) ** 2 * passes).mean()


def term(batch: ActorBatch) -> TermValue:
    """lambda over the Q term (or every Q and reward term), plus the penalty (Q-filtered
    with ``bc_filter="q"``)."""
    cfg = batch.cfg
    lam = bc_lambda(batch.q_pi, cfg.bc_alpha)
    logged = {"bc_lambda": lam}
    if cfg.bc_filter == "q":
        passes = q_filter(batch.q1(batch.obs, batch.action), batch.q_pi)
        penalty = filtered_bc_term(batch.pi, batch.action, passes)
        logged["bc_filter_frac"] = passes.mean()
    else:
        penalty = bc_term(batch.pi, batch.action)
    return TermValue(loss=penalty, q_scale=lam, scale_all=cfg.bc_normalise == "all",
                     logged={"bc_term": penalty.detach(), **logged})


def _check(cfg) -> str | None:
    if cfg.bc and not cfg.bc_alpha > 0:
        return (f"bc_alpha must be > 0 with BC on, got {cfg.bc_alpha!r}: 0 removes the Q term, "
                "so the actor would only imitate its replay (use a variant without bc)")
    if not cfg.bc and cfg.bc_filter != "none":
        return (f"bc_filter {cfg.bc_filter!r} needs BC on: it filters the behaviour-cloning "
                f"term, which variant {cfg.variant!r} does not have (use e.g. td3-fork-bc)")
    return None


COMPONENT = Component(
    name="bc",
    summary="behaviour cloning, eq. 9 (lambda and the penalty), optionally Q-filtered "
            "(Nair et al. 2018)",
    formula="L = lambda * td3 [+ w * fork] + ||pi(s) - a||^2 [* 1[Q1(s, a) > Q1(s, pi(s))]], "
            "lambda = alpha / mean|Q1(s, pi(s))|",
    code="algos/components/bc.py: bc_lambda, bc_term, q_filter, filtered_bc_term, term",
    settings=(
        Setting("bc", bool, True, "behaviour-cloning term of TD3+BC, eq. 9",
                default_text="the variant's"),
        Setting("bc_alpha", float, 2.5, "alpha of TD3+BC's lambda = alpha / mean|Q|", low=0.0),
        # all keeps BC's relative strength with FORK on (eq. 9's FORK terms scale with Q's)
        Setting("bc_normalise", str, "q",
                "q: lambda scales the Q term alone (TD3+BC); all: every Q and reward term, "
                "FORK's included", choices=("q", "all"), later=True),
        Setting("bc_filter", str, "none",
                "none: clone every replay action; q: only where Q1(s, a) > Q1(s, pi(s)), "
                "the Q-filter of Nair et al. 2018", choices=("none", "q"), later=True),
    ),
    logged=(
        Logged("bc_term", "loss/bc_term", "||pi(s) - a||^2, before lambda"),
        Logged("bc_lambda", "agent/bc_lambda", "lambda = alpha / mean|Q1(s, pi(s))|"),
        Logged("bc_filter_frac", "agent/bc_filter_frac",
               "the fraction of the batch whose replay action passes the Q-filter"),
    ),
    enabled=lambda cfg: cfg.bc,
    term=term,
    check=_check,
    studies=(Study("bc-filter", "bc_filter", ("none", "q"),
                   "behaviour cloning of every replay action vs only those the critic rates "
                   "above the policy's, Q1(s, a) > Q1(s, pi(s)) (Nair et al. 2018's Q-filter)"),),
)
