"""The Markdown report of one study: README.md, figures and machine-readable CSVs.

The report is deterministic: the same tidy table and options give byte-identical
README.md and CSVs (fixed bootstrap seeds, data-driven orders, floats rounded to 6
significant digits, nothing about when or where the report itself was made), which
:func:`check_report` verifies.
"""

from __future__ import annotations

import math
import re
import shlex
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from . import claims, intervals, stats, storage, tables
from . import markdown as md
from . import report_files as files
from .errors import AnalysisError
from .load import DEFAULT_REFERENCE, FORK_AUTHORS_STUDY, Study, load_reference_curves, load_study
from .scores import score_runs

REPORT_FILES = (
    "README.md",
    "scores.csv",
    "aggregates.csv",
    "comparisons.csv",
    "effects.csv",
    "learning_curves.csv",
    "claims.csv",
    "arms.csv",
)
PRIMARY_METRIC = "final_return"


@dataclass(frozen=True)
class ReportOptions:
    """How the runs are scored and compared; the CLI flags of ``report`` and ``check``."""

    baseline: str | None = None
    k_final: int = 3
    at_step: int | None = None
    threshold: float = 300.0
    reference: str | None = "auto"  # a fork-authors folder, None for none, "auto": default
    note: str | None = None  # one line under the title: what the study is for
    pipeline_check: bool = False  # titled and introduced as a pipeline check, not a result

    def flags(self) -> str:
        """The command-line flags that reproduce these options (defaults left out)."""
        parts = []
        if self.baseline is not None:
            parts.append(f"--baseline {self.baseline}")
        if self.k_final != 3:
            parts.append(f"--k-final {self.k_final}")
        if self.at_step is not None:
            parts.append(f"--at-step {self.at_step}")
        if self.threshold != 300.0:
            parts.append(f"--threshold {self.threshold:g}")
        if self.reference != "auto":
            parts.append(
                f"--reference {md.display_path(self.reference) if self.reference else 'none'}"
            )
        if self.note:
            parts.append(f"--note {shlex.quote(self.note)}")
        if self.pipeline_check:
            parts.append("--pipeline-check")
        return " ".join(parts)


def resolve_reference(reference: str | None) -> str | None:
    """The reference curves to draw: a fork-authors folder or tidy table; ``"auto"`` means
    the committed ``reports/fork-authors/tidy.csv`` of this repository."""
    if reference is None or str(reference).lower() == "none":
        return None
    if reference != "auto":
        if not Path(reference).exists():
            raise AnalysisError(f"reference {reference} does not exist")
        return str(reference)
    default = md.REPO_ROOT / DEFAULT_REFERENCE
    return str(default) if default.is_file() else None


# --- the parts of the report ----------------------------------------------------------------


@dataclass
class Analysis:
    """Everything the report shows, computed once."""

    study: Study
    options: ReportOptions
    reference: str | None
    scores: pd.DataFrame
    baseline: str
    aggregates: pd.DataFrame
    comparisons: pd.DataFrame
    effects: pd.DataFrame
    curves: pd.DataFrame
    curves_by_episode: pd.DataFrame
    profiles: pd.DataFrame
    warnings: list[str]


def analyse(results: str | Path, options: ReportOptions) -> Analysis:
    """Load, score and compare a study as the report does."""
    if options.note is not None and (not options.note.strip() or "\n" in options.note):
        raise AnalysisError(f"--note must be one non-empty line, got {options.note!r}")
    study = load_study(results)
    reference = resolve_reference(options.reference)
    scores = score_runs(
        study.tidy,
        k_final=options.k_final,
        at_step=options.at_step,
        threshold=options.threshold,
        episodes_df=study.episodes,
    )
    baseline = tables.resolve_baseline(scores, options.baseline)
    metrics = list(tables.COMPARED_METRICS)
    comparisons = tables.compare(scores, baseline, metrics)
    return Analysis(
        study=study,
        options=options,
        reference=reference,
        scores=scores,
        baseline=baseline,
        aggregates=pd.concat([tables.aggregate(scores, m) for m in metrics], ignore_index=True),
        comparisons=comparisons,
        effects=tables.factorial_effects(scores, metrics),
        curves=tables.learning_curve(study.tidy, "step"),
        curves_by_episode=tables.learning_curve(study.tidy, "episode"),
        profiles=tables.performance_profile(scores, PRIMARY_METRIC),
        warnings=list(study.warnings)
        + list(scores.attrs.get("warnings", []))
        + list(comparisons.attrs.get("warnings", []))
        + storage.warnings(study),
    )


def metric_label(metric: str, scores: pd.DataFrame) -> str:
    if metric == "final_return":
        return f"final return ({scores.attrs.get('final_definition', 'final evaluations')})"
    if metric == "auc":
        return "AUC (mean evaluation return over the run)"
    return metric


