"""The study report's sections of results: how the runs are scored, the claims, the verdicts
and comparisons against the baseline, the scores per variant, the 2x2 effects, sample
efficiency and the per-run scores."""

from __future__ import annotations

import re

from ..numbers import intervals, machines, stats, storage, tables
from ..numbers.load import Study
from ..numbers.study_analysis import Analysis
from ..numbers.verdict_records import center
from . import markdown as md
from .verdicts import cells, comparability_lines, records, sentence, short_label


def scoring_section(a: Analysis) -> str:
    """How the runs are scored and compared: the report's own settings, with the methods in
    brief (``analysis/README.md`` gives them in full)."""
    o, thr, n_tests = a.options, f"{a.options.threshold:g}", a.family.size
    where = ", ".join(part for part, shown in (
        ("the claims", not a.claims.empty),
        ("the verdicts and the Holm p of the comparisons", not a.comparisons.empty),
        ("the 2x2 effects' flags", not a.effects.empty)) if shown)
    all_means = not a.aggregates.empty and int(a.aggregates["n"].min()) and intervals.iqm_is_mean(
        int(a.aggregates["n"].max()))
    auc = ("the mean evaluation return up to step "
           f"{o.at_step:,} (`--at-step`), the same stretch; the other scores use the whole run"
           if o.at_step is not None else "the mean evaluation return over all its evaluations")
    lines = [
        "## How the runs are scored and compared", "",
        f"- **final return**: {a.scores.attrs['final_definition']} of each run. **AUC**: {auc}.",
        f"- **Threshold {thr}**: the first evaluation at or above it (steps and episodes); a run "
        "that never gets there is censored at its last step (not reached). After it: the "
        f"fraction of later evaluations still >= {thr}, and the largest drop below the running "
        f"best. **Episodes to a 100-episode training mean of {thr}**: likewise, from the "
        "training episodes.",
        "- **IQM**: the interquartile mean, robust to an outlier seed from 4 runs on. **Below 4 "
        "runs it cuts nothing and is the plain mean**; this report then calls it the mean"
        + (" (every group here has fewer than 4 seeds)." if all_means else "."),
        "- **95% CIs**: Student's t for a mean, Tukey-McLaughlin's for an IQM of 4 or more runs, "
        "for a median the distribution-free interval between two order statistics (from 6 "
        "runs; n/a below); for differences from the baseline Welch's (means) and Yuen's "
        "(IQMs). They keep their coverage at 3 to 10 seeds (`analysis/README.md`). All-envs "
        "rows pool the runs (the mean's CI stratified over envs)."]
    if n_tests:  # with no test (report.no_test_reason) there is nothing to compare
        lines += [
            f"- **Comparisons** against the baseline `{a.baseline}`: two-sided Welch's t-test; "
            "exact Mann-Whitney U where its group sizes let it reach 0.05 (else its smallest "
            "possible p); Hedges' g; P(variant run > baseline run), ties 1/2, with a percentile "
            f"bootstrap CI from {tables.POI_MIN_RUNS} seeds per group (n/a below); seeds needed: "
            "the fewest per group for a t-test to have 80% power against |g| at "
            f"{stats.ALPHA:g} / {n_tests}, Holm's level for the smallest p.",
            f"- **One family of tests**: every verdict in this report ({where}) comes from one "
            f"Holm-Bonferroni correction over {a.family.describe()}; a test in two places is "
            "one test, with one corrected p and one verdict. The Mann-Whitney p-values "
            "describe: they are not corrected and carry no verdict."]
    return "\n".join(lines)


def aggregates_section(a: Analysis) -> str:
    def median(r) -> str:
        if md.missing(r["median_ci_low"]):
            return f"{md.num(r['median'])} [n/a: < 6 runs]"
        return md.with_ci(r, "median")

    def iqm(r) -> str:
        return "= mean" if intervals.iqm_is_mean(int(r["n"])) else (
            f"**{md.num(r['iqm'])}** {md.ci(r['iqm_ci_low'], r['iqm_ci_high'])}")

    pooled = "" if not (a.aggregates["env"] == tables.ALL_ENVS).any() else (
        f" `{tables.ALL_ENVS}`: every env's runs pooled, the mean's CI stratified over envs; "
        "these are raw returns, so read that row only when the envs' returns share a scale.")
    return ("## Scores per variant\n\nPoint estimate [95% CI] over seeds; \"= mean\": with "
            "fewer than 4 runs the IQM trims nothing and equals the mean." + pooled + "\n\n"
            + md.table_of([("env", "env"), ("variant", "variant"),
                           ("score", lambda r: short_label(r["metric"], a.scores)), ("n", "n"),
                           ("mean", lambda r: md.with_ci(r, "mean")), ("median", median),
                           ("IQM", iqm)], a.aggregates))


