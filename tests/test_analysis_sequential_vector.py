"""The vectorised simulation of the group-sequential design gives what the per-study one,
which runs each simulated study through analysis.numbers.sequential.step, gives: the same
Outcome, value for value, on the settings of analysis/README.md's tables."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from analysis.numbers import sequential_sim, sequential_vector
from analysis.numbers.sequential import Design
from analysis.numbers.stats import mann_whitney_p

SETTINGS = [  # (distribution, test, comparisons, effect, margin in sd, spending)
    ("normal", "welch", 1, 0.0, math.inf, "obf"),
    ("normal", "welch", 2, 0.0, math.inf, "obf"),
    ("skewed", "welch", 2, 0.0, math.inf, "obf"),
    ("bimodal", "welch", 1, 0.5, 1.0, "obf"),
    ("normal", "welch", 2, 1.0, 1.0, "obf"),
    ("normal", "welch", 1, 2.0, 1.0, "pocock"),
    ("normal", "rank", 1, 0.0, math.inf, "obf"),
    ("normal", "rank", 2, 1.5, 1.0, "obf"),
    ("bimodal", "rank", 1, 0.0, 1.0, "obf"),
]


@pytest.mark.parametrize("dist, test, m, effect, margin, spending", SETTINGS)
def test_the_vectorised_simulation_decides_every_study_as_step_does(dist, test, m, effect,
                                                                     margin, spending):
    design = Design(spending=spending)
    args = (design, dist, [effect] * m, 120)
    kwargs = dict(seed=7, margin_sd=margin, test=test)
    slow = sequential_sim.simulate(*args, **kwargs)
    fast = sequential_vector.simulate(*args, **kwargs)
    assert dataclasses.asdict(fast) == dataclasses.asdict(slow)


def test_the_rank_tables_p_is_mann_whitneys_for_every_u():
    rng = np.random.default_rng(0)
    table = sequential_vector.rank_p_table(5, 5)
    for _ in range(200):
        x, y = rng.normal(size=5), rng.normal(size=5)
        u = int((x[:, None] > y[None, :]).sum())
        assert table[u] == mann_whitney_p(x, y)
