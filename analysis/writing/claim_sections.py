"""The study's claims in words: the verdict on each, with the numbers that say so, and the
report's "The study's claim" and "Each arm against the baseline" sections, from the tests
and verdicts of :mod:`analysis.numbers.claims`."""

from __future__ import annotations

import math

import pandas as pd

from ..numbers import family, stats
from ..numbers.claims import Claim, claims_for
from ..numbers.intervals import IQM_MIN_RUNS
from . import markdown as md


def verdict_text(claim: Claim, row: dict, budget: str, alpha: float = stats.ALPHA,
                 note: str = "") -> str:
    """The verdict in words, with the numbers that say so; ``note`` (a sentence, e.g. that
    the arms ran on different CPU models) ends it."""
    label = md.score_label(claim.score)
    if row["test"] == family.WELCH:
        center = "mean" if max(row["n"], row["n_baseline"]) < IQM_MIN_RUNS else "IQM"  # no trim below 4
        diff = (f"difference in {center} "
                f"{md.signed_ci(row['diff'], row['diff_ci_low'], row['diff_ci_high'])}")
    elif claim.score == "steps_to_threshold" and math.isinf(row["diff"]):
        diff = "difference in median: one median is censored (not reached)"
    elif claim.score == "steps_to_threshold":
        diff = f"difference in median {_steps_diff(row['diff'])} steps"
    else:
        digits = 2 if claim.score == "frac_above_after" else 0
        diff = f"difference in median {md.num(row['diff'], digits, sign=True)}"
    numbers = (f"{claim.variant}: {row['values']}; baseline: {row['baseline_values']}; {diff}; "
               f"{row['test']} p={md.p_value(row['p'])}, Holm-corrected p={md.p_value(row['p_holm'])}")
    seeds = f"{row['n']} vs {row['n_baseline']} runs"
    verdict = row["verdict"]
    if verdict == family.NOT_DECIDABLE:
        why = f"not significant at {alpha:g}"
        if row["min_attainable_p"] >= alpha:
            why = (f"with {seeds} a rank test cannot reach p < {alpha:g} (its smallest "
                   f"two-sided p is {md.num(row['min_attainable_p'], 3)})")
        lean = ""
        if not math.isnan(row["diff"]) and row["diff"] != 0:
            lean = (" The numbers point the claimed way." if math.copysign(1, row["diff"])
                    == claim.direction else " The numbers point the other way.")
        return (f"**Not decidable at {budget}** ({why}). Tested on the {label}; the claim "
                f"holds if {claim.reading}. {numbers}.{lean}" + (f" {note}" if note else ""))
    return (f"**{verdict.capitalize()}** at {budget}. Tested on the {label}; the claim holds "
            f"if {claim.reading}. {numbers}." + (f" {note}" if note else ""))


# ---- the report's sections ----------------------------------------------------------------

def budget_words(scores: pd.DataFrame, arms: tuple[str, str], env: str) -> str:
    """``10 seeds and 150,000 steps``: the seeds of ``arms`` (a claim's arm and its
    baseline; ``9 vs 10 seeds`` when they differ) on ``env``, and the longest run. A
    study's other arms (one left at 3 seeds while the claim's arms went on to 10) do not
    change the budget of a claim."""
    counts = scores[scores["env"] == env].groupby("variant")["seed"].nunique()
    n = [int(counts.get(arm, 0)) for arm in arms]
    seeds = f"{n[0]}" if n[0] == n[1] else f"{n[0]} vs {n[1]}"
    return (f"{seeds} seed{'s' if seeds != '1' else ''} and "
            f"{int(scores['last_step'].max()):,} steps")


def claims_section(study: str, scores: pd.DataFrame, table: pd.DataFrame, arms: pd.DataFrame,
                   baseline: str, threshold: float, notes: dict | None = None,
                   definition: dict | None = None) -> str:
    """The report's "The study's claim" and "Each arm against the baseline" sections from
    the tables behind them (``claims.csv`` with the family's verdicts, ``arms.csv``); empty
    for a study without claims. ``notes``: a sentence per (env, variant) to end its
    verdicts with (the arms ran on different CPU models); ``definition``: a user's study's,
    with claims of its own."""
    claims = claims_for(study, definition)
    if not claims or table.empty:
        return ""
    notes = notes or {}
    lines = ["## The study's claim" + ("s" if len(claims) > 1 else ""), "",
             f"Each claim quoted, then tested against the baseline `{baseline}` on the score "
             f"that measures it (threshold {threshold:g}). Supported or contradicted only when "
             "the test is significant at 0.05 after Holm's correction over this report's "
             "family of tests (see How the runs are scored and compared); otherwise not "
             "decidable with these runs.", ""]
    for claim in claims:
        rows = table[(table["variant"] == claim.variant) & (table["score"] == claim.score)]
        for row in rows.to_dict("records"):
            where = f" on {row['env']}" if scores["env"].nunique() > 1 else ""
            note = notes.get((row["env"], claim.variant), "")
            budget = budget_words(scores, (claim.variant, baseline), row["env"])
            lines.append(f"- **{claim.variant} vs {baseline}{where}**, {claim.source}: "
                         f"{claim.quote}. {verdict_text(claim, row, budget, note=note)}")
    lines += ["", "## Each arm against the baseline", "",
              "Median over runs (per run in seed order); Mann-Whitney U two-sided (exact), with "
              "the smallest p these runs allow. These p-values describe; they are not "
              "corrected and carry no verdict (a claim's own test has its verdict above). "
              "Steps to the threshold: a run that never reached it ranks last (censored); the "
              "fraction after is undefined (n/a) for it.", ""]
    rows = [[r["env"], r["variant"], md.score_label(r["score"]), r["baseline_values"],
             r["values"], md.num(r["median_diff"], 2 if r["score"] == "frac_above_after" else 1,
                                 sign=True) if r["score"] != "steps_to_threshold" else
             _steps_diff(r["median_diff"]), md.p_value(r["p_mwu"]),
             md.p_value(r["min_attainable_p"])] for r in arms.to_dict("records")]
    lines.append(md.table(["env", "variant", "score", f"{baseline}", "arm",
                           "median difference", "Mann-Whitney p (uncorrected)",
                           "smallest attainable p"], rows))
    return "\n".join(lines)


def _steps_diff(x: float) -> str:
    if md.missing(x):
        return "n/a"
    if math.isinf(x):
        return "censored"
    return f"{int(x):+,}"
