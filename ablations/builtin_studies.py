"""The built-in studies, as data: one entry per study, with the keys of a study file
(:mod:`ablations.definitions`). :mod:`ablations.studies` builds them in this order, then
``all``, the union of them. A component declared in :mod:`algos.components` brings its own
one-factor study here (before ``memory``); ``register_one_factor`` in
:mod:`ablations.studies` appends further ones at run time.

The first level of every factor is the base agent's default, so that the baseline of each
one-factor study is the same td3-fork-bc run (checked by tests/test_ablations_cli.py), and
each study's arms are pinned by tests/test_builtin_studies_pinned.py: a change here changes
the identity of stored experiments, which then no longer resume.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from algos import components

FEED_FORWARD = ("td3", "td3-fork", "td3-bc", "td3-fork-bc")


def one_factor(name: str, field: str, levels: Sequence[Any], description: str) -> dict[str, Any]:
    """The entry of a one-factor study of ``field`` on the base agent: ``levels`` as a study
    file writes them (``True``, ``"q"``, ``"400-300"``), the first the base agent's default."""
    return {"name": name, "description": description,
            "factors": [{"key": field, "levels": list(levels)}]}


BUILT_IN: list[dict[str, Any]] = [
    {"name": "components", "description": "the 2x2 of FORK x BC on TD3",
     "columns": ["fork", "bc"], "arms": [{"preset": p} for p in FEED_FORWARD]},
    {"name": "init",
     "description": "weight initialisation: Xavier (bias 0.001), orthogonal, PyTorch default",
     "factors": [{"key": "init", "levels": ["xavier", "orthogonal", "default"]}]},
    {"name": "warmup", "description": "uniform-random steps before the policy acts and updates start",
     "factors": [{"key": "warmup", "levels": [10_000, 5_000, 20_000]}]},
    {"name": "hidden", "description": "actor and critic hidden sizes: 400-300 vs FORK's 256-256",
     "factors": [{"key": "hidden", "levels": ["400-300", "256-256"]}]},
    {"name": "shaping", "description": "reward shaping of the stored rewards (5r, fall -100 -> -5)",
     "factors": [{"key": "reward_shaping", "levels": [True, False]}]},
    # The notebook rule flips one other setting, with failure replay on: an arm of its own,
    # and failure_rule a factor column of the study.
    {"name": "failure-replay",
     "description": "failure replay on (the bank rule: a success kept per 5 failures) and off, "
                    "and the FORK authors' notebook rule",
     "factors": [{"key": "failure_replay", "levels": [True, False]}],
     "arms": [{"set": {"failure_rule": "notebook"}}]},
    {"name": "adaptive-weight", "description": "FORK's adaptive weight (eq. 7) vs a constant 0.6",
     "factors": [{"key": "adaptive_weight", "levels": [True, False]}]},
    {"name": "bc-alpha",
     "description": "TD3+BC's alpha (2.5 is TD3+BC's default), and lambda over every actor term",
     "factors": [{"key": "bc_alpha", "levels": [2.5, 1.0, 10.0]}],
     "arms": [{"set": {"bc_normalise": "all"}}]},
    {"name": "schedule",
     "description": "one update per env step vs all updates at the end of each episode",
     "factors": [{"key": "update_schedule", "levels": ["step", "episode"]}]},
    # Each declared component's own study (algos.components), from its declaration.
    *(one_factor(s.name, s.setting, s.levels, s.description) for s in components.studies()),
    # Baseline: the study's agent; compare td3 with lstm-td3 by reporting with --baseline td3.
    {"name": "memory", "description": "LSTM memory in actor and critics, with and without FORK+BC",
     "columns": ["memory", "fork", "bc"],
     "arms": [{"preset": p} for p in ("td3-fork-bc", "lstm-td3-fork-bc", "td3", "lstm-td3")]},
]