def _short_label(metric: str, scores: pd.DataFrame) -> str:
    if metric == "final_return":
        definition = scores.attrs.get("final_definition", "")
        if definition.startswith("evaluation at step"):
            return "return at step " + definition.removeprefix("evaluation at step ")
        return "final return"
    return "AUC" if metric == "auc" else metric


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


def verdict(row: pd.Series, n_tests: int, scores: pd.DataFrame, alpha: float = stats.ALPHA) -> str:
    """One comparison in plain words, saying when the evidence is insufficient."""
    label = _short_label(row["metric"], scores)
    name = f"**{row['variant']} vs {row['baseline']} on {row['env']}** ({label})"
    n, nb = int(row["n"]), int(row["n_baseline"])
    effect = (
        f"{center_name(n, nb)} difference "
        f"{md.signed_ci(row['diff'], row['diff_ci_low'], row['diff_ci_high'])}"
    )
    seeds = f"{n} seeds per group" if n == nb else f"{n} vs {nb} seeds"
    if min(n, nb) < 2:
        return (
            f"{name}: {effect}; cannot be tested with {min(n, nb)} seed in a group "
            f"({n} vs {nb}): insufficient evidence either way; run more seeds."
        )
    tests = (
        f"Welch p={md.p_value(row['p_welch'])}, Holm-corrected p={md.p_value(row['p_holm'])} over "
        f"{n_tests} comparison{'s' if n_tests > 1 else ''} ({mann_whitney_text(row, alpha)})"
    )
    g, needed = row["hedges_g"], row["seeds_needed"]
    if not md.missing(row["p_holm"]) and row["p_holm"] < alpha:
        direction = "higher" if row["mean_diff"] > 0 else "lower"
        text = (
            f"{name}: {effect}; {tests}: significant at {alpha:g} with {seeds}; "
            f"{row['variant']} scores {direction} than {row['baseline']} "
            f"(Hedges' g = {md.num(g, 2)})."
        )
        if row["diff_ci_low"] <= 0 <= row["diff_ci_high"]:
            text += f" The {center_name(n, nb)} CI still includes 0, so the size of the gap is uncertain."
        return text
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
    if not md.missing(row["p_welch"]) and row["p_welch"] < alpha:
        text += f" (Welch's p is under {alpha:g} before the correction for multiple comparisons.)"
    if not md.missing(row["diff_ci_low"]) and (row["diff_ci_low"] > 0 or row["diff_ci_high"] < 0):
        text += (
            f" The 95% CI of the {center_name(n, nb)} difference excludes 0, but it is not "
            f"corrected for the {n_tests} comparisons: suggestive only."
        )
    return text


def _corrected_level(row: pd.Series, n_tests: int) -> str:
    """The level seeds are planned at, in words: alpha / m, Holm's first step."""
    level = float(row["seeds_needed_alpha"])
    if n_tests <= 1:
        return f"the {level:g} level"
    return f"the corrected level {level:.3g} ({stats.ALPHA:g} / {n_tests}, as Holm asks of the smallest p)"


def _setup_section(a: Analysis) -> str:
    meta = a.study.meta or {}
    tidy = a.study.tidy

    def field(key: str, render: Callable = str) -> str:
        value = meta.get(key)
        return "unknown" if value is None or value == "" else render(value)

    def machine(value) -> str:
        if isinstance(value, dict):
            return "; ".join(f"{k}: {v}" for k, v in value.items()) or "unknown"
        return str(value)

    variants = [f"{v} (baseline)" if v == a.baseline else v for v in pd.unique(tidy["variant"])]
    seeds_in_data = sorted(int(s) for s in tidy["seed"].unique())
    rows = [
        ["Study", f"`{tidy['study'].iloc[0]}`"],
        ["Budget", field("budget")],
        ["Seeds (meta.json)", field("seeds", lambda s: ", ".join(map(str, s)) + f" ({len(s)})")],
        ["Seeds (in the data)", ", ".join(map(str, seeds_in_data)) + f" ({len(seeds_in_data)})"],
        ["Steps", field("steps", md.per_env(md.steps))],
        ["Episodes", field("episodes", md.per_env(md.steps))],
        ["Envs", ", ".join(pd.unique(tidy["env"]))],
        ["Variants", ", ".join(variants)],
        ["Factors", field("factors", lambda f: ", ".join(f) if f else "none")],
        ["Machine", field("machine", machine)],
        ["Command (that made the data)", field("command", lambda c: f"`{c}`")],
        ["Started", field("started")],
        ["Finished", field("finished")],
        ["Wall time" + (" (sum over the parts)" if meta.get("parts") else ""),
         field("wall_time_s", lambda s: f"{float(s):,.0f} s")],
        [
            "Data",
            f"{tidy.groupby(['variant', 'env', 'seed']).ngroups} runs, {len(tidy):,} "
            f"evaluations, steps {tidy['step'].min():,} to {tidy['step'].max():,}; "
            + (
                "training episodes: yes"
                if a.study.episodes is not None
                else "training episodes: none (no episodes.csv)"
            ),
        ],
    ]
    for entry in meta.get("external") or []:  # python -m analysis report --baseline-from
        made = "; ".join(f"`{x}`" if x == entry.get("command") else str(x)
                         for x in (entry.get("budget"), entry.get("command")) if x)
        rows.append(["Imported runs", f"{', '.join(entry['variants'])} on "
                     f"{', '.join(entry['envs'])}, from `{entry['source']}`"
                     + (f" ({made})" if made else "")])
    if a.study.meta is None:
        rows.insert(0, ["meta.json", "absent: setup fields are unknown"])
    return "## Setup\n\n" + md.table(["field", "value"], rows) + _parts_table(meta)


