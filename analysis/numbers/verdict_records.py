"""Each test's verdict as a record: a comparison against the baseline, a 2x2 effect, a
study's claim, a group-sequential comparison at the look that closed it, a long run's
milestone against a published one, and what a test of two arms would need. One row per
verdict, with the same columns whatever made it, so that the writing renders every one
with one function for a table cell and one for a sentence (``verdicts.csv``, and the
headline's rows in ``headline.csv``).

The columns: ``kind``; ``question`` (the claim, quoted, or what is compared) and ``whose``
(the study's claim, this harness's hypothesis, a comparison or a question); ``arm``,
``baseline``, ``env``, ``score`` and its ``threshold`` (``definition``: the final return's,
where it is taken at a step); the claimed ``direction``; the ``test``, the ``estimate``
(``estimate_name``) with its ``interval`` (``ci_low``, ``ci_high``); the Holm-corrected
``p``, the test's own ``p_test``, the sequential ``boundary`` and ``look``, the smallest p
the runs allow (``p_floor``); the ``design``, ``status`` and ``verdict``; the seeds (and
runs with a score) per side, the values per side, Hedges' ``g`` and the ``seeds_needed``
for 80% power at ``level``; the CPU models of each side; ``text``: what was measured, for a
verdict without an estimate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import pandas as pd

from . import family, machines, stats
from .claims import HEADLINE_COMPARISONS, claims_for
from .intervals import IQM_MIN_RUNS
from .scores import score_runs
from .sequential_study import smallest_p, state_from_record, verdict

COLUMNS = ["kind", "question", "text", "whose", "arm", "baseline", "env", "score", "threshold",
           "direction", "test", "estimate_name", "estimate", "ci_low", "ci_high", "interval",
           "p", "p_test", "boundary", "p_floor", "design", "look", "status", "verdict",
           "seeds_arm", "seeds_baseline", "scored_arm", "scored_baseline", "values_arm",
           "values_baseline", "g", "seeds_needed", "level", "cpu_arm", "cpu_baseline", "definition"]
TESTS = {"welch": "Welch's t-test", "rank": "Mann-Whitney U"}
ESTIMATES = {"welch": "mean difference", "rank": "Hodges-Lehmann shift"}


def table(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=COLUMNS)


def center(*ns) -> str:
    """"mean" when every group has fewer than 4 runs (the IQM then trims nothing), else
    "IQM"."""
    return "mean" if max(int(n) for n in ns) < IQM_MIN_RUNS else "IQM"


def sides(scores: pd.DataFrame, env: str, arm: str, baseline: str) -> dict:
    def count(v):
        return int(scores[(scores["env"] == env) & (scores["variant"] == v)]["seed"].nunique())

    cpus = [", ".join(machines.cpu_models(scores, v, env)) for v in (arm, baseline)]
    return {"arm": arm, "baseline": baseline, "env": env, "seeds_arm": count(arm),
            "seeds_baseline": count(baseline), "cpu_arm": cpus[0], "cpu_baseline": cpus[1]}


def comparisons(scores: pd.DataFrame, table_: pd.DataFrame, threshold: float) -> list[dict]:
    """Each variant against the baseline (``comparisons.csv``): Welch's t-test, in the
    report's family."""
    return [{"kind": "comparison", "whose": "comparison", **sides(scores, c["env"], c["variant"],
                                                                  c["baseline"]),
             "score": c["metric"], "threshold": threshold, "test": TESTS["welch"],
             "estimate_name": f"{center(c['n'], c['n_baseline'])} difference",
             "estimate": c["diff"], "ci_low": c["diff_ci_low"], "ci_high": c["diff_ci_high"],
             "interval": "95% CI", "p": c["p_holm"], "p_test": c["p_welch"], "design": "fixed",
             "status": c["verdict"], "verdict": c["verdict"], "scored_arm": c["n"],
             "scored_baseline": c["n_baseline"], "g": c["hedges_g"],
             "seeds_needed": c["seeds_needed"], "level": c["seeds_needed_alpha"]}
            for c in table_.to_dict("records")]


