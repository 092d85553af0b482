"""What the group-sequential design of :mod:`analysis.numbers.sequential` does, by simulation with a
known truth: its family-wise error over all looks under the null, its power, how often it
stops as equivalent, and the seeds it uses against a fixed 10 per arm.

``python -m analysis sequential-sim`` (or ``python -m analysis.numbers.sequential_sim``)
prints the tables of ``analysis/README.md``; ``--studies`` fewer for a quick look. Each
simulated study runs exactly as ``python -m ablations run STUDY --until-decided`` does: the
first look at 3 seeds per arm, then 2 more seeds per look for the arms still open (and the
baseline while any is), at most 10. :func:`simulate` runs each study through the same
:func:`analysis.numbers.sequential.step`; the tables come from
:func:`analysis.numbers.sequential_vector.simulate`, which decides every study as it does
(a test checks it, value for value), vectorised over the studies. Scores are drawn from the
distributions of :mod:`analysis.numbers.coverage`; effects are in units of the baseline's
standard deviation.

Every row of one setting (scores, test, comparisons) draws from the same seed: its null row,
its effect rows (the same draws shifted by the effect) and, for normal scores, Welch's t and
one comparison, the spending table's rows, so that the tables agree where they show the
same design, and differ only where the design differs (the effects table stops at
equivalence within a margin of 1 sd; the null table does not). Seeded: the tables are the
same on every machine.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from .coverage import DISTRIBUTIONS, truths
from .sequential import (
    AT_CAP,
    DECIDED,
    EQUIVALENT,
    Comparison,
    Design,
    TestResult,
    is_final,
    new_state,
    next_counts,
    rank_test,
    step,
    welch_test,
)
from .sequential_vector import Outcome
from .sequential_vector import simulate as vectorised
from .stats import mann_whitney_p

FIRST_SEEDS = 3  # the committed studies' seeds: the first look
BASELINE = "baseline"


TESTS = {"welch": "Welch's t", "rank": "Mann-Whitney"}


def tester(test: str) -> Callable[[np.ndarray, np.ndarray], TestResult]:
    """The test a comparison uses, as the study's claims do (the rank test: their p)."""
    if test == "welch":
        return welch_test
    return lambda x, y: rank_test(x, y, mann_whitney_p)


def simulate_study(design: Design, rng: np.random.Generator, draw: Callable, effects: Sequence[float],
                   scale: float, first: int = FIRST_SEEDS, test: str = "welch"):
    """One study: a baseline and one arm per effect (arm = baseline's law + effect x scale),
    each compared on one score with ``test``. Returns the final state, the seeds per
    variant and the data (for the fixed and naive designs on the same draws)."""
    arms = [f"arm{i}" for i in range(len(effects))]
    state = new_state(design, [Comparison(a, a, "final_return", test) for a in arms])
    n, run_test = design.max_seeds, tester(test)
    data = {BASELINE: draw(rng, n), **{a: draw(rng, n) + e * scale for a, e in zip(arms, effects)}}
    seeds = {v: first for v in data}
    look = 1
    while True:
        tests = {c.name: (run_test(data[c.arm][:seeds[c.arm]], data[BASELINE][:seeds[BASELINE]]),
                          is_final(design, seeds[c.arm], seeds[BASELINE]))
                 for c in state.open()}
        step(state, look, tests)
        grow = next_counts(state, seeds, BASELINE)
        if not grow:
            return state, seeds, data
        seeds.update(grow)
        look += 1


def _fixed_and_naive(design: Design, data: dict, first: int, test: str = "welch"
                     ) -> tuple[list[bool], list[bool], list[float]]:
    """On the same draws: the fixed design at max_seeds (Holm), and naive peeking (every look
    at alpha / m, no spending); the fixed design's estimates."""
    arms = [a for a in data if a != BASELINE]
    m, n, run_test = len(arms), design.max_seeds, tester(test)
    fixed = [run_test(data[a], data[BASELINE]) for a in arms]
    order = np.argsort([r.p for r in fixed])
    holm = [False] * m
    for rank, i in enumerate(order):
        if not fixed[i].p <= design.alpha / (m - rank):
            break
        holm[i] = True
    looks = sorted({min(n, first + k * design.seeds_per_look) for k in range(n)})
    naive = [any(run_test(data[a][:k], data[BASELINE][:k]).p <= design.alpha / m
                 for k in looks) for a in arms]
    return holm, naive, [r.estimate for r in fixed]


