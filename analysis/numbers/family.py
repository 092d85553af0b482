"""One family of tests per report, and the verdict words, decided in one place.

A report gives a verdict on each comparison of a variant with the baseline (Welch's t-test on
the final return and the AUC), on each 2x2 effect (a t test of the contrast) and on each of
the study's claims (the comparison's own Welch test when the claim is on the final return or
the AUC, else a Mann-Whitney test on the claim's score). Together they are the report's one
family: Holm-Bonferroni over all of them, each distinct test counted once, so that a claim
tested on the AUC and the AUC comparison are one test, with one corrected p and one verdict.
Every other p a report prints (the Mann-Whitney columns of the comparisons and of the
arms table) is descriptive: uncorrected, and no verdict is drawn from it.

Why one family over every verdict rather than the claims alone: a reader reads every
verdict the report gives, so the chance that any of them is a false positive is what the
correction has to hold at ``alpha``; two families (claims, comparisons) give one test two
corrected p-values and, near ``alpha``, two verdicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import stats

WELCH = "Welch's t-test"
RANK = "Mann-Whitney U"
CONTRAST = "t test of the contrast"

# The verdict words: a comparison or 2x2 effect, and a claim (which also has a direction).
SIGNIFICANT, NOT_SIGNIFICANT, UNTESTABLE = "significant", "not significant", "untestable"
SUPPORTED, CONTRADICTED, NOT_DECIDABLE = "supported", "contradicted", "not decidable"

KIND_NAMES = {"comparison": "comparisons with the baseline", "effect": "2x2 effects",
              "claim": "claims' own tests"}
KEY = ["test", "score", "env", "subject", "baseline"]


def is_significant(p_holm: float, alpha: float = stats.ALPHA) -> bool:
    """The one decision every verdict word comes from: the corrected p under ``alpha``."""
    return p_holm is not None and not math.isnan(p_holm) and p_holm < alpha


def comparison_verdict(p_holm: float, alpha: float = stats.ALPHA) -> str:
    """A comparison's or a 2x2 effect's verdict: significant, not significant, or untestable
    (no p: a group with fewer than two runs)."""
    if p_holm is None or math.isnan(p_holm):
        return UNTESTABLE
    return SIGNIFICANT if is_significant(p_holm, alpha) else NOT_SIGNIFICANT


def claim_verdict(diff: float, direction: int, p_holm: float, alpha: float = stats.ALPHA) -> str:
    """A claim's verdict: supported or contradicted when its test is significant (in the
    claimed ``direction``, +1 or -1, or the other), else not decidable."""
    if not is_significant(p_holm, alpha) or math.isnan(diff) or diff == 0:
        return NOT_DECIDABLE
    return SUPPORTED if math.copysign(1, diff) == direction else CONTRADICTED


@dataclass(frozen=True)
class Family:
    """The report's tests, one row each (``test, score, env, subject, baseline, kind, p,
    p_holm``; subject: the variant, or the 2x2 effect's name), and the level."""

    tests: pd.DataFrame
    alpha: float = stats.ALPHA
    shared: int = 0  # claims whose test is one of the comparisons (counted once)

    @property
    def size(self) -> int:
        """The number of tests Holm's correction counts (those with a p)."""
        return int(self.tests["p"].notna().sum()) if len(self.tests) else 0

    def describe(self) -> str:
        """The family in words, e.g. ``6 tests: the comparisons with the baseline (4) and
        the claims' own tests (2)``, and how many comparisons are also a claim's test."""
        counts = (self.tests[self.tests["p"].notna()].groupby("kind", sort=False).size()
                  if len(self.tests) else {})
        parts = [f"the {KIND_NAMES[k]} ({n})" for k, n in dict(counts).items()]
        size = self.size
        if not parts:
            return "no test"
        listed = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
        text = f"{size} test{'s' if size != 1 else ''}: {listed}"
        if self.shared:
            text += (f"; {self.shared} of the comparisons {'is' if self.shared == 1 else 'are'} "
                     f"also the test of a claim")
        return text