def _parts_table(meta: dict) -> str:
    """A study merged from parts (``python -m ablations merge``): the command, commit and
    timings of each part, so every run can be traced to the command that made it."""
    parts = meta.get("parts") or []
    if not parts:
        return ""
    def trials(p: dict) -> str:
        n = p.get("trials", "unknown")
        return f"{n} ({p['trials_reused']} reused)" if p.get("trials_reused") else str(n)

    rows = [[f"`{p.get('path')}`", f"`{p.get('command')}`",
             p.get("command_commit") or (p.get("machine") or {}).get("commit", "unknown"),
             p.get("started") or "unknown",
             "unknown" if p.get("wall_time_s") is None else f"{float(p['wall_time_s']):,.0f} s",
             trials(p)] for p in parts]
    return ("\n\nThe data were run in parts and joined by the command above; each part:\n\n"
            + md.table(["part", "command", "commit", "started", "wall time", "trials"], rows)
            + _where_runs_ran(meta))


def _where_runs_ran(meta: dict) -> str:
    """For a study that reused earlier runs (``ablations run --reuse``): which runs its
    parts ran and which came from earlier results, with the commit and CPU of each. Runs
    repeat exactly on one machine, not across CPU models."""
    reused = meta.get("reused") or []
    if not reused:
        return ""
    taken = {r["trial"] for r in reused}
    rows = []
    for p in meta.get("parts") or []:
        ran = [t for t in p.get("runs") or [] if t not in taken]
        if ran:
            machine = p.get("machine") or {}
            rows.append([_run_list(ran), f"run by part `{p.get('path')}`",
                         machine.get("commit", "unknown"), machine.get("cpu", "unknown")])
    groups: dict[tuple, list[dict]] = {}
    for r in reused:
        key = (r.get("source"), r.get("source_study"), r.get("source_variant"), r.get("commit"),
               (r.get("machine") or {}).get("cpu"))
        groups.setdefault(key, []).append(r)
    for (source, study, variant, commit, cpu), items in groups.items():
        ids = ", ".join(r["trial_id"] for r in items)
        steps = {r.get("source_steps") for r in items} - {None}
        used = {r.get("steps_used") for r in items} - {None}
        prefix = (f"; its first {md.steps(min(used))} steps" if used and steps
                  and min(used) < min(steps) else "")
        rows.append([_run_list([r["trial"] for r in items]),
                     f"reused from `{source}` (study {study}, variant {variant}, trials "
                     f"{ids}{prefix})", commit or "unknown", cpu or "unknown"])
    return ("\n\nWhere each run ran (a run repeats exactly on one machine, not across CPU "
            "models; `meta.json` `reused` has each reused run's source in full):\n\n"
            + md.table(["runs", "how", "commit", "CPU"], rows))


def _run_list(keys: list[str]) -> str:
    """``a/E/s0, a/E/s1, b/E/s0`` -> ``a s0, s1; b s0`` (one env) or with the env."""
    by: dict[str, list[str]] = {}
    envs = {k.split("/")[1] for k in keys if k.count("/") >= 2}
    for k in keys:
        variant, env, seed = k.rsplit("/", 2)
        label = variant if len(envs) <= 1 else f"{variant} on {env}"
        by.setdefault(label, []).append(seed)
    return "; ".join(f"{label} {', '.join(seeds)}" for label, seeds in by.items())