def simulate(design: Design, distribution: str, effects: Sequence[float], studies: int,
             seed: int = 0, margin_sd: float = math.inf, contrast: bool = True,
             test: str = "welch") -> Outcome:
    """``studies`` simulated studies of one setting; ``margin_sd``: the equivalence margin
    in baseline standard deviations (inf, the default: no equivalence stop, so every
    comparison runs until decided or at the cap, the worst case for the error rate).
    ``contrast``: also the fixed design and naive peeking on the same draws (else NaN)."""
    _, draw = DISTRIBUTIONS[distribution]
    scale = truths(distribution)["sd"]
    margins = {} if math.isinf(margin_sd) else {"final_return": margin_sd * scale}
    design = replace(design, margins=margins)
    rng = np.random.default_rng(seed)
    m = len(effects)
    counts = dict.fromkeys(("any", "right", "wrong", "equivalent", "cap", "seeds", "fixed_any",
                            "fixed_right", "naive"), 0.0)
    for _ in range(studies):
        state, seeds, data = simulate_study(design, rng, draw, effects, scale, test=test)
        counts["any"] += any(state.status[c.name] == DECIDED for c in state.comparisons)
        for i, c in enumerate(state.comparisons):
            status, last = state.status[c.name], state.history[c.name][-1]
            if status == DECIDED:
                right = effects[i] != 0 and np.sign(last.estimate) == np.sign(effects[i])
                counts["right" if right else "wrong"] += 1
            counts["equivalent"] += status == EQUIVALENT
            counts["cap"] += status == AT_CAP
            counts["seeds"] += seeds[c.arm]
        if contrast:
            holm, naive, estimates = _fixed_and_naive(design, data, FIRST_SEEDS, test)
            counts["fixed_any"] += any(holm)
            counts["naive"] += any(naive)
            counts["fixed_right"] += sum(h and e != 0 and np.sign(est) == np.sign(e)
                                         for h, e, est in zip(holm, effects, estimates))
    per = studies * m
    unknown = 1.0 if contrast else math.nan
    return Outcome(studies, counts["any"] / studies, counts["right"] / per, counts["wrong"] / per,
                   counts["equivalent"] / per, counts["cap"] / per, counts["seeds"] / per,
                   unknown * counts["fixed_any"] / studies,
                   unknown * float(counts["fixed_right"]) / per, unknown * counts["naive"] / studies)


# ---- the README's tables ------------------------------------------------------------------------

NULL_ROWS = [*((d, "welch", m) for d in DISTRIBUTIONS for m in (1, 2)),
             ("normal", "rank", 1), ("normal", "rank", 2), ("bimodal", "rank", 1)]
STUDIES = 50_000  # per row: a standard error of at most 0.001 for an error rate up to 0.0527
# One seed per setting, shared by every table's rows of that setting (the module docstring).
SETTING_SEEDS = {setting: 100 + k for k, setting in enumerate(NULL_ROWS)}
EFFECT_SETTINGS = [("normal", "welch", 1), ("normal", "welch", 2), ("skewed", "welch", 1),
                   ("bimodal", "welch", 1), ("normal", "rank", 1)]
EFFECTS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)
SPENDING_EFFECTS = (1.0, 1.5, 2.0, 3.0)
MARGIN_SD = 1.0  # the effect tables' equivalence margin, in baseline sd


def mc_error(p: float, n: int) -> float:
    return float(np.sqrt(max(p, 1e-12) * (1 - p) / n))


def _simulate(design: Design, setting: tuple[str, str, int], effect: float, studies: int,
              **kwargs) -> Outcome:
    """A row of the tables: ``setting``'s draws (its seed), ``effect`` on every arm."""
    dist, test, m = setting
    return vectorised(design, dist, [effect] * m, studies, seed=SETTING_SEEDS[setting],
                      test=test, **kwargs)


