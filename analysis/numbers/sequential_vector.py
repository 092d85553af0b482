"""The simulation of :mod:`analysis.numbers.sequential_sim`, vectorised over the simulated
studies: the same draws, the same tests and the same decisions as its per-study
:func:`~analysis.numbers.sequential_sim.simulate`, which runs every study through
:func:`analysis.numbers.sequential.step`, at a fraction of the time (the null rows need
50,000 studies each for a standard error of 0.001 at alpha 0.05).

What makes it vectorisable: in these simulations every score is defined and untied, so an
open arm always has as many runs as the baseline (both grow by ``seeds_per_look`` while
it is open) and every open comparison of every study has the same information fractions at
a look; a boundary then depends on the look and on the comparison's Holm level alone, and
is computed once per (look, level). ``tests/test_analysis_sequential_vector.py`` checks that
both give the same :class:`Outcome`, value for value, on
every setting of the README's tables.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cache

import numpy as np
from scipy import special

from .coverage import DISTRIBUTIONS, truths
from .sequential import Design, boundaries, information_fraction, nominal_level, u_null_cdf
from .stats import mann_whitney_p

OPEN, DECIDED, EQUIVALENT, AT_CAP = 0, 1, 2, 3


@dataclass
class Outcome:
    """The simulated studies of one setting, summarised."""

    studies: int
    any_decided: float  # family-wise: some comparison decided (the error rate under the null)
    right: float  # per comparison: decided in the true effect's direction
    wrong: float  # per comparison: decided against it
    equivalent: float
    at_cap: float
    seeds_per_arm: float  # mean seeds an arm ended with
    fixed_any: float  # the fixed design at max_seeds, Holm over the comparisons: any decided
    fixed_right: float
    naive_any: float  # peeking without paying: any look's p <= alpha / m, any comparison


def draws(rng: np.random.Generator, draw, effects: Sequence[float], scale: float, studies: int,
          n: int) -> np.ndarray:
    """(studies, 1 + arms, n): the baseline's runs, then each arm's (the baseline's law plus
    effect x scale), drawn in the order the per-study simulation draws them."""
    out = np.empty((studies, 1 + len(effects), n))
    for s in range(studies):
        out[s, 0] = draw(rng, n)
        for j, e in enumerate(effects, 1):
            out[s, j] = draw(rng, n) + e * scale
    return out


class Tests:
    """One test of every study's arm against its baseline on their first ``n`` runs:
    ``estimate`` and ``p`` per study, ``interval(level)`` its two-sided interval."""

    def __init__(self, test: str, x: np.ndarray, y: np.ndarray) -> None:
        self.test = test
        if test == "welch":
            self._welch(x, y)
        else:
            self._rank(x, y)

    def _welch(self, x: np.ndarray, y: np.ndarray) -> None:
        """The arithmetic of :func:`analysis.numbers.sequential.welch_test`, per row."""
        nx, ny = x.shape[1], y.shape[1]
        mx, my = x.sum(axis=1) / nx, y.sum(axis=1) / ny
        self.estimate = mx - my
        vx = ((x - mx[:, None]) ** 2).sum(axis=1) / (nx - 1) / nx
        vy = ((y - my[:, None]) ** 2).sum(axis=1) / (ny - 1) / ny
        self.se = np.sqrt(vx + vy)
        self.df = (vx + vy) ** 2 / (vx**2 / (nx - 1) + vy**2 / (ny - 1))
        self.p = 2 * special.stdtr(self.df, -np.abs(self.estimate / self.se))

    def _rank(self, x: np.ndarray, y: np.ndarray) -> None:
        """:func:`analysis.numbers.sequential.rank_test` with the Mann-Whitney p, per row."""
        nx, ny = x.shape[1], y.shape[1]
        d = (x[:, :, None] - y[:, None, :]).reshape(len(x), -1)
        u = (d > 0).sum(axis=1)
        self.estimate = np.median(d, axis=1)
        self.p = rank_p_table(nx, ny)[u]
        self.sorted = np.sort(d, axis=1)
        self.cdf = np.asarray(u_null_cdf(nx, ny))

    def interval(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        if self.test == "welch":
            if level <= 0:
                return np.full_like(self.se, -math.inf), np.full_like(self.se, math.inf)
            half = -special.stdtrit(self.df, level / 2) * self.se
            return self.estimate - half, self.estimate + half
        k = int(np.sum(self.cdf <= level / 2 + 1e-12))
        if k == 0:
            inf = np.full(len(self.sorted), math.inf)
            return -inf, inf
        return self.sorted[:, k - 1], self.sorted[:, self.sorted.shape[1] - k]


@cache
def rank_p_table(nx: int, ny: int) -> np.ndarray:
    """The exact two-sided Mann-Whitney p of untied runs for each U = 0..nx ny, each from
    :func:`analysis.numbers.stats.mann_whitney_p` itself on runs with that U (without ties
    the p depends on U alone)."""
    y = np.arange(ny, dtype=float)
    table = []
    for u in range(nx * ny + 1):
        below = [min(ny, max(0, u - ny * i)) for i in range(nx)]  # y's under each x, sum u
        # just above the y's each is to pass, and no two alike: ties would change the ranks
        x = np.array(below, dtype=float) - 0.5 + 1e-3 * np.arange(nx)
        table.append(mann_whitney_p(x, y))
    return np.array(table)


def _counts_by_look(design: Design, first: int) -> list[int]:
    """Runs per open arm (and the baseline) at each look: first, first + k, ..., the cap."""
    counts, n = [], first
    while True:
        counts.append(n)
        if n >= design.max_seeds:
            return counts
        n = min(design.max_seeds, n + design.seeds_per_look)


class _Levels:
    """Nominal p levels of the boundaries at one look, by Holm level (cached)."""

    def __init__(self, design: Design, fractions: tuple[float, ...], final: bool) -> None:
        self.design, self.fractions, self.final = design, fractions, final
        self._cache: dict[float, float] = {}

    def of(self, alpha: float) -> float:
        if alpha not in self._cache:
            self._cache[alpha] = 0.0 if alpha <= 0 else nominal_level(
                boundaries(self.fractions, alpha, self.design.spending, self.final)[-1])
        return self._cache[alpha]

    def array(self, alphas: np.ndarray) -> np.ndarray:
        return np.array([self.of(float(a)) for a in alphas])


def _holm(status: np.ndarray, weights: np.ndarray, p: np.ndarray, fresh: np.ndarray,
          levels: _Levels, alpha: float) -> None:
    """One look's efficacy decisions under Holm's graph, in place: a comparison is decided
    when its p reaches the level of its current share of alpha; its share then passes, in
    equal parts, to every comparison not decided; repeated while decisions come."""
    m = status.shape[1]
    while True:
        changed = False
        for j in range(m):
            rows = np.flatnonzero(fresh[:, j] & (status[:, j] == OPEN))
            if len(rows) == 0:
                continue
            hit = rows[p[rows, j] <= levels.array(alpha * weights[rows, j])]
            if len(hit) == 0:
                continue
            changed = True
            status[hit, j] = DECIDED
            share = weights[hit, j].copy()
            weights[hit, j] = 0.0
            others = status[hit] != DECIDED
            count = others.sum(axis=1)
            give = count > 0
            weights[hit[give]] += (share[give] / count[give])[:, None] * others[give]
        if not changed:
            return


def _look(design: Design, state: dict, tests: list[Tests], k: int, counts: list[int],
          margin: float) -> None:
    """Look ``k`` of every study still open: decisions, then equivalence and the cap."""
    status, m = state["status"], len(tests)
    n = counts[k]
    fractions = tuple(information_fraction(c, c, design.max_seeds) for c in counts[:k + 1])
    final = n >= design.max_seeds
    fresh = status == OPEN
    p = np.column_stack([t.p for t in tests])
    _holm(status, state["weights"], p, fresh, _Levels(design, fractions, final), design.alpha)
    simultaneous = nominal_level(boundaries(fractions, design.alpha / m, design.spending,
                                            final)[-1])
    for j, t in enumerate(tests):
        rows = fresh[:, j]
        low, high = t.interval(simultaneous)
        still = rows & (status[:, j] == OPEN)
        if math.isfinite(margin):
            equivalent = still & (-margin < low) & (high < margin)
            status[equivalent, j] = EQUIVALENT
            still &= ~equivalent
        if final:
            status[still, j] = AT_CAP
        state["estimate"][rows, j] = t.estimate[rows]
        state["seeds"][rows, j] = n


def sequential(design: Design, data: np.ndarray, test: str, first: int,
               margin: float) -> dict:
    """Every study through its looks: each comparison's final status, last estimate and
    seeds."""
    studies, m = data.shape[0], data.shape[1] - 1
    state = {"status": np.full((studies, m), OPEN), "weights": np.full((studies, m), 1.0 / m),
             "estimate": np.full((studies, m), math.nan), "seeds": np.zeros((studies, m), int)}
    counts = _counts_by_look(design, first)
    for k, n in enumerate(counts):
        if not (state["status"] == OPEN).any():
            break
        tests = [Tests(test, data[:, j, :n], data[:, 0, :n]) for j in range(1, m + 1)]
        _look(design, state, tests, k, counts, margin)
    return state


def fixed_and_naive(design: Design, data: np.ndarray, test: str, first: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """On the same draws: the fixed design at max_seeds with Holm (decided, per study and
    comparison), naive peeking (every look at alpha / m: any comparison, per study) and the
    fixed design's estimates."""
    studies, m = data.shape[0], data.shape[1] - 1
    full = [Tests(test, data[:, j], data[:, 0]) for j in range(1, m + 1)]
    p = np.column_stack([t.p for t in full])
    holm = np.zeros((studies, m), bool)
    order = np.argsort(p, axis=1, kind="stable")
    going = np.ones(studies, bool)
    for rank in range(m):
        i = order[:, rank]
        ok = going & (p[np.arange(studies), i] <= design.alpha / (m - rank))
        holm[np.flatnonzero(ok), i[ok]] = True
        going = ok
    n = design.max_seeds
    looks = sorted({min(n, first + k * design.seeds_per_look) for k in range(n)})
    naive = np.zeros(studies, bool)
    for k in looks:
        for j in range(1, m + 1):
            naive |= Tests(test, data[:, j, :k], data[:, 0, :k]).p <= design.alpha / m
    return holm, naive, np.column_stack([t.estimate for t in full])