def _scoring_section(a: Analysis) -> str:
    o = a.options
    thr = f"{o.threshold:g}"
    n_tests = int(a.comparisons["p_welch"].notna().sum())
    smallest = int(a.aggregates["n"].min()) if not a.aggregates.empty else 0
    iqm_line = (
        "- **IQM**: the interquartile mean (`scipy.stats.trim_mean(x, 0.25)`), which cuts "
        "floor(n/4) runs from each end: robust to an outlier seed from 4 runs on. **Below 4 runs "
        "it cuts nothing and is the plain mean, no more robust than it**; this report then "
        "calls it the mean"
        + (" (every group here has fewer than 4 seeds)." if smallest and intervals.iqm_is_mean(
            int(a.aggregates["n"].max())) else ".")
    )
    return "\n".join(
        [
            "## How the runs are scored and compared",
            "",
            f"- **final return**: {a.scores.attrs['final_definition']} of each run"
            + (
                " (`--at-step`). **AUC**: the mean evaluation return over the run's evaluations "
                f"up to step {o.at_step:,}, the same stretch; the other scores use the whole run."
                if o.at_step is not None
                else ". **AUC**: the mean evaluation return over all of a run's evaluations."
            ),
            f"- **Threshold {thr}**: the first evaluation at or above it (steps and episodes); "
            "a run "
            "that never gets there is censored at its last step and shown as not reached. After "
            f"that first evaluation: the fraction of later evaluations still >= {thr}, and the "
            "largest drop below the running best. **Episodes to a 100-episode training mean of "
            f"{thr}**: from the training episodes, censored likewise.",
            iqm_line,
            "- **95% CIs** that keep their coverage at 3 to 10 seeds (simulated in "
            "`analysis/README.md`): Student's t for a mean; for an IQM of 4 or more runs, "
            "Tukey-McLaughlin's t interval from the winsorized variance; for a median, the "
            "distribution-free interval between two order statistics, which needs at least 6 "
            "runs (n/a below). Differences from the baseline: Welch's interval for means, Yuen's "
            "for IQMs. All-envs rows pool the runs (the mean's CI stratified over envs).",
            f"- **Comparisons** against the baseline `{a.baseline}`: two-sided Welch's t-test, "
            "Holm-Bonferroni corrected over all "
            f"{n_tests} comparisons in this report (Colas et al. 2019); Mann-Whitney U where its "
            "group sizes let it reach 0.05 (else its smallest possible p is given); Hedges' g; "
            "probability of improvement P(variant run > baseline run), ties 1/2, with a "
            f"percentile bootstrap CI from {tables.POI_MIN_RUNS} seeds per group (n/a below, "
            "where it undercovers); seeds needed: the smallest number of seeds per group for a "
            "two-sample t-test to have 80% power against an effect of size |g| (noncentral t) "
            f"at {stats.ALPHA:g} / {max(n_tests, 1)}, the level Holm's correction asks of the "
            "smallest p.",
        ]
    )


def _center_cell(value, low, high, n: int, bold: bool = False) -> str:
    estimate = f"**{md.num(value)}**" if bold else md.num(value)
    if bold and intervals.iqm_is_mean(n):
        return "= mean"
    return f"{estimate} {md.ci(low, high)}"


def _aggregates_section(a: Analysis) -> str:
    rows = []
    for _, r in a.aggregates.iterrows():
        median_ci = (
            md.ci(r["median_ci_low"], r["median_ci_high"])
            if not md.missing(r["median_ci_low"])
            else "[n/a: < 6 runs]"
        )
        rows.append(
            [
                r["env"],
                r["variant"],
                _short_label(r["metric"], a.scores),
                r["n"],
                f"{md.num(r['mean'])} {md.ci(r['mean_ci_low'], r['mean_ci_high'])}",
                f"{md.num(r['median'])} {median_ci}",
                _center_cell(r["iqm"], r["iqm_ci_low"], r["iqm_ci_high"], int(r["n"]), bold=True),
            ]
        )
    pooled = ""
    if (a.aggregates["env"] == tables.ALL_ENVS).any():
        pooled = (
            f" `{tables.ALL_ENVS}`: every env's runs pooled, the mean's CI stratified over envs; "
            "these are raw returns, so read that row only when the envs' returns share a scale."
        )
    return (
        "## Scores per variant\n\nPoint estimate [95% CI] over seeds; \"= mean\": with fewer "
        "than 4 runs the IQM trims nothing and equals the mean." + pooled + "\n\n"
        + md.table(["env", "variant", "score", "n", "mean", "median", "IQM"], rows)
    )


