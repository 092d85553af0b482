"""Group-sequential decisions: look at a study after each batch of seeds, stop each
comparison as soon as it is decided either way, and pay for the peeking.

The numbers alone (stdlib, numpy, scipy): the alpha-spending functions of Lan and DeMets
(1983), the efficacy boundaries they give for the looks a comparison actually had
(recursive numerical integration of the canonical joint distribution, Jennison and
Turnbull 2000, ch. 19), the tests the study's claims use (Welch's t; a rank test with the
Hodges-Lehmann shift and its Moses interval), repeated confidence intervals (Jennison and
Turnbull 1989) and Holm's procedure over the study's comparisons at every look (the
graphical approach for group-sequential designs, Maurer and Bretz 2013).

How a test with 3 to 10 seeds per arm meets a boundary computed for normal statistics:
its p-value is compared with the boundary's nominal level, the two-sided normal tail
beyond the boundary (the significance-level approach Jennison and Turnbull give for tests
with an unknown variance).
``tests/test_analysis_sequential.py`` checks by simulation that the family-wise error over
all looks stays at alpha; ``python -m analysis.numbers.sequential_sim`` makes the tables of
``analysis/README.md``.

Decisions per comparison, at each look:

- **decided**: the test's p-value is at or below the nominal level of its efficacy
  boundary at its current Holm level (alpha / m at first; a decided comparison's level
  passes in equal shares to those not yet decided);
- **equivalent**: its repeated confidence interval, at the simultaneous level 1 - alpha / m
  (valid over every look and comparison together), lies inside +-margin;
- **at the cap**: its last look (max seeds) passed with neither; the interval is reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import optimize, special
from scipy import stats as sps

SPENDING = ("obf", "pocock")
SPENDING_NAMES = {"obf": "Lan-DeMets O'Brien-Fleming", "pocock": "Lan-DeMets Pocock"}
# Differences that do not matter, per score, in the score's units (see analysis/README.md).
DEFAULT_MARGINS = {"final_return": 50.0, "auc": 50.0, "steps_to_threshold": 20000.0,
                   "frac_above_after": 0.2}
OPEN, DECIDED, EQUIVALENT, AT_CAP = "open", "decided", "equivalent", "at the cap"
_GRID = 401  # points per look of the numerical integration (odd: Simpson's rule; 801 agrees to 1e-9)
_TAIL = 8.0  # the continuation region is cut at 8 sd where it has no boundary


@dataclass(frozen=True)
class Design:
    """A group-sequential design: family-wise ``alpha`` (two-sided) spent over the looks by
    ``spending``; at most ``max_seeds`` seeds per arm, ``seeds_per_look`` more each look;
    ``margins``: per score, the difference that does not matter."""

    alpha: float = 0.05
    spending: str = "obf"
    max_seeds: int = 10
    seeds_per_look: int = 2
    margins: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_MARGINS))

    def __post_init__(self):
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha!r}")
        if self.spending not in SPENDING:
            raise ValueError(f"unknown spending {self.spending!r}; valid: {', '.join(SPENDING)}")
        if self.max_seeds < 2 or self.seeds_per_look < 1:
            raise ValueError(f"max_seeds must be >= 2 and seeds_per_look >= 1, got "
                             f"{self.max_seeds} and {self.seeds_per_look}")
        bad = [k for k, v in self.margins.items() if not (v > 0 and math.isfinite(v))]
        if bad:
            raise ValueError(f"margin of {bad[0]} must be a number > 0, got "
                             f"{self.margins[bad[0]]!r}")

    def margin(self, score: str) -> float:
        return float(self.margins.get(score, math.inf))

    def to_dict(self) -> dict:
        return {"alpha": self.alpha, "spending": self.spending, "max_seeds": self.max_seeds,
                "seeds_per_look": self.seeds_per_look, "margins": dict(self.margins)}

    @classmethod
    def from_dict(cls, d: Mapping) -> Design:
        return cls(alpha=float(d["alpha"]), spending=str(d["spending"]),
                   max_seeds=int(d["max_seeds"]), seeds_per_look=int(d["seeds_per_look"]),
                   margins={k: float(v) for k, v in (d.get("margins") or {}).items()})


# ---- spending and boundaries ----------------------------------------------------------------


def spent(t: float, alpha: float, spending: str) -> float:
    """The two-sided alpha spent by information fraction ``t`` (0 to 1)."""
    t = min(max(float(t), 0.0), 1.0)
    if t == 0.0:
        return 0.0
    if spending == "obf":  # 2 - 2 Phi(z_{alpha/2} / sqrt(t))
        return float(2 * sps.norm.sf(sps.norm.isf(alpha / 2) / math.sqrt(t)))
    if spending == "pocock":  # alpha log(1 + (e - 1) t)
        return float(alpha * math.log(1 + (math.e - 1) * t))
    raise ValueError(f"unknown spending {spending!r}; valid: {', '.join(SPENDING)}")


def _simpson(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(lo, hi, _GRID)
    w = np.ones(_GRID)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return x, w * (hi - lo) / (3 * (_GRID - 1))


def _half_width(c: float, t: float) -> float:
    return (c if math.isfinite(c) else _TAIL) * math.sqrt(t)


def _exit_probability(c: float, x: np.ndarray, mass: np.ndarray, t: float, dt: float) -> float:
    """P(|B(t)| >= c sqrt(t)) for paths still inside at the previous look (``mass``: the
    sub-density there times the quadrature weights, on points ``x``), ``dt`` later."""
    b, s = c * math.sqrt(t), math.sqrt(dt)
    return float(mass @ (special.ndtr((x - b) / s) + special.ndtr((-b - x) / s)))


def _boundary(increment: float, x: np.ndarray, mass: np.ndarray, t: float, dt: float) -> float:
    if increment <= 1e-15:
        return math.inf  # nothing to spend at this look
    return float(optimize.brentq(lambda c: _exit_probability(c, x, mass, t, dt) - increment,
                                 1e-6, 40, xtol=1e-10))


@lru_cache(maxsize=4096)
def _bounds(fractions: tuple[float, ...], alpha: float, spending: str,
            final: bool) -> tuple[float, ...]:
    cum = [spent(t, alpha, spending) for t in fractions]
    if final:
        cum[-1] = alpha  # the last look spends whatever is left
    increments = np.diff([0.0, *cum])
    c1 = float(sps.norm.isf(increments[0] / 2)) if increments[0] > 0 else math.inf
    bounds = [c1]
    # Work on the score scale B(t) = Z(t) sqrt(t): a Brownian motion, increments N(0, dt).
    x, w = _simpson(-_half_width(c1, fractions[0]), _half_width(c1, fractions[0]))
    density = sps.norm.pdf(x, scale=math.sqrt(fractions[0]))
    for k in range(1, len(fractions)):
        t, dt = fractions[k], fractions[k] - fractions[k - 1]
        mass = w * density
        c = _boundary(float(increments[k]), x, mass, t, dt)
        bounds.append(c)
        y, w = _simpson(-_half_width(c, t), _half_width(c, t))
        s = math.sqrt(dt)
        kernel = np.exp(-0.5 * ((y[:, None] - x[None, :]) / s) ** 2) / (s * math.sqrt(2 * math.pi))
        density, x = kernel @ mass, y
    return tuple(bounds)


def boundaries(fractions: Sequence[float], alpha: float, spending: str = "obf",
               final: bool = False) -> list[float]:
    """Two-sided efficacy boundaries |Z| >= c_k at the looks with information ``fractions``
    (increasing, in (0, 1]); ``final``: the last look spends all of ``alpha``. A look that
    spends nothing has c = inf."""
    fr = tuple(round(float(t), 12) for t in fractions)
    if not fr or any(b <= a for a, b in zip(fr, fr[1:])) or fr[0] <= 0 or fr[-1] > 1:
        raise ValueError(f"information fractions must increase within (0, 1], got {fr}")
    return list(_bounds(fr, float(alpha), spending, bool(final)))


def nominal_level(c: float) -> float:
    """The two-sided normal tail beyond a boundary: the p-value a test must reach."""
    return 0.0 if math.isinf(c) else float(2 * special.ndtr(-c))


def information_fraction(n: int, n_baseline: int, max_seeds: int) -> float:
    """A two-sample comparison's information relative to ``max_seeds`` per group:
    (1/N + 1/N) / (1/n + 1/m), capped at 1."""
    if n < 1 or n_baseline < 1:
        return 0.0
    return min(1.0, (2.0 / max_seeds) / (1.0 / n + 1.0 / n_baseline))


# ---- the tests --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TestResult:
    """One test at one look: the arm minus the baseline."""

    n: int
    n_baseline: int
    estimate: float  # mean difference (Welch) or Hodges-Lehmann shift (rank)
    statistic: float  # Welch's t, or the arm's Mann-Whitney U
    df: float  # Welch's degrees of freedom (NaN for the rank test)
    p: float  # two-sided; NaN: no test possible
    interval: Callable[[float], tuple[float, float]]  # two-sided interval at a level


def welch_test(x: np.ndarray, y: np.ndarray) -> TestResult:
    """Welch's t-test of mean(x) - mean(y), with its interval at any level."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    nx, ny = len(x), len(y)
    if nx < 2 or ny < 2:
        diff = float(x.mean() - y.mean()) if nx and ny else math.nan
        return TestResult(nx, ny, diff, math.nan, math.nan, math.nan, _unbounded)
    mx, my = float(x.sum()) / nx, float(y.sum()) / ny
    diff = mx - my
    vx = float(((x - mx) ** 2).sum()) / (nx - 1) / nx  # the squared standard errors
    vy = float(((y - my) ** 2).sum()) / (ny - 1) / ny
    se = math.sqrt(vx + vy)
    if se == 0:
        return TestResult(nx, ny, diff, math.nan, math.nan, math.nan, _unbounded)
    df = (vx + vy) ** 2 / (vx**2 / (nx - 1) + vy**2 / (ny - 1))
    t = diff / se

    def interval(level: float) -> tuple[float, float]:
        if level <= 0:
            return -math.inf, math.inf
        half = -float(special.stdtrit(df, level / 2)) * se  # precise for tiny levels
        return diff - half, diff + half

    return TestResult(nx, ny, diff, t, df, float(2 * special.stdtr(df, -abs(t))), interval)


