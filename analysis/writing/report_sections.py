"""The study report's sections of results: how the runs are scored, the claims, the verdicts
and comparisons against the baseline, the scores per variant, the 2x2 effects, sample
efficiency and the per-run scores; where its runs are walkers at an episode budget, the arms
at equal env steps and, with a fall evaluation in the report folder (``python -m
algos.tools.falls``), where each arm falls and its walker; and the reading its authors wrote
beside the numbers (``discussion.md``)."""

from __future__ import annotations

import re
from pathlib import Path

from ..numbers import intervals, machines, stats, storage, tables
from ..numbers.load import Study
from ..numbers.logged_terms import THIRDS
from ..numbers.study_analysis import Analysis
from ..numbers.verdict_records import center
from . import hardcore_sections
from . import markdown as md
from .verdicts import cells, comparability_lines, design_verdict, records, sentence, short_label


def fixed_reading(a: Analysis) -> str:
    """What follows a fixed-sample verdict in a study that ran in looks, whose own verdicts
    are the group-sequential ones (:mod:`analysis.writing.sequential_report`): the same runs
    tested as one sample can come out the other side of 0.05. "" for a fixed design."""
    return " as one fixed sample" if (a.study.meta or {}).get("sequential") else ""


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
    text = md.text("scoring", final=a.scores.attrs["final_definition"], auc=auc, thr=thr,
                   all_means=" (every group here has fewer than 4 seeds)." if all_means else ".")
    in_looks = bool(fixed_reading(a))
    if n_tests:  # with no test (report.no_test_reason) there is nothing to compare
        text += "\n" + md.text("scoring-tests", baseline=a.baseline, poi_runs=tables.POI_MIN_RUNS,
                                alpha=f"{stats.ALPHA:g}", n_tests=n_tests, where=where,
                                family=a.family.describe(),
                                fixed="fixed-sample " if in_looks else "",
                                looks=" " + md.text("scoring-looks") if in_looks else "")
    return text