def _comparisons_section(a: Analysis) -> str:
    c = a.comparisons
    if c.empty:
        return (
            f"## Comparisons against `{a.baseline}`\n\n"
            "No other variant shares an env with the baseline."
        )
    rows = []
    for _, r in c.iterrows():
        rows.append(
            [
                r["env"],
                _short_label(r["metric"], a.scores),
                r["variant"],
                f"{r['n']} / {r['n_baseline']}",
                f"{center_name(r['n'], r['n_baseline'])} "
                + md.signed_ci(r["diff"], r["diff_ci_low"], r["diff_ci_high"]),
                md.p_value(r["p_welch"]),
                md.p_value(r["p_mwu"])
                if md.missing(r["p_mwu_min"]) or r["p_mwu_min"] < stats.ALPHA
                else f"n/a (min {md.p_value(r['p_mwu_min'])})",
                md.p_value(r["p_holm"]),
                md.num(r["hedges_g"], 2),
                md.num(r["prob_improvement"], 2)
                + (" " + md.ci(r["poi_ci_low"], r["poi_ci_high"], 2)
                   if not md.missing(r["poi_ci_low"]) else ""),
                md.seeds_needed(r["seeds_needed"]),
            ]
        )
    header = [
        "env",
        "score",
        "variant",
        "n / n baseline",
        "IQM (or mean) diff [95% CI]",
        "Welch p",
        "MWU p",
        "Holm p (Welch)",
        "Hedges' g",
        "P(improvement) [95% CI]",
        f"seeds needed (80% power at {c['seeds_needed_alpha'].iloc[0]:.3g})",
    ]
    verdicts = "\n".join(f"- {verdict(r, len(c), a.scores)}" for _, r in c.iterrows())
    return (
        f"## Verdicts against `{a.baseline}`\n\n{verdicts}\n\n"
        f"## Comparisons against `{a.baseline}`\n\n" + md.table(header, rows)
    )


def _effects_section(a: Analysis) -> str:
    if a.effects.empty:
        return ""
    alpha = stats.ALPHA
    rows = [
        [
            r["env"],
            _short_label(r["metric"], a.scores),
            r["effect"],
            f"{md.num(r['estimate'], sign=True)} {md.ci(r['ci_low'], r['ci_high'], sign=True)}",
            md.p_value(r["p"]),
            md.p_value(r["p_holm"]),
            "n/a" if md.missing(r["p_holm"]) else ("yes" if r["p_holm"] < alpha else "no"),
            r["cells"],
        ]
        for _, r in a.effects.iterrows()
    ]
    sizes = [int(x) for cells in a.effects["cells"] for x in re.findall(r"n=(\d+)", cells)]
    center = center_name(*sizes)
    return (
        f"## FORK x BC (2x2) effects\n\nOn the {center} of each cell"
        + (" (the IQM of fewer than 4 runs is the mean)" if center == "mean" else "")
        + ". Main effect: the factor's gain averaged over the other factor off and on. "
        "Interaction, on the same scale: half of (fork-bc - bc) - (fork - td3), so FORK's gain "
        "is the main effect plus the interaction with BC on and minus it with BC off. 95% CIs "
        "and t tests from each cell's own spread (Welch-Satterthwaite degrees of freedom); "
        f"the flag is Holm-Bonferroni corrected over all {len(a.effects)} rows of this table, "
        "as the comparisons are.\n\n"
        + md.table(
            ["env", "score", "effect", "estimate [95% CI]", "p", "Holm p",
             f"significant at {alpha:g} (Holm)", "cells"],
            rows,
        )
    )


def _efficiency_section(a: Analysis) -> str:
    s = a.scores
    thr = f"{a.options.threshold:g}"
    rows = []
    for (env, variant), cell in s.groupby(["env", "variant"], sort=False):
        reached = cell["reached_threshold"]
        per_run = ", ".join(
            md.steps(r["steps_to_threshold"])
            if r["reached_threshold"]
            else f"not reached (> {r['last_step']:,})"
            for _, r in cell.iterrows()
        )
        train = cell["train_mean_reached"]
        if train.isna().all():
            train_text = "n/a (no training episodes)"
        else:
            train_text = ", ".join(
                md.steps(r["episodes_to_train_mean"])
                if r["train_mean_reached"] is True
                else (
                    "n/a"
                    if md.missing(r["train_episodes"])
                    else f"not reached (> {int(r['train_episodes']):,})"
                )
                for _, r in cell.iterrows()
            )
        rows.append(
            [
                env,
                variant,
                f"{int(reached.sum())}/{len(cell)}",
                per_run,
                md.num(cell["frac_above_after"].median(), 2),
                md.num(cell["max_drop_after"].median()),
                train_text,
            ]
        )
    header = [
        "env",
        "variant",
        f"runs reaching {thr}",
        f"steps to {thr} per seed",
        f"median fraction of later evals >= {thr}",
        "median largest drop after",
        f"episodes to a 100-episode training mean of {thr}",
    ]
    return (
        '## Sample efficiency and stability\n\nPer seed, in seed order; "not reached (> N)" '
        "is censored at the run's last evaluation.\n\n" + md.table(header, rows)
    )