def null_table(design: Design, studies: int) -> str:
    lines = ["| scores | test | comparisons | family-wise error over all looks (MC se) | fixed "
             f"n = {design.max_seeds}, Holm | naive peeking (each look at alpha / m) |",
             "|---|---|---|---|---|---|"]
    for dist, test, m in NULL_ROWS:
        o = _simulate(design, (dist, test, m), 0.0, studies)
        # four decimals: at 50,000 studies the error is known to 0.001, enough to tell
        # "at alpha" from "below it"
        lines.append(f"| {DISTRIBUTIONS[dist][0]} | {TESTS[test]} | {m} | {o.any_decided:.4f} "
                     f"({mc_error(o.any_decided, studies):.4f}) | {o.fixed_any:.3f} | "
                     f"{o.naive_any:.3f} |")
    return "\n".join(lines)


def effects_table(design: Design, studies: int) -> str:
    lines = ["| scores | test | comparisons | true effect (baseline sd) | decided, right way | "
             f"decided, wrong way | equivalent (margin {MARGIN_SD:g} sd) | at the cap | mean "
             f"seeds per arm | fixed n = {design.max_seeds}: decided, right way |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for dist, test, m in EFFECT_SETTINGS:
        for effect in EFFECTS:
            o = _simulate(design, (dist, test, m), effect, studies, margin_sd=MARGIN_SD)
            lines.append(f"| {DISTRIBUTIONS[dist][0]} | {TESTS[test]} | {m} | {effect:g} | "
                         f"{o.right:.3f} | {o.wrong:.3f} | {o.equivalent:.3f} | {o.at_cap:.3f} "
                         f"| {o.seeds_per_arm:.2f} | {o.fixed_right:.3f} |")
    return "\n".join(lines)


def spending_table(design: Design, studies: int) -> str:
    """O'Brien-Fleming against Pocock spending, normal scores, one comparison, with the
    effects table's margin and draws (its O'Brien-Fleming cells are that table's)."""
    lines = ["| true effect (baseline sd) | O'Brien-Fleming: decided, right way | mean seeds | "
             "Pocock: decided, right way | mean seeds |", "|---|---|---|---|---|"]
    for effect in SPENDING_EFFECTS:
        cells = []
        for spending in ("obf", "pocock"):
            o = _simulate(replace(design, spending=spending), ("normal", "welch", 1), effect,
                          studies, margin_sd=MARGIN_SD, contrast=False)
            cells += [f"{o.right:.3f}", f"{o.seeds_per_arm:.2f}"]
        lines.append(f"| {effect:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the simulation (here and in ``python -m analysis sequential-sim``)."""
    p.add_argument("--studies", type=int, default=STUDIES,
                   help=f"simulated studies per row of every table (default {STUDIES:,}: a "
                        "standard error of at most 0.001 on the null rows)")
    p.add_argument("--spending", choices=("obf", "pocock"), default="obf",
                   help="the alpha spending of the simulated design, as --until-decided's "
                        "--spending: obf, O'Brien-Fleming (the default), or pocock; the last "
                        "table sets both either way")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.numbers.sequential_sim",
                                description="the simulated tables of the sequential design "
                                            "in analysis/README.md")
    add_arguments(p)
    args = p.parse_args(argv)
    if args.studies < 2:
        p.error(f"--studies must be >= 2, got {args.studies}")
    design = Design(spending=args.spending)
    print(f"Design: alpha {design.alpha:g}, {design.spending} spending, first look at "
          f"{FIRST_SEEDS} seeds, {design.seeds_per_look} more per look, at most "
          f"{design.max_seeds}; {args.studies:,} simulated studies per row; seeded.\n")
    print(null_table(design, args.studies), end="\n\n")
    print(effects_table(design, args.studies), end="\n\n")
    print(spending_table(design, args.studies))
    return 0


if __name__ == "__main__":
    sys.exit(main())