def effects(table_: pd.DataFrame, threshold: float) -> list[dict]:
    """The FORK x BC effects (``effects.csv``), in the report's family."""
    return [{"kind": "effect", "whose": "comparison", "arm": e["effect"], "baseline": "",
             "env": e["env"], "score": e["metric"], "threshold": threshold,
             "test": "t test", "estimate_name": "estimate", "estimate": e["estimate"],
             "ci_low": e["ci_low"], "ci_high": e["ci_high"], "interval": "95% CI",
             "p": e["p_holm"], "p_test": e["p"], "design": "fixed", "status": e["verdict"],
             "verdict": e["verdict"], "text": e["cells"]} for e in table_.to_dict("records")]


def whose(claim) -> str:
    """Whose claim a verdict tests: the study's, or a hypothesis of this harness's."""
    return ("the study's claim" if claim is None or claim.source == "the study"
            else "this harness's hypothesis")


def claims(name: str, scores: pd.DataFrame, table_: pd.DataFrame, threshold: float,
           definition: Mapping | None = None) -> list[dict]:
    """The study's claims (``claims.csv``), each with its quote, in the report's family;
    ``definition``: a user's study's, with claims of its own."""
    known = {(c.variant, c.score): c for c in claims_for(name, definition)}
    rows = []
    for r in table_.to_dict("records") if not table_.empty else []:
        claim = known.get((r["variant"], r["score"]))
        welch = r["test"] == family.WELCH
        floor = r["min_attainable_p"]
        rows.append({
            "kind": "claim", "question": f'{claim.source}: {claim.quote}; the claim holds if '
            f"{claim.reading}" if claim else "", "whose": whose(claim),
            **sides(scores, r["env"], r["variant"], r["baseline"]), "score": r["score"],
            "threshold": threshold, "direction": r["direction"], "test": r["test"],
            "estimate_name": f"{center(r['n'], r['n_baseline'])} difference" if welch
            else "median difference", "estimate": r["diff"],
            "ci_low": r["diff_ci_low"] if welch else None,
            "ci_high": r["diff_ci_high"] if welch else None,
            "interval": "95% CI" if welch else "", "p": r["p_holm"], "p_test": r["p"],
            "p_floor": floor if floor and floor >= stats.ALPHA else None,
            "design": "fixed", "status": r["verdict"], "verdict": r["verdict"],
            "scored_arm": r["n"], "scored_baseline": r["n_baseline"],
            "values_arm": r["values"], "values_baseline": r["baseline_values"]})
    return rows


def sequential(name: str, meta: Mapping | None, tidy: pd.DataFrame) -> list[dict]:
    """A group-sequential study's comparisons, each at the look that closed it (or its
    last), recomputed from the runs as the design scored them."""
    seq = (meta or {}).get("sequential")
    if not seq:
        return []
    threshold = float(seq["design"]["threshold"])
    scores = score_runs(tidy, k_final=int(seq["design"]["k_final"]), threshold=threshold)
    state, comps = state_from_record(seq, scores)
    looks, baseline = [x["seeds"] for x in seq["looks"]], seq["baseline"]
    known = {(c.variant, c.score): c for c in claims_for(name, (meta or {}).get("definition"))}
    rows = []
    for c in comps:
        if not state.history[c.name]:
            continue
        last, claim = state.history[c.name][-1], known.get((c.arm, c.score))
        seeds = looks[last.look - 1]
        rows.append({
            "kind": "sequential", "whose": whose(claim) if claim else "comparison",
            "question": f"{claim.source}: {claim.quote}; the claim holds if {claim.reading}"
            if claim else "", "arm": c.arm, "baseline": baseline, "env": c.env,
            "score": c.score, "threshold": threshold, "direction": c.direction,
            "test": TESTS[c.test], "estimate_name": ESTIMATES[c.test], "estimate": last.estimate,
            "ci_low": last.interval[0], "ci_high": last.interval[1],
            "interval": f"repeated {100 * (1 - state.design.alpha / len(comps)):.4g}% CI",
            "p_test": last.p, "boundary": last.level, "p_floor": smallest_p(last, c.test),
            "design": "group-sequential", "look": last.look, "status": state.status[c.name],
            "verdict": verdict(state, c), "seeds_arm": len(seeds.get(c.arm, [])),
            "seeds_baseline": len(seeds[baseline]), "scored_arm": last.n,
            "scored_baseline": last.n_baseline})
    return rows