def _runs_section(a: Analysis) -> str:
    rows = []
    for _, r in a.scores.iterrows():
        rows.append(
            [
                r["env"],
                r["variant"],
                r["seed"],
                md.num(r["final_return"]),
                md.num(r["auc"]),
                md.num(r["best_return"]),
                md.steps(r["steps_to_threshold"])
                if r["reached_threshold"]
                else f"not reached (> {r['last_step']:,})",
                md.num(r["frac_above_after"], 2),
                md.num(r["max_drop_after"]),
            ]
        )
    header = [
        "env",
        "variant",
        "seed",
        _short_label("final_return", a.scores),
        "AUC",
        "best",
        f"steps to {a.options.threshold:g}",
        "later evals above",
        "largest drop after",
    ]
    return "## Per-run scores\n\nAlso in `scores.csv`.\n\n" + md.table(header, rows)


@dataclass
class Figure:
    file: str
    title: str
    caption: str
    draw: Callable[[Path], Path] | None  # None: not drawn, caption says why


def figure_plan(a: Analysis) -> list[Figure]:
    """The report's figures, decided from the data alone (so README.md does not depend on
    whether they are rendered)."""
    from . import figures  # matplotlib only when a report is made

    label = _short_label(PRIMARY_METRIC, a.scores)
    study_name = a.study.tidy["study"].iloc[0]
    reference_rows = None
    if a.reference is not None and study_name != FORK_AUTHORS_STUDY:
        frames = [load_reference_curves(a.reference, env) for env in pd.unique(a.study.tidy["env"])]
        frames = [f for f in frames if not f.empty]
        reference_rows = pd.concat(frames, ignore_index=True) if frames else None
    if study_name == FORK_AUTHORS_STUDY:
        ref_note = " The FORK authors' reference curves are not drawn: this study is that data."
    elif reference_rows is not None:
        ref_note = (
            " Black and gray, dashed and dash-dotted (styles no variant of this study uses): "
            f"the FORK authors' published curves ({', '.join(pd.unique(reference_rows['env']))},"
            f" IQM over their seeds), from `{md.display_path(a.reference)}`, up to this "
            "study's last step."
        )
    elif a.reference is not None:
        ref_note = " No FORK-authors reference curve matches these envs."
    else:
        ref_note = " No reference curves (none given, default folder absent)."
    thr = a.options.threshold
    c = a.comparisons
    primary = c[c["metric"] == PRIMARY_METRIC]
    curve_n = int(a.curves["n"].max()) if not a.curves.empty else 0
    center = "mean" if intervals.iqm_is_mean(curve_n) else "IQM"
    center_text = (
        "Mean evaluation return across seeds (the IQM of fewer than 4 runs is the mean) "
        if center == "mean"
        else "IQM evaluation return across seeds (the mean where fewer than 4 runs remain) "
    )
    profile_n = int(a.profiles["n"].min()) if not a.profiles.empty else 0
    plan = [
        Figure(
            "learning_curves_steps.png",
            "Learning curves against environment steps",
            center_text + "with its 95% CI band (t interval), one panel per env." + ref_note,
            lambda p: figures.plot_learning_curves(
                a.curves,
                p,
                x="step",
                reference=reference_rows,
                threshold=thr,
                mark_step=a.options.at_step,
            ),
        ),
    ]
    if a.curves_by_episode.empty:
        plan.append(
            Figure(
                "learning_curves_episodes.png",
                "Learning curves against training episodes",
                "Not drawn: the tidy table has no episode counts.",
                None,
            )
        )
    else:
        plan.append(
            Figure(
                "learning_curves_episodes.png",
                "Learning curves against training episodes",
                "As above against the number of training episodes finished; each run is "
                "interpolated "
                "between its evaluations, up to the last episode every run of the env reached.",
                lambda p: figures.plot_learning_curves(
                    a.curves_by_episode, p, x="episode", threshold=thr
                ),
            )
        )
    if a.study.episodes is None or a.study.episodes.empty:
        plan.append(
            Figure(
                "training_episodes.png",
                "Training-episode returns",
                "Not drawn: no training episodes (episodes.csv) for this study.",
                None,
            )
        )
    else:
        plan.append(
            Figure(
                "training_episodes.png",
                "Training-episode returns",
                "Each training episode's return (faint) and the 100-episode moving average "
                "(solid; full windows only, so it starts at episode 100 and a run of fewer "
                "episodes has none), per seed, against episode number; one panel per variant "
                "and env.",
                lambda p: figures.plot_training_episodes(a.study.episodes, p, threshold=thr),
            )
        )
    final_aggregates = a.aggregates[a.aggregates["metric"] == PRIMARY_METRIC]
    plan.append(
        Figure(
            "final_return_intervals.png",
            f"Interval estimates of the {label}",
            (
                "Median and mean over seeds with 95% CIs; no IQM panel, since with fewer than "
                "4 runs per variant the IQM is the mean."
                if all(intervals.iqm_is_mean(n) for n in final_aggregates["n"])
                else "Median, IQM and mean over seeds with 95% CIs."
            )
            + (
                " The median has no CI below 6 runs (no distribution-free 95% interval exists)."
                if (final_aggregates["n"] < 6).any()
                else ""
            ),
            lambda p: figures.plot_interval_estimates(final_aggregates, p, label=label),
        )
    )
    plan.append(
        Figure(
            "performance_profiles.png",
            f"Performance profiles of the {label}",
            "Fraction of runs scoring above each threshold τ (Agarwal et al. 2021)"
            + (
                f"; no bands: with {profile_n} runs a 95% band of a fraction spans most of "
                f"[0, 1] and would hide the curves (drawn from {figures.PROFILE_BAND_MIN_RUNS} "
                "runs per variant)."
                if profile_n < figures.PROFILE_BAND_MIN_RUNS
                else ", with light exact (Clopper-Pearson) 95% bands."
            ),
            lambda p: figures.plot_performance_profiles(a.profiles, p, label=label, threshold=thr),
        )
    )
    if primary.empty:
        plan.append(
            Figure(
                "probability_of_improvement.png",
                "Probability of improvement",
                "Not drawn: nothing to compare with the baseline.",
                None,
            )
        )
    else:
        plan.append(
            Figure(
                "probability_of_improvement.png",
                "Probability of improvement",
                f"P(a run of the variant scores a higher {label} than a run of "
                f"`{a.baseline}`); 0.5 means no improvement. "
                + (
                    "95% percentile bootstrap CIs."
                    if primary["poi_ci_low"].notna().all()
                    else f"No CI below {tables.POI_MIN_RUNS} seeds per group, where the "
                    "bootstrap's undercovers (analysis/README.md)."
                ),
                lambda p: figures.plot_probability_of_improvement(primary, p, label=label),
            )
        )
    return plan


