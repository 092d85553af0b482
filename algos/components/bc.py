"""Behaviour cloning (TD3+BC, Fujimoto & Gu 2021; the study's eq. 9)."""

from __future__ import annotations

from algos.components import ActorBatch, Component, Logged, Setting, TermValue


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


def term(batch: ActorBatch) -> TermValue:
    """lambda over the Q term (or every Q and reward term), plus the penalty."""
    cfg = batch.cfg
    lam = bc_lambda(batch.q_pi, cfg.bc_alpha)
    penalty = bc_term(batch.pi, batch.action)
    return TermValue(loss=penalty, q_scale=lam, scale_all=cfg.bc_normalise == "all",
                     logged={"bc_term": penalty.detach(), "bc_lambda": lam})


def _check(cfg) -> str | None:
    if cfg.bc and not cfg.bc_alpha > 0:
        return (f"bc_alpha must be > 0 with BC on, got {cfg.bc_alpha!r}: 0 removes the Q term, "
                "so the actor would only imitate its replay (use a variant without bc)")
    return None


COMPONENT = Component(
    name="bc",
    summary="behaviour cloning, eq. 9 (lambda and the penalty)",
    formula="L = lambda * td3 [+ w * fork] + ||pi(s) - a||^2, lambda = alpha / mean|Q1(s, pi(s))|",
    code="algos/components/bc.py: bc_lambda, bc_term, term",
    settings=(
        Setting("bc", bool, True, "behaviour-cloning term of TD3+BC, eq. 9",
                default_text="the variant's"),
        Setting("bc_alpha", float, 2.5, "alpha of TD3+BC's lambda = alpha / mean|Q|", low=0.0),
        # all keeps BC's relative strength with FORK on (eq. 9's FORK terms scale with Q's)
        Setting("bc_normalise", str, "q",
                "q: lambda scales the Q term alone (TD3+BC); all: every Q and reward term, "
                "FORK's included", choices=("q", "all"), later=True),
    ),
    logged=(
        Logged("bc_term", "loss/bc_term", "||pi(s) - a||^2, before lambda"),
        Logged("bc_lambda", "agent/bc_lambda", "lambda = alpha / mean|Q1(s, pi(s))|"),
    ),
    enabled=lambda cfg: cfg.bc,
    term=term,
    check=_check,
)