def recorded_sequential(meta: Mapping, arm: str, score: str, env: str) -> dict | None:
    """A group-sequential study's verdict on a comparison as meta.json records it when the
    study ran, at the look that closed it (or its last); None for a fixed-sample study."""
    seq = meta.get("sequential") or {}
    rec = next((c for c in seq.get("comparisons", [])
                if (c["arm"], c["score"], c["env"]) == (arm, score, env)), None)
    if rec is None:
        return None
    last = rec["looks"][-1] if rec["looks"] else {}
    look = last.get("look", len(seq["looks"]))
    low, high = last.get("interval") or (None, None)
    return {"kind": "sequential", "design": "group-sequential", "look": look,
            "status": rec.get("status"), "verdict": rec["verdict"], "test": TESTS[rec["test"]],
            "direction": rec.get("direction"), "estimate_name": ESTIMATES[rec["test"]],
            "estimate": last.get("estimate"), "ci_low": -math.inf if low is None else low,
            "ci_high": math.inf if high is None else high, "interval": "repeated CI",
            "boundary": last.get("level"), "p": None, "seeds_arm": rec["seeds"],
            "seeds_baseline": len(seq["looks"][look - 1]["seeds"][seq["baseline"]]),
            "scored_arm": last.get("n"), "scored_baseline": last.get("n_baseline")}


def study(study_, scores: pd.DataFrame, own: pd.DataFrame, comparisons_: pd.DataFrame,
          effects_: pd.DataFrame, claims_: pd.DataFrame, threshold: float) -> pd.DataFrame:
    """Every verdict of a study report: its comparisons, 2x2 effects, claims (on the
    study's ``own`` runs) and sequential comparisons (``verdicts.csv``)."""
    name = str(study_.tidy["study"].iloc[0])
    fixed = table([*comparisons(scores, comparisons_, threshold), *effects(effects_, threshold),
                   *claims(name, own, claims_, threshold, (study_.meta or {}).get("definition"))])
    at_step = scores.attrs.get("final_definition", "")  # a final return taken at a step
    fixed["definition"] = at_step if at_step.startswith("evaluation at step") else None
    return table([*fixed.to_dict("records"), *sequential(name, study_.meta, study_.tidy)])


def headline(a, folder: str) -> list[dict]:
    """The verdicts README.md's headline quotes: the study's claims (a group-sequential
    study's at the look that closed them, as it recorded them), or else the one comparison
    a study without claims exists for (:data:`HEADLINE_COMPARISONS`)."""
    name, meta, records = str(a.study.tidy["study"].iloc[0]), a.study.meta or {}, a.verdicts
    known = {(c.variant, c.score): c for c in claims_for(name, meta.get("definition"))}
    rows = []
    for r in records[records["kind"] == "claim"].to_dict("records"):
        claim = known.get((r["arm"], r["score"]))
        rows.append({**r, "question": claim.headline if claim else f"{r['arm']} vs "
                     f"{r['baseline']}", **(recorded_sequential(meta, r["arm"], r["score"],
                                                                 r["env"]) or {})})
    if not rows and folder in HEADLINE_COMPARISONS:
        arm, score, question = HEADLINE_COMPARISONS[folder]
        found = records[(records["kind"] == "comparison") & (records["arm"] == arm)
                        & (records["score"] == score)]
        rows = [{**r, "question": question + (
            f" on {r['env']}" if len(found) > 1 else "")} for r in found.to_dict("records")]
    return [{**{k: v for k, v in r.items() if k in COLUMNS}, "kind": "verdict"} for r in rows]


def _relation(value: float, low: float, high: float, unit: str) -> str:
    return (f"earlier than {unit}" if value < low else f"later than {unit}" if value > high
            else f"within {unit}" if low != high else f"as in {unit}")