def _unbounded(level: float) -> tuple[float, float]:
    return -math.inf, math.inf


@lru_cache(maxsize=512)
def u_null_cdf(m: int, n: int) -> tuple[float, ...]:
    """P(U <= u), u = 0..mn, of the Mann-Whitney U of m vs n untied values under the null
    (the coefficients of the Gaussian binomial [m + n choose m], by recursion)."""
    counts = {(0, j): np.ones(1) for j in range(n + 1)}
    counts.update({(i, 0): np.ones(1) for i in range(m + 1)})
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            a, b = counts[(i - 1, j)], counts[(i, j - 1)]  # U gains j when x_i is largest
            out = np.zeros(i * j + 1)
            out[j:j + len(a)] += a
            out[:len(b)] += b
            counts[(i, j)] = out
    c = counts[(m, n)]
    return tuple(float(v) for v in np.cumsum(c) / c.sum())


def _pair_differences(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All x_i - y_j, sorted, twice: pairs of two censored values (both inf) at -inf for the
    interval's lower end and at +inf for its upper end (their difference is unknown)."""
    with np.errstate(invalid="ignore"):
        d = x[:, None] - y[None, :]
    unknown = np.isnan(d)  # inf - inf
    return np.sort(np.where(unknown, -np.inf, d), axis=None), np.sort(
        np.where(unknown, np.inf, d), axis=None)


def rank_test(x: np.ndarray, y: np.ndarray,
              p_value: Callable[[np.ndarray, np.ndarray], float]) -> TestResult:
    """A rank test of x against y: ``p_value`` (two-sided, e.g. Mann-Whitney's), the arm's U,
    the Hodges-Lehmann shift (censored values are inf; two of them tie) and the Moses
    interval (the pairwise differences between two order statistics of U's null law)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    nx, ny = len(x), len(y)
    if nx < 1 or ny < 1:
        return TestResult(nx, ny, math.nan, math.nan, math.nan, math.nan, _unbounded)
    with np.errstate(invalid="ignore"):  # inf - inf: two censored runs, a tie
        d = x[:, None] - y[None, :]
    u = float(np.sum(d > 0) + 0.5 * np.sum((d == 0) | np.isnan(d)))
    estimate = float(np.median(np.where(np.isnan(d), 0.0, d)))
    low_d, high_d = _pair_differences(x, y)
    cdf = np.asarray(u_null_cdf(nx, ny))

    def interval(level: float) -> tuple[float, float]:
        k = int(np.sum(cdf <= level / 2 + 1e-12))  # the largest k: P(U <= k - 1) <= level / 2
        if k == 0:
            return -math.inf, math.inf
        return float(low_d[k - 1]), float(high_d[len(high_d) - k])

    return TestResult(nx, ny, estimate, u, math.nan, float(p_value(x, y)), interval)


# ---- the procedure over looks and comparisons -------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """One of a study's comparisons: an arm against the baseline on a score."""

    name: str
    arm: str
    score: str
    test: str  # "welch" or "rank"
    direction: int = 0  # +1 / -1: the claim says the arm scores higher / lower; 0: none
    env: str = ""


@dataclass(frozen=True)
class Look:
    """A comparison at one look."""

    look: int
    n: int
    n_baseline: int
    fraction: float
    estimate: float
    statistic: float
    df: float
    p: float
    alpha: float  # the comparison's Holm level at this look
    boundary: float  # |Z| boundary at that level (inf: this look spends nothing)
    level: float  # its nominal p level
    interval: tuple[float, float]  # repeated CI at the simultaneous level 1 - alpha / m
    interval_level: float  # its nominal two-sided level
    status: str  # open, decided, equivalent, at the cap
    final: bool


@dataclass
class State:
    """Where each comparison of a study stands after the looks so far."""

    design: Design
    comparisons: tuple[Comparison, ...]
    weights: dict[str, float] = field(default_factory=dict)  # Holm: share of alpha
    status: dict[str, str] = field(default_factory=dict)
    fractions: dict[str, list[float]] = field(default_factory=dict)  # looks with a test
    history: dict[str, list[Look]] = field(default_factory=dict)
    decided_alpha: dict[str, float] = field(default_factory=dict)  # its level when decided

    def __post_init__(self):
        names = [c.name for c in self.comparisons]
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"comparisons need distinct names, got {names}")
        for name in names:
            self.weights.setdefault(name, 1.0 / len(names))
            self.status.setdefault(name, OPEN)
            self.fractions.setdefault(name, [])
            self.history.setdefault(name, [])

    def open(self) -> list[Comparison]:
        return [c for c in self.comparisons if self.status[c.name] == OPEN]


