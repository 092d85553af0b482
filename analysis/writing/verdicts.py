"""The comparisons in words: each variant against the baseline, saying when the evidence
is insufficient and how many seeds would settle it."""

from __future__ import annotations

import math

import pandas as pd

from ..numbers import family, intervals, stats
from . import markdown as md


def short_label(metric: str, scores: pd.DataFrame) -> str:
    """The score's name in a study report (:func:`analysis.writing.markdown.score_label`)."""
    return md.score_label(metric, scores.attrs.get("threshold"),
                          scores.attrs.get("final_definition", ""))


def center_name(*ns: int) -> str:
    """"mean" when every group has fewer than 4 runs (the IQM then trims nothing and is the
    mean), else "IQM"."""
    return "mean" if all(intervals.iqm_is_mean(n) for n in ns) else "IQM"


def mann_whitney_text(row: pd.Series, alpha: float = stats.ALPHA) -> str:
    """Mann-Whitney's p, or why it cannot reach ``alpha`` with these group sizes."""
    n, nb = int(row["n"]), int(row["n_baseline"])
    if not md.missing(row["p_mwu_min"]) and row["p_mwu_min"] >= alpha:
        return (
            f"Mann-Whitney cannot reach {alpha:g} with {n} vs {nb} seeds: its smallest "
            f"possible p is {md.p_value(row['p_mwu_min'])}"
        )
    return f"Mann-Whitney p={md.p_value(row['p_mwu'])}"


def verdict(row: pd.Series, n_tests: int, scores: pd.DataFrame, alpha: float = stats.ALPHA,
            *, claim: str = "", note: str = "") -> str:
    """One comparison in plain words, saying when the evidence is insufficient. The verdict
    is the row's (``row["verdict"]``, from the report's one family of ``n_tests`` tests,
    :mod:`analysis.numbers.family`); ``claim`` is the verdict of the study's claim when this is its
    test, ``note`` a sentence to end with (the two sides ran on different CPU models)."""
    label = short_label(row["metric"], scores)
    name = f"**{row['variant']} vs {row['baseline']} on {row['env']}** ({label})"
    n, nb = int(row["n"]), int(row["n_baseline"])
    center = center_name(n, nb)
    effect = f"{center} difference {md.signed_ci(row['diff'], row['diff_ci_low'], row['diff_ci_high'])}"
    seeds = f"{n} seeds per group" if n == nb else f"{n} vs {nb} seeds"
    ending = "".join(f" {t}" for t in (_claim_words(claim), note) if t)
    if min(n, nb) < 2:
        return (
            f"{name}: {effect}; cannot be tested with {min(n, nb)} seed in a group "
            f"({n} vs {nb}): insufficient evidence either way; run more seeds.{ending}"
        )
    tests = (
        f"Welch p={md.p_value(row['p_welch'])}, Holm-corrected p={md.p_value(row['p_holm'])} "
        f"({mann_whitney_text(row, alpha)})"
    )
    g, needed = row["hedges_g"], row["seeds_needed"]
    if row["verdict"] == family.SIGNIFICANT:
        direction = "higher" if row["mean_diff"] > 0 else "lower"
        text = (
            f"{name}: {effect}; {tests}: significant at {alpha:g} with {seeds}; "
            f"{row['variant']} scores {direction} than {row['baseline']} "
            f"(Hedges' g = {md.num(g, 2)})."
        )
        if row["diff_ci_low"] <= 0 <= row["diff_ci_high"]:
            text += f" The {center} CI still includes 0, so the size of the gap is uncertain."
        return text + ending
    level = _corrected_level(row, n_tests)
    if md.missing(g):
        need = "the effect size is undefined (no spread between seeds)"
    elif math.isinf(needed):
        need = (
            f"the observed effect is about zero (Hedges' g = {md.num(g, 2)}): more than "
            f"{stats.MAX_SEEDS} seeds per group would be needed to detect it at {level}"
        )
    else:
        need = (
            f"planning from the observed effect (Hedges' g = {md.num(g, 2)}, itself uncertain "
            f"with {seeds}), about {int(needed)} seeds per group would give 80% power at {level}"
        )
    text = f"{name}: {effect}; {tests}: not significant at {alpha:g} with {seeds}; {need}."
    return text + _uncorrected(row, center, n_tests, alpha) + ending


def _claim_words(claim: str) -> str:
    return (f"It is the test of the study's claim on this arm, which is therefore {claim} "
            "(see the claim above)." if claim else "")


def _uncorrected(row: pd.Series, center: str, n_tests: int, alpha: float) -> str:
    """What the numbers say before the correction, without a verdict of their own."""
    below = not md.missing(row["p_welch"]) and row["p_welch"] < alpha
    excludes = not md.missing(row["diff_ci_low"]) and (row["diff_ci_low"] > 0 or row["diff_ci_high"] < 0)
    if not (below or excludes):
        return ""
    said = " and ".join(
        s for s, on in ((f"Welch's p is under {alpha:g}", below),
                        (f"the 95% CI of the {center} difference excludes 0", excludes)) if on)
    tests = f"the {n_tests} tests" if n_tests > 1 else "the one test"
    return f" Before the correction over {tests} of this report's family, {said}."


def _corrected_level(row: pd.Series, n_tests: int) -> str:
    """The level seeds are planned at, in words: alpha / m, Holm's first step."""
    level = float(row["seeds_needed_alpha"])
    if n_tests <= 1:
        return f"the {level:g} level"
    return f"the corrected level {level:.3g} ({stats.ALPHA:g} / {n_tests}, as Holm asks of the smallest p)"


def comparability_lines(meta: dict | None) -> list[str]:
    """The verdicts' first lines where the study joins runs measured differently (allowed
    with ``--allow-mismatch``) or runs whose protocol is partly not recorded: meta.json's
    ``comparability`` (``algos.protocol``)."""
    entry = (meta or {}).get("comparability") or {}
    lines = []
    if entry.get("mismatches"):
        who = ", ".join(entry.get("variants") or []) or "some runs"
        lines.append(
            f"**Measured differently** (joined with --allow-mismatch): "
            f"{'; '.join(entry['mismatches'])}. Every verdict that involves {who} compares "
            "returns that are not on the same scale: read it as a pipeline check, not a result."
        )
    if entry.get("unknown"):
        lines.append(f"Not checked, as not recorded: {'; '.join(entry['unknown'])}.")
    return lines