def comparisons_section(a: Analysis) -> str:
    c = a.comparisons
    if c.empty:
        return (f"## Comparisons against `{a.baseline}`\n\n"
                "No other variant shares an env with the baseline.")

    def mwu(r) -> str:
        if md.missing(r["p_mwu_min"]) or r["p_mwu_min"] < stats.ALPHA:
            return md.p_value(r["p_mwu"])
        return f"n/a (min {md.p_value(r['p_mwu_min'])})"

    def poi(r) -> str:
        if md.missing(r["poi_ci_low"]):
            return md.num(r["prob_improvement"], 2)
        return f"{md.num(r['prob_improvement'], 2)} {md.ci(r['poi_ci_low'], r['poi_ci_high'], 2)}"

    columns = [
        ("env", "env"), ("score", lambda r: short_label(r["metric"], a.scores)),
        ("variant", "variant"), ("n / n baseline", lambda r: f"{r['n']} / {r['n_baseline']}"),
        ("IQM (or mean) diff [95% CI]",
         lambda r: f"{center(r['n'], r['n_baseline'])} {md.with_ci(r, 'diff', sign=True)}"),
        ("Welch p", lambda r: md.p_value(r["p_welch"])), ("MWU p", mwu),
        ("Holm p (Welch)", lambda r: md.p_value(r["p_holm"])),
        ("Hedges' g", lambda r: md.num(r["hedges_g"], 2)), ("P(improvement) [95% CI]", poi),
        (f"seeds needed (80% power at {c['seeds_needed_alpha'].iloc[0]:.3g})",
         lambda r: md.seeds_needed(r["seeds_needed"]))]
    lines = [*comparability_lines(a.study.meta),
             *(sentence(r) for r in records(a.verdicts, "comparison"))]
    return (f"## Verdicts against `{a.baseline}`\n\n" + "\n".join(f"- {x}" for x in lines)
            + f"\n\n## Comparisons against `{a.baseline}`\n\n" + md.table_of(columns, c))


def effects_section(a: Analysis) -> str:
    if a.effects.empty:
        return ""
    effects = a.effects.assign(verdict=[cells(v)["verdict"]
                                        for v in records(a.verdicts, "effect")])
    centre = center(*(int(x) for cells in a.effects["cells"]
                      for x in re.findall(r"n=(\d+)", cells)))
    factors = a.effects.attrs.get("factors") or ["fork", "bc"]
    if factors == ["fork", "bc"]:
        title, words = "FORK x BC (2x2)", (
            "Main effect: the factor's gain averaged over the other factor off and on. "
            "Interaction, on the same scale: half of (fork-bc - bc) - (fork - td3), so FORK's "
            "gain is the main effect plus the interaction with BC on and minus it with BC off.")
    else:  # any other factorial (analysis.numbers.factorial)
        title, words = f"{' x '.join(factors)} ({a.effects.attrs.get('design', '')})", (
            "Main effect: a level's gain over its factor's first level (a switch's: off), "
            "averaged over the other factors' levels. Interaction, on the same scale: half the "
            "difference between one factor's gain at the other's level and at its first level, "
            "so on a 2x2 the first factor's gain is the main effect plus the interaction at the "
            "other's level and minus it at its first.")
    return (f"## {title} effects\n\nOn the {centre} of each cell"
            + (" (the IQM of fewer than 4 runs is the mean)" if centre == "mean" else "")
            + f". {words} 95% CIs and t tests from each cell's own spread (Welch-Satterthwaite "
            "degrees of freedom); the flag is Holm-Bonferroni corrected over the report's one "
            "family of tests (above).\n\n" + md.table_of([
                ("env", "env"), ("score", lambda r: short_label(r["metric"], a.scores)),
                ("effect", "effect"), ("estimate [95% CI]", lambda r: (
                    f"{md.num(r['estimate'], sign=True)} "
                    f"{md.ci(r['ci_low'], r['ci_high'], sign=True)}")),
                ("p", lambda r: md.p_value(r["p"])), ("Holm p", lambda r: md.p_value(r["p_holm"])),
                (f"verdict at {stats.ALPHA:g} (Holm)", "verdict"), ("cells", "cells")], effects))


def _steps_to(r) -> str:
    """A run's steps to the threshold, or its censoring."""
    if r["reached_threshold"]:
        return md.steps(r["steps_to_threshold"])
    return f"not reached (> {r['last_step']:,})"


def _episodes_to(r) -> str:
    """A run's episodes to a 100-episode training mean at the threshold, or its censoring."""
    if r["train_mean_reached"] is True:
        return md.steps(r["episodes_to_train_mean"])
    return "n/a" if md.missing(r["train_episodes"]) else (
        f"not reached (> {int(r['train_episodes']):,})")