def _reject(state: State, name: str) -> None:
    """Holm's graph: a decided comparison's share of alpha goes, in equal parts, to every
    comparison not decided (decided ones keep nothing; stopped ones keep theirs)."""
    share = state.weights[name]
    state.weights[name] = 0.0
    others = [c.name for c in state.comparisons if state.status[c.name] != DECIDED]
    for other in others:
        state.weights[other] += share / len(others)


def step(state: State, look: int, tests: Mapping[str, tuple[TestResult, bool]]) -> State:
    """One look: ``tests`` maps each open comparison with data to its test and whether this
    is its last look. Decides efficacy under Holm (repeating while levels pass on), then
    equivalence and the cap; records a :class:`Look` per comparison tested."""
    d, m = state.design, len(state.comparisons)
    fresh: dict[str, tuple[TestResult, bool, tuple[float, ...]]] = {}
    for c in state.open():
        if c.name not in tests:
            continue
        result, final = tests[c.name]
        t = information_fraction(result.n, result.n_baseline, d.max_seeds)
        past = state.fractions[c.name]
        if math.isnan(result.p) or t <= (past[-1] if past else 0.0) + 1e-12:
            if final:  # no new information at the cap: it stays undecided
                _close_at_cap(state, c, look, result)
            continue
        fresh[c.name] = (result, final, (*past, t))
    changed = True
    while changed:  # a decision raises the others' levels: test again
        changed = False
        for name, (result, final, fr) in fresh.items():
            if state.status[name] == OPEN and result.p <= _level(state, name, fr, final):
                state.status[name] = DECIDED
                state.decided_alpha[name] = d.alpha * state.weights[name]
                _reject(state, name)
                changed = True
    for c in state.comparisons:
        if c.name not in fresh:
            continue
        result, final, fr = fresh[c.name]
        state.fractions[c.name] = list(fr)
        simultaneous = nominal_level(boundaries(fr, d.alpha / m, d.spending, final)[-1])
        low, high = result.interval(simultaneous)
        if state.status[c.name] == OPEN:
            margin = d.margin(c.score)  # inf: no margin given, no equivalence stop
            if math.isfinite(margin) and -margin < low and high < margin:
                state.status[c.name] = EQUIVALENT
            elif final:
                state.status[c.name] = AT_CAP
        alpha = state.decided_alpha.get(c.name, d.alpha * state.weights[c.name])
        c_k = boundaries(fr, alpha, d.spending, final)[-1] if alpha > 0 else math.inf
        state.history[c.name].append(Look(
            look, result.n, result.n_baseline, fr[-1], result.estimate, result.statistic,
            result.df, result.p, alpha, c_k, nominal_level(c_k), (low, high), simultaneous,
            state.status[c.name], final))
    return state