def walker(w) -> pd.DataFrame:
    """Each seed of the walker report against the study's milestones (its first 300+
    episode, its streak of 100) and the FORK authors' TD3-FORK median first evaluation at
    the threshold; no test, a comparison with one published run."""
    from .scores import censored_median
    from .walker_claims import STUDY_FIRST_EPISODES, STUDY_STREAK, STUDY_STREAK_FROM

    low, high = STUDY_FIRST_EPISODES
    median = None if w.fork_scores is None else censored_median(w.fork_scores["steps_to_threshold"])
    rows = []
    for r in w.milestones.to_dict("records"):
        base = {"kind": "milestone", "whose": "question", "arm": f"seed {r['seed']}",
                "env": w.env, "threshold": w.threshold, "design": "no test"}
        first = r["first_episode_at_threshold"]
        status = ("never reached" if pd.isna(first) else
                  _relation(first, low, high, f"the study's episodes {low}-{high}"))
        rows.append({**base, "baseline": "the study", "score": "first_episode",
                     "status": status, "verdict": status, "text": (
                         f"never in {r['episodes']:,} episodes ({r['steps']:,} steps)"
                         if pd.isna(first) else f"episode {int(first):,}")})
        streak = r[f"streak_{STUDY_STREAK}_from"]
        status = (("censored: the target rule stopped it" if r["stop_reason"] == "target"
                   else "never") if pd.isna(streak) else
                  _relation(streak, STUDY_STREAK_FROM, STUDY_STREAK_FROM,
                            f"the study (from episode {STUDY_STREAK_FROM})"))
        rows.append({**base, "baseline": "the study", "score": "streak", "status": status,
                     "verdict": status, "text": f"longest streak {r['longest_streak']} by "
                     f"episode {r['episodes']:,}" if pd.isna(streak)
                     else f"from episode {int(streak):,}"})
        if median is not None:
            rows.append({**base, **_fork(r, median), "score": "steps_to_threshold",
                         "baseline": "the FORK authors' TD3-FORK median" + (
                             "" if math.isinf(median) else f" ({median:,.0f} steps)")})
    return table(rows)


def _fork(r: Mapping, median: float) -> dict:
    first, last = r["first_eval_at_threshold_step"], int(r["last_eval_step"])
    if math.isinf(median):
        status = "their median seed never reached it"
    elif not pd.isna(first):
        status = ("fewer steps" if first < median else "more steps" if first > median
                  else "as many steps")
    else:
        status = ("slower than their median seed" if last >= median
                  else "stopped too early to tell")
    return {"status": status, "verdict": status,
            "text": f"not reached within {last:,} steps" if pd.isna(first)
            else f"step {int(first):,}"}


def hardcore(h) -> pd.DataFrame:
    """What a test of the two Hardcore arms would need (``evidence.csv``): no test with two
    runs per arm, the difference of means and the seeds a t-test would need."""
    rows = []
    for r in h.evidence.to_dict("records"):
        digits = 2 if str(r["metric"]).startswith("finish_rate") else 1
        spread = r["n_variant"] >= 2 and r["n_baseline"] >= 2 and not (
            pd.isna(r["hedges_g"]) or math.isinf(r["hedges_g"]))
        rows.append({"kind": "evidence", "whose": "question", "arm": r["variant"],
                     "baseline": r["baseline"], "env": h.study.tidy["env"].iloc[0],
                     "score": r["label"], "threshold": h.threshold, "design": "no test",
                     "status": "no test", "verdict": "no test" + (
                         "" if spread else ": no spread to plan from"),
                     "estimate_name": "difference of means", "estimate": r["mean_diff"],
                     "seeds_arm": r["n_variant"], "seeds_baseline": r["n_baseline"],
                     "values_arm": _values(r["values_variant"], digits),
                     "values_baseline": _values(r["values_baseline"], digits),
                     "g": r["hedges_g"] if spread else None,
                     "seeds_needed": r["seeds_needed"] if spread else None, "level": r["alpha"]})
    return table(rows)


def _values(text, digits: int) -> str:
    """The runs' values of evidence.csv (space-separated), as a sentence prints them."""
    if pd.isna(text) or not str(text).strip():
        return "no run yet"
    return ", ".join(f"{float(v):.{digits}f}" for v in str(text).split())