def _arms(runs) -> list[dict]:
    """Each arm (env, variant) with its rows of ``runs``, in the order they appear."""
    return [{"env": env, "variant": variant, "runs": rows}
            for (env, variant), rows in runs.groupby(["env", "variant"], sort=False)]


def efficiency_section(a: Analysis) -> str:
    thr = f"{a.options.threshold:g}"

    def train(runs) -> str:
        if runs["train_mean_reached"].isna().all():
            return "n/a (no training episodes)"
        return ", ".join(_episodes_to(r) for _, r in runs.iterrows())

    columns = [
        ("env", "env"), ("variant", "variant"),
        (f"runs reaching {thr}",
         lambda x: f"{int(x['runs']['reached_threshold'].sum())}/{len(x['runs'])}"),
        (f"steps to {thr} per seed",
         lambda x: ", ".join(_steps_to(r) for _, r in x["runs"].iterrows())),
        (f"median fraction of later evals >= {thr}",
         lambda x: md.num(x["runs"]["frac_above_after"].median(), 2)),
        ("median largest drop after", lambda x: md.num(x["runs"]["max_drop_after"].median())),
        (f"episodes to a 100-episode training mean of {thr}", lambda x: train(x["runs"]))]
    return ('## Sample efficiency and stability\n\nPer seed, in seed order; "not reached '
            "(> N)\" is censored at the run's last evaluation.\n\n"
            + md.table_of(columns, _arms(a.scores)))


def runs_section(a: Analysis) -> str:
    where = machines.recorded(a.scores)
    columns = [
        ("env", "env"), ("variant", "variant"), ("seed", "seed"),
        (short_label("final_return", a.scores), lambda r: md.num(r["final_return"])),
        ("AUC", lambda r: md.num(r["auc"])), ("best", lambda r: md.num(r["best_return"])),
        (f"steps to {a.options.threshold:g}", _steps_to),
        ("later evals above", lambda r: md.num(r["frac_above_after"], 2)),
        ("largest drop after", lambda r: md.num(r["max_drop_after"])),
        *([(f"where it ran ({', '.join(where)})",
            lambda r: ", ".join(str(r[k]) for k in where))] if where else [])]
    return "## Per-run scores\n\nAlso in `scores.csv`.\n\n" + md.table_of(columns, a.scores)


def claims_section(a: Analysis) -> str:
    """The study's claims (:mod:`analysis.numbers.claims`), each quoted with its verdict, and
    each arm against the claims' baseline on four scores (``arms.csv``); empty for a study
    without claims."""
    claims = records(a.verdicts, "claim")
    if not claims:
        return ""
    return "\n".join([
        "## The study's claim" + ("s" if len(claims) > 1 else ""), "",
        f"Each claim quoted, then tested against the baseline `{a.claims_baseline}` on the "
        f"score that measures it (threshold {a.options.threshold:g}). Supported or "
        "contradicted only when the test is significant at 0.05 after Holm's correction "
        "over this report's family of tests (see How the runs are scored and compared); "
        "otherwise not decidable with these runs.", "",
        *(f"- {sentence(r)}" for r in claims), "", "## Each arm against the baseline", "",
        "Median over runs (per run in seed order); Mann-Whitney U two-sided (exact), with "
        "the smallest p these runs allow. These p-values describe; they are not "
        "corrected and carry no verdict (a claim's own test has its verdict above). "
        "Steps to the threshold: a run that never reached it ranks last (censored); the "
        "fraction after is undefined (n/a) for it.", "", md.table_of([
            ("env", "env"), ("variant", "variant"),
            ("score", lambda r: md.score_label(r["score"])),
            (a.claims_baseline, "baseline_values"), ("arm", "values"),
            ("median difference", lambda r: md.diff_value(r["median_diff"], r["score"])),
            ("Mann-Whitney p (uncorrected)", lambda r: md.p_value(r["p_mwu"])),
            ("smallest attainable p", lambda r: md.p_value(r["min_attainable_p"]))], a.arms)])


def storage_section(study: Study) -> str:
    """The report section: episodes discarded per arm (and per seed), or "" without data."""
    table = storage.discards(study)
    if table is None:
        return ""
    columns = [
        ("env", "env"), ("variant", "variant"),
        ("training episodes", lambda x: f"{int(x['runs']['episodes'].sum()):,}"),
        ("discarded", lambda x: f"{int(x['runs']['discarded'].sum()):,}"),
        ("discarded per seed",
         lambda x: ", ".join(f"{int(d):,}" for d in x["runs"]["discarded"]))]
    return ("## Episodes kept in replay\n\nTraining episodes that failure replay discarded "
            "(did not store; `stored` = 0 in `episodes.csv`), per arm and, in seed order, per "
            "seed. With failure replay off every episode is stored.\n\n"
            + md.table_of(columns, _arms(table)))