def render_readme(
    a: Analysis, out: str | Path, plan: list[Figure], self_contained: bool, results: str | Path
) -> str:
    out_text = md.display_path(out)
    source = f"{out_text}/tidy.csv" if self_contained else md.display_path(results)
    flags = a.options.flags()
    regenerate = f"python -m analysis report {source} --out {out_text}" + (
        f" {flags}" if flags else ""
    )
    check = f"python -m analysis check {source} --out {out_text}" + (f" {flags}" if flags else "")
    study_name = a.study.tidy["study"].iloc[0]
    warnings = "\n".join(f"- {w}" for w in a.warnings) if a.warnings else "None."
    figure_lines = []
    for f in plan:
        figure_lines.append(f"### {f.title}\n\n{f.caption}\n")
        if f.draw is not None:
            figure_lines.append(f"![{f.title}](figures/{f.file})\n")
    claim_text, _, _ = _claims(a)
    title = (
        f"# Pipeline check: study `{study_name}`"
        if a.options.pipeline_check
        else f"# Study `{study_name}`"
    )
    pipeline = (
        "> **A pipeline check, not a result.** It shows that the code runs end to end (training, "
        "export, statistics, figures); its budget is too small for any comparison below to say "
        "which variant is better."
        if a.options.pipeline_check
        else ""
    )
    sections = [
        title,
        pipeline,
        f"> **Note.** {a.options.note}" if a.options.note else "",
        "Generated by `python -m analysis report` from the tidy table"
        + (
            " in this folder (`tidy.csv`, with `meta.json` and `episodes.csv` when the study "
            "has them)."
            if self_contained
            else f" `{source}`."
        )
        + " Regenerate (README.md and the CSVs come out byte for byte the same):\n\n"
        f"```\n{regenerate}\n```\n\nCheck that this folder is up to date: `{check}`",
        _setup_section(a),
        "## Warnings\n\n" + warnings,
        _scoring_section(a),
        claim_text,
        _comparisons_section(a),
        _aggregates_section(a),
        _effects_section(a),
        _efficiency_section(a),
        storage.section(a.study),
        "## Figures\n\n" + "\n".join(figure_lines).rstrip(),
        _runs_section(a),
        "## Files\n\n`scores.csv` (per run), `aggregates.csv` (per variant and env), "
        "`comparisons.csv` (against the baseline)"
        + (", `effects.csv` (2x2 effects)" if not a.effects.empty else "")
        + (", `claims.csv` (the study's claims, tests and verdicts), `arms.csv` (each arm "
           "against the baseline on four scores)" if claim_text else "")
        + ", `learning_curves.csv` (IQM and CI per evaluation step); floats to 6 significant "
        "digits.",
    ]
    return "\n\n".join(s for s in sections if s) + "\n"


