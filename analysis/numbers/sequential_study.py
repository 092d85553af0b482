"""A study's group-sequential looks: which comparisons the design decides, their tests at
each look from the per-run scores, and the record ``meta.json`` keeps (``sequential``).

The comparisons are the study's claims (:mod:`analysis.numbers.claims`, each on the score that
tests it: Welch's t for final return and AUC, the claims' Mann-Whitney test for steps to
the threshold and the fraction after), or, for a study without claims, each arm against
the baseline on final return. The numbers come from :mod:`analysis.numbers.sequential`; the runs
come from ``python -m ablations run STUDY --until-decided`` (``ablations/sequential.py``),
which calls :func:`replay` after every look, and the report calls it again on the joined
table, so what the report shows is recomputed from the data, not copied.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from . import claims, stats
from .sequential import (
    AT_CAP,
    DECIDED,
    EQUIVALENT,
    SPENDING_NAMES,
    Comparison,
    Design,
    Look,
    State,
    is_final,
    new_state,
    rank_test,
    step,
    welch_test,
)

WELCH_SCORES = ("final_return", "auc")  # the claims' Welch scores; the others: rank test
K_FINAL = 3  # final return: the mean of the last 3 evaluations, as the report's default


def comparisons(study: str, variants: Sequence[str], envs: Sequence[str],
                baseline: str, definition: Mapping | None = None) -> list[Comparison]:
    """The study's claims on arms it runs, per env, else each arm on final return;
    ``definition``: a user's study's, whose claims count too (``claims.claims_for``)."""
    chosen = [c for c in claims.claims_for(study, definition)
              if c.variant in variants and c.variant != baseline]
    several = len(envs) > 1
    out = []
    for env in envs:
        where = f" on {env}" if several else ""
        if chosen:
            out += [Comparison(f"{c.variant}: {c.score}{where}", c.variant, c.score,
                               "welch" if c.score in WELCH_SCORES else "rank", c.direction, env)
                    for c in chosen]
        else:
            out += [Comparison(f"{v}: final_return{where}", v, "final_return", "welch", 0, env)
                    for v in variants if v != baseline]
    return out


def values(scores: pd.DataFrame, variant: str, env: str, score: str,
           seeds: Sequence[int]) -> np.ndarray:
    """A score's per-run values for ``seeds`` (seed order), as the claims' tests read them:
    censored steps are inf, an undefined fraction NaN (dropped by the tests)."""
    subset = scores[scores["seed"].isin(list(seeds))]
    x = claims.score_values(subset, variant, env, score)
    return x if score != "final_return" and score != "auc" else x[~np.isnan(x)]


def replay(design: Design, comps: Sequence[Comparison], scores: pd.DataFrame,
           looks: Sequence[Mapping[str, Sequence[int]]], baseline: str) -> State:
    """Every look in order: ``looks[k][variant]`` are the seeds of ``variant`` in the data
    at look k + 1 (cumulative)."""
    state = new_state(design, comps)
    for k, seeds in enumerate(looks, 1):
        tests = {}
        for c in state.open():
            if c.arm not in seeds or baseline not in seeds:
                continue
            x = values(scores, c.arm, c.env, c.score, seeds[c.arm])
            y = values(scores, baseline, c.env, c.score, seeds[baseline])
            result = welch_test(x, y) if c.test == "welch" else rank_test(x, y, stats.mann_whitney_p)
            tests[c.name] = (result, is_final(design, len(seeds[c.arm]), len(seeds[baseline])))
        step(state, k, tests)
    return state


# ---- verdicts in words -------------------------------------------------------------------------


def leaning(look: Look, test: str) -> int:
    """+1 when the arm scores higher than the baseline at this look, -1 lower, 0 neither."""
    center = look.n * look.n_baseline / 2 if test == "rank" else 0.0
    return int(np.sign(look.statistic - center)) if not math.isnan(look.statistic) else 0


def verdict(state: State, c: Comparison) -> str:
    """The comparison's verdict in the study's words."""
    status, history = state.status[c.name], state.history[c.name]
    last = history[-1] if history else None
    if status == DECIDED:
        side = leaning(last, c.test)
        if c.direction:
            return "supported" if side == c.direction else "contradicted"
        return "higher than the baseline" if side > 0 else "lower than the baseline"
    if status == EQUIVALENT:
        return f"equivalent within +-{margin_text(state.design.margin(c.score), c.score)}"
    if status == AT_CAP:
        return f"not decided at {state.design.max_seeds} seeds"
    return f"open after look {last.look}" if last else "not tested yet"


def margin_text(margin: float, score: str) -> str:
    if score == "steps_to_threshold":
        return f"{margin:,.0f} steps"
    if score == "frac_above_after":
        return f"{margin:g}"
    return f"{margin:g} points"


def design_words(design: Design, m: int, first: int) -> str:
    return (f"family-wise alpha {design.alpha:g} (two-sided) over {m} comparison"
            f"{'s' if m != 1 else ''}, {SPENDING_NAMES[design.spending]} spending over each "
            f"comparison's information, Holm at every look; the first look at {first} seeds "
            f"per arm, then {design.seeds_per_look} more per look for the arms still open (and "
            f"the baseline while any is), at most {design.max_seeds}")


# ---- the record in meta.json -------------------------------------------------------------------


def _finite(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def look_record(look: Look) -> dict:
    return {"look": look.look, "n": look.n, "n_baseline": look.n_baseline,
            "fraction": round(look.fraction, 6), "estimate": _finite(look.estimate),
            "statistic": _finite(look.statistic), "df": _finite(look.df), "p": _finite(look.p),
            "alpha": look.alpha, "boundary": _finite(look.boundary), "level": look.level,
            "interval": [_finite(look.interval[0]), _finite(look.interval[1])],
            "interval_level": look.interval_level, "status": look.status}


def record(design: Design, state: State, looks: Sequence[Mapping[str, Sequence[int]]],
           baseline: str, first: int, parts: Sequence[str], threshold: float) -> dict:
    """``meta.json``'s ``sequential``: the design, every look's seeds and part, and per
    comparison its looks (n per arm, statistic, boundary, decision) and verdict."""
    return {
        "design": {**design.to_dict(), "first_seeds": first, "k_final": K_FINAL,
                   "threshold": threshold},
        "baseline": baseline,
        "looks": [{"look": k, "part": part, "seeds": {v: sorted(int(s) for s in seeds)
                                                      for v, seeds in look.items()}}
                  for k, (look, part) in enumerate(zip(looks, parts), 1)],
        "comparisons": [{"name": c.name, "arm": c.arm, "env": c.env, "score": c.score,
                         "test": c.test, "direction": c.direction,
                         "status": state.status[c.name], "verdict": verdict(state, c),
                         "seeds": seeds_taken(state, c, looks),
                         "looks": [look_record(x) for x in state.history[c.name]]}
                        for c in state.comparisons],
    }


def seeds_taken(state: State, c: Comparison, looks: Sequence[Mapping[str, Sequence[int]]]
                ) -> int:
    """The arm's seeds at the comparison's last look (its runs, defined score or not)."""
    history = state.history[c.name]
    return len(looks[history[-1].look - 1][c.arm]) if history else 0


def state_from_record(meta_sequential: Mapping, scores: pd.DataFrame) -> tuple[State, list[Comparison]]:
    """Recompute the looks a ``meta.json`` records from the study's scores."""
    d = meta_sequential["design"]
    design = Design.from_dict(d)
    comps = [Comparison(c["name"], c["arm"], c["score"], c["test"], int(c["direction"]),
                        c["env"]) for c in meta_sequential["comparisons"]]
    looks = [x["seeds"] for x in meta_sequential["looks"]]
    return replay(design, comps, scores, looks, meta_sequential["baseline"]), comps


def smallest_p(look: Look, test: str) -> float | None:
    """The smallest p a rank test on this look's runs could give (the exact Mann-Whitney
    test's floor, whatever the runs did) when even that misses the look's boundary: the look
    could not decide the comparison. None for Welch's t, whose p has no floor, for a look that
    spends nothing, and where the floor is below the boundary."""
    if test != "rank" or math.isinf(look.boundary) or min(look.n, look.n_baseline) < 1:
        return None
    if (min(look.n, look.n_baseline) > stats.NORMAL_MIN_RUNS
            and look.n + look.n_baseline > stats.EXACT_MAX_RUNS):
        return None  # the normal approximation: no floor that matters at these sizes
    floor = stats.mann_whitney_min_p(look.n, look.n_baseline)
    return floor if floor > look.level else None