def _rows(table: pd.DataFrame | None, kind: str) -> pd.DataFrame:
    """A table's tests under the family's key."""
    if table is None or table.empty:
        return pd.DataFrame(columns=[*KEY, "kind", "p"])
    if kind == "comparison":
        keys = {"test": WELCH, "score": table["metric"], "env": table["env"],
                "subject": table["variant"], "baseline": table["baseline"],
                "p": table["p_welch"]}
    elif kind == "effect":
        keys = {"test": CONTRAST, "score": table["metric"], "env": table["env"],
                "subject": table["effect"], "baseline": "", "p": table["p"]}
    else:
        keys = {"test": table["test"], "score": table["score"], "env": table["env"],
                "subject": table["variant"], "baseline": table["baseline"], "p": table["p"]}
    return pd.DataFrame(keys, index=table.index).assign(kind=kind)[[*KEY, "kind", "p"]]


def correct(
    comparisons: pd.DataFrame | None,
    effects: pd.DataFrame | None = None,
    claims: pd.DataFrame | None = None,
    *,
    alpha: float = stats.ALPHA,
    power: float = stats.POWER,
) -> tuple[pd.DataFrame | None, pd.DataFrame | None, pd.DataFrame | None, Family]:
    """Holm-Bonferroni over the report's one family and each table's verdicts from it.

    Returns copies of the tables with ``p_holm`` from the family (``comparisons`` and
    ``effects`` also get ``verdict``; ``claims`` its claim verdict from ``direction`` and
    ``diff``); the comparisons' seeds are planned at ``alpha`` / (family size), the level
    Holm asks of the smallest p. A test in several tables (a claim on the AUC is the AUC
    comparison) is counted once."""
    parts = [_rows(comparisons, "comparison"), _rows(effects, "effect"), _rows(claims, "claim")]
    every = pd.concat([p for p in parts if len(p)], ignore_index=True) if any(
        len(p) for p in parts) else parts[0]
    tests = every.drop_duplicates(KEY, keep="first").reset_index(drop=True)
    tests["p_holm"] = stats.holm_bonferroni(tests["p"].to_numpy(float))
    claimed = every[every["kind"] == "claim"].drop_duplicates(KEY)
    family = Family(tests, alpha, shared=len(claimed) - int((tests["kind"] == "claim").sum()))
    holm = {tuple(r[k] for k in KEY): r["p_holm"] for r in tests.to_dict("records")}

    def corrected(table: pd.DataFrame | None, kind: str) -> pd.DataFrame | None:
        if table is None:
            return None
        out = table.copy()
        rows = _rows(table, kind)
        out["p_holm"] = [holm[tuple(r[k] for k in KEY)] for r in rows.to_dict("records")]
        return out

    comparisons, effects, claims = (corrected(comparisons, "comparison"),
                                    corrected(effects, "effect"), corrected(claims, "claim"))
    if comparisons is not None:
        comparisons["verdict"] = [comparison_verdict(p, alpha) for p in comparisons["p_holm"]]
        level = alpha / max(family.size, 1)
        planned = comparisons.get("seeds_needed_alpha")
        if planned is None or not np.allclose(planned, level):  # else already planned there
            comparisons["seeds_needed_alpha"] = level
            comparisons["seeds_needed"] = [stats.seeds_needed(g, alpha=level, power=power)
                                           for g in comparisons["hedges_g"]]
    if effects is not None:
        effects["verdict"] = [comparison_verdict(p, alpha) for p in effects["p_holm"]]
    if claims is not None and len(claims):
        claims["verdict"] = [claim_verdict(r["diff"], r["direction"], r["p_holm"], alpha)
                             for r in claims.to_dict("records")]
    return comparisons, effects, claims, family