def _claims(a: Analysis) -> tuple[str, pd.DataFrame, pd.DataFrame]:
    """The study's claims on its factor (:mod:`analysis.claims`), if the study makes any."""
    name = str(a.study.tidy["study"].iloc[0])
    imported = {v for e in (a.study.meta or {}).get("external") or [] for v in e["variants"]}
    if not imported or not claims.claims_for(name):
        return claims.claims_section(name, a.scores, a.comparisons, a.baseline,
                                     a.options.threshold)
    # The claims are about the study's own arms and its own baseline, not the imported runs
    # that report --baseline-from adds.
    own = a.scores[~a.scores["variant"].isin(imported)]
    baseline = a.baseline if a.baseline not in imported else tables.resolve_baseline(
        own, (a.study.meta or {}).get("baseline"))
    comparisons = tables.compare(own, baseline, list(tables.COMPARED_METRICS))
    return claims.claims_section(name, own, comparisons, baseline, a.options.threshold)


def write_report(
    results: str | Path,
    out: str | Path,
    options: ReportOptions | None = None,
    *,
    render_figures: bool = True,
    self_contained: bool = True,
    write_to: str | Path | None = None,
) -> Path:
    """Write the report of the study at ``results`` (a results folder or tidy file) to
    ``out``: README.md, the CSVs, figures/*.png and, when ``self_contained``, a copy of the
    tidy table (and meta.json / episodes.csv) so that it regenerates from the folder alone.

    ``write_to`` writes the files elsewhere while README.md still describes ``out`` (used
    by :func:`check_report`). Returns the folder written."""
    options = options or ReportOptions()
    a = analyse(results, options)
    target = Path(write_to) if write_to is not None else Path(out)
    target.mkdir(parents=True, exist_ok=True)
    plan = figure_plan(a)
    if render_figures:
        drawn = {f.file for f in plan if f.draw is not None}
        for stale in sorted((target / "figures").glob("*.png")):
            if stale.name not in drawn:
                stale.unlink()  # from an earlier report of another shape
        for f in plan:
            if f.draw is not None:
                f.draw(target / "figures" / f.file)
    if self_contained and write_to is None:
        files.copy_inputs(a.study, target)
    md.write_csv(a.scores, target / "scores.csv")
    md.write_csv(a.aggregates, target / "aggregates.csv")
    md.write_csv(a.comparisons, target / "comparisons.csv")
    if not a.effects.empty:
        md.write_csv(a.effects, target / "effects.csv")
    elif (target / "effects.csv").is_file():
        (target / "effects.csv").unlink()  # stale from an earlier study layout
    md.write_csv(a.curves, target / "learning_curves.csv")
    _, claim_table, arm_table = _claims(a)
    for name, table in (("claims.csv", claim_table), ("arms.csv", arm_table)):
        if not table.empty:
            md.write_csv(table, target / name)
        elif (target / name).is_file():
            (target / name).unlink()
    readme = render_readme(a, out, plan, self_contained, results)
    (target / "README.md").write_text(readme, encoding="utf-8", newline="\n")
    return target


def check_report(
    results: str | Path,
    out: str | Path,
    options: ReportOptions | None = None,
    *,
    self_contained: bool = True,
) -> list[str]:
    """Regenerate the report of ``results`` in a temporary folder and compare README.md and
    the CSVs with those in ``out`` byte for byte (figures: only that they exist). Returns
    one entry per file that differs or is missing (empty: up to date)."""
    out = Path(out)
    problems = []
    with tempfile.TemporaryDirectory(prefix="analysis-check-") as tmp:
        fresh = write_report(
            results, out, options, render_figures=False, self_contained=self_contained, write_to=tmp
        )
        for name in REPORT_FILES:
            new_path, old_path = fresh / name, out / name
            if not new_path.is_file() and not old_path.is_file():
                continue
            if not old_path.is_file():
                problems.append(f"{name} missing")
            elif not new_path.is_file():
                problems.append(f"{name} should not exist")
            else:
                old, new = old_path.read_bytes(), new_path.read_bytes()
                if old != new:
                    problems.append(f"{name} differs (first at line {files.first_difference(old, new)})")
        readme = (fresh / "README.md").read_text(encoding="utf-8")
    for line in readme.splitlines():
        if line.startswith("![") and "](figures/" in line:
            figure = line.split("](", 1)[1].rstrip(")")
            if not (out / figure).is_file():
                problems.append(f"{figure} missing")
    return problems