def simulate(design: Design, distribution: str, effects: Sequence[float], studies: int,
             seed: int = 0, margin_sd: float = math.inf, contrast: bool = True,
             test: str = "welch", first: int = 3):
    """:func:`analysis.numbers.sequential_sim.simulate`, vectorised: the same arguments,
    draws and :class:`Outcome`."""
    _, draw = DISTRIBUTIONS[distribution]
    scale = truths(distribution)["sd"]
    margin = margin_sd * scale if math.isfinite(margin_sd) else math.inf
    design = replace(design, margins={} if math.isinf(margin) else {"final_return": margin})
    data = draws(np.random.default_rng(seed), draw, effects, scale, studies, design.max_seeds)
    state = sequential(design, data, test, first, margin)
    status, m = state["status"], len(effects)
    truth = np.sign(np.asarray(effects, float))
    decided = status == DECIDED
    right = decided & (truth != 0) & (np.sign(state["estimate"]) == truth)
    per = studies * m
    fixed_any = fixed_right = naive_any = math.nan
    if contrast:
        holm, naive, estimates = fixed_and_naive(design, data, test, first)
        fixed_any = float(holm.any(axis=1).sum()) / studies
        fixed_right = float((holm & (truth != 0) & (np.sign(estimates) == truth)).sum()) / per
        naive_any = float(naive.sum()) / studies
    return Outcome(studies, float(decided.any(axis=1).sum()) / studies,
                   float(right.sum()) / per, float((decided & ~right).sum()) / per,
                   float((status == EQUIVALENT).sum()) / per, float((status == AT_CAP).sum()) / per,
                   float(state["seeds"].sum()) / per, fixed_any, fixed_right, naive_any)