def aggregates_section(a: Analysis) -> str:
    def median(r) -> str:
        if md.missing(r["median_ci_low"]):
            return f"{md.num(r['median'])} [n/a: < 6 runs]"
        return md.with_ci(r, "median")

    def iqm(r) -> str:
        return "= mean" if intervals.iqm_is_mean(int(r["n"])) else (
            f"**{md.num(r['iqm'])}** {md.ci(r['iqm_ci_low'], r['iqm_ci_high'])}")

    pooled = "" if not (a.aggregates["env"] == tables.ALL_ENVS).any() else (
        " " + md.text("aggregates-pooled", all_envs=tables.ALL_ENVS))
    return (md.text("aggregates", pooled=pooled) + "\n\n"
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
    reading = fixed_reading(a)
    lines = [*comparability_lines(a.study.meta),
             *(sentence(r, reading) for r in records(a.verdicts, "comparison"))]
    return (f"## Verdicts against `{a.baseline}`{reading}\n\n" + "\n".join(f"- {x}" for x in lines)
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
        title, words = "FORK x BC (2x2)", md.text("effects-2x2")
    else:  # any other factorial (analysis.numbers.factorial)
        title = f"{' x '.join(factors)} ({a.effects.attrs.get('design', '')})"
        words = md.text("effects-factorial")
    mean_note = " (the IQM of fewer than 4 runs is the mean)" if centre == "mean" else ""
    return (md.text("effects", title=title, centre=centre, mean_note=mean_note, words=words)
            + "\n\n" + md.table_of([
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
    return md.text("efficiency") + "\n\n" + md.table_of(columns, _arms(a.scores))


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
    """The study's claims (:mod:`analysis.numbers.claims`), each quoted with its verdict (in a
    study that ran in looks: as one fixed sample, then the looks' own), and each arm against
    the claims' baseline on four scores (``arms.csv``); empty for a study without claims."""
    claims = records(a.verdicts, "claim")
    if not claims:
        return ""
    reading = fixed_reading(a)
    looks = {(r["arm"], r["score"], r["env"]): r for r in records(a.verdicts, "sequential")}
    return "\n".join([
        md.text("claims-sequential" if reading else "claims", plural="s" if len(claims) > 1
                else "", baseline=a.claims_baseline, thr=f"{a.options.threshold:g}"), "",
        *(f"- {sentence(r, reading)}{_design_verdict(r, looks)}" for r in claims), "",
        md.text("arms"), "", md.table_of([
            ("env", "env"), ("variant", "variant"),
            ("score", lambda r: md.score_label(r["score"])),
            (a.claims_baseline, "baseline_values"), ("arm", "values"),
            ("median difference", lambda r: md.diff_value(r["median_diff"], r["score"])),
            ("Mann-Whitney p (uncorrected)", lambda r: md.p_value(r["p_mwu"])),
            ("smallest attainable p", lambda r: md.p_value(r["min_attainable_p"]))], a.arms)])


def _design_verdict(claim: dict, looks: dict) -> str:
    """The study's own verdict on ``claim``, where it ran in looks ("" otherwise)."""
    r = looks.get((claim["arm"], claim["score"], claim["env"]))
    return "" if r is None else f" The study's verdict, from its looks: {design_verdict(r)}."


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
    return md.text("storage") + "\n\n" + md.table_of(columns, _arms(table))


def logged_terms_section(a) -> str:
    """What the components the study varies logged in training, per arm and third of its
    runs (empty where it varies none)."""
    t = a.logged_terms
    if t.empty:
        return ""
    helps = dict(zip(t["term"], t["help"]))
    legend = [f"- `{term}`: {help}" for term, help in helps.items()]
    columns = [("env", "env"), ("arm", "variant"), ("term", lambda r: f"`{r['term']}`"),
               *((third.replace("_", " "), lambda r, c=third: "-" if md.missing(r[c])
                  else f"{r[c]:.3g}") for third in THIRDS),
               ("runs", "runs")]
    return "\n".join([md.text("logged-terms"), "", *legend, "", md.table_of(columns, t)])


def equal_steps_section(a) -> str:
    """Each arm against the baseline at its env's shortest run's last step (empty where
    every run of an env ended at the same step)."""
    t = a.equal_steps
    if t.empty:
        return ""
    columns = [("arm", "variant"), ("env", "env"), ("at step", lambda r: f"{r.at_step:,}"),
               ("runs (arm / baseline)", lambda r: f"{r.n_variant} / {r.n_baseline}"),
               ("final return at that step (arm / baseline)",
                lambda r: f"{md.num(r.mean_variant)} / {md.num(r.mean_baseline)}"),
               ("difference [95% CI]", lambda r: f"{md.num(r.mean_diff, sign=True)} "
                f"{md.ci(r.ci_low, r.ci_high, sign=True)}"),
               ("Welch p", lambda r: md.p_value(r.welch_p)),
               ("Hedges' g", lambda r: md.num(r.hedges_g, 2))]
    return md.text("equal-steps", baseline=a.baseline) + "\n\n" + md.table_of(columns, t)


def falls_sections(a, out: Path) -> list[str]:
    """Where each arm fails and its walker, when ``out`` holds a fall evaluation."""
    if a.falls is None:
        return []
    variants = list(dict.fromkeys(a.falls.outcomes["variant"]))
    return [hardcore_sections.falls_section(a.falls, md.text("falls-lead"),
                                            command="python -m algos.tools.falls"),
            hardcore_sections.gif_section(a.falls, variants, out)]


def discussion_section(a) -> str:
    """The folder's ``discussion.md`` under its own heading: a reading of the tables written
    by hand, which quotes no number (the tables hold them)."""
    if not a.discussion:
        return ""
    return md.text("discussion") + "\n\n" + a.discussion