def _level(state: State, name: str, fractions: tuple[float, ...], final: bool) -> float:
    alpha = state.design.alpha * state.weights[name]
    if alpha <= 0:
        return 0.0
    return nominal_level(boundaries(fractions, alpha, state.design.spending, final)[-1])


def _close_at_cap(state: State, c: Comparison, look: int, result: TestResult) -> None:
    state.status[c.name] = AT_CAP
    last = state.history[c.name][-1] if state.history[c.name] else None
    level = last.interval_level if last else 0.0
    alpha = last.alpha if last else state.design.alpha * state.weights[c.name]
    state.history[c.name].append(Look(
        look, result.n, result.n_baseline, last.fraction if last else 0.0, result.estimate,
        result.statistic, result.df, result.p, alpha, math.inf, 0.0, result.interval(level),
        level, AT_CAP, True))


def is_final(design: Design, n_seeds: int, n_baseline_seeds: int) -> bool:
    """A comparison's last look: both its groups ran ``max_seeds`` seeds."""
    return n_seeds >= design.max_seeds and n_baseline_seeds >= design.max_seeds


def next_counts(state: State, seeds: Mapping[str, int], baseline: str) -> dict[str, int]:
    """Seeds per variant at the next look: ``seeds_per_look`` more (up to ``max_seeds``)
    for each arm with an open comparison, and for the baseline while any is open. Only the
    variants that grow are named; empty: no further look."""
    d = state.design
    arms = {c.arm for c in state.open()}
    grow = sorted(arms | ({baseline} if arms else set()))
    out = {v: min(d.max_seeds, seeds[v] + d.seeds_per_look) for v in grow}
    return {v: n for v, n in out.items() if n > seeds[v]}


def replay(state: State, looks: Sequence[Mapping[str, tuple[TestResult, bool]]]) -> State:
    """Every look in order, from a fresh state."""
    for k, tests in enumerate(looks, 1):
        step(state, k, tests)
    return state


def new_state(design: Design, comparisons: Sequence[Comparison]) -> State:
    return State(design, tuple(comparisons))


__all__ = ["Design", "Comparison", "Look", "State", "TestResult", "boundaries", "is_final",
           "information_fraction", "new_state", "next_counts", "nominal_level", "rank_test",
           "replay", "spent", "step", "welch_test"]
