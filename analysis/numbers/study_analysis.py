"""What a study report shows, computed once: the options it was made with (the flags of
``report`` and ``check``), the study, its per-run scores, aggregates, comparisons against
the baseline, 2x2 effects, learning curves and performance profiles."""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from . import claims, equal_steps, factorial, family, storage, tables, verdict_records
from .errors import AnalysisError
from .fork_authors import DEFAULT_REFERENCE
from .formats import REPO_ROOT, display_path
from .hardcore_falls import Falls, coverage_warnings, load_falls
from .load import Study, load_study
from .logged_terms import logged_terms
from .scores import score_runs

PRIMARY_METRIC = "final_return"


@dataclass(frozen=True)
class ReportOptions:
    """How the runs are scored and compared; the CLI flags of ``report`` and ``check``."""

    baseline: str | None = None
    k_final: int = 3
    at_step: int | None = None
    threshold: float | None = None  # None: the envs' registered solved return (default_threshold)
    env_threshold: float | None = None  # what None means for the study's envs (set by analyse)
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
        if self.threshold is not None and self.threshold != self.env_threshold:
            parts.append(f"--threshold {self.threshold:g}")
        if self.reference != "auto":
            parts.append(
                f"--reference {display_path(self.reference) if self.reference else 'none'}"
            )
        if self.note:
            parts.append(f"--note {shlex.quote(self.note)}")
        if self.pipeline_check:
            parts.append("--pipeline-check")
        return " ".join(parts)


def _registered_threshold(env: str) -> float | None:
    """The ``reward_threshold`` Gymnasium registers for ``env`` (None: none, or unknown id)."""
    import gymnasium as gym

    spec = gym.envs.registry.get(env)
    return None if spec is None or spec.reward_threshold is None else float(spec.reward_threshold)


def _shown(threshold: float | None) -> str:
    return "none" if threshold is None else f"{threshold:g}"


def default_threshold(envs: list[str]) -> float | None:
    """The return that counts as solved when ``--threshold`` is not given: the one
    Gymnasium registers for the study's envs (``reward_threshold``: 300 for both walkers),
    or None where an env registers none (Pendulum-v1) or the envs' differ."""
    found = {_registered_threshold(env) for env in envs}
    return found.pop() if len(found) == 1 else None


def resolve_threshold(options: ReportOptions, envs: list[str]) -> ReportOptions:
    """``options`` with its threshold resolved for ``envs``; an AnalysisError where none is
    given and the envs register no common one (300 means nothing on Pendulum-v1, whose
    returns run from about -1500 to -150)."""
    default = default_threshold(envs)
    if options.threshold is None and default is None:
        registered = ", ".join(f"{env} {_shown(_registered_threshold(env))}" for env in envs)
        raise AnalysisError(
            "no solved threshold for the steps-to-threshold and stability scores: Gymnasium "
            f"registers none common to the study's envs ({registered}); give --threshold, the "
            "return that counts as solved")
    threshold = default if options.threshold is None else options.threshold
    return dataclasses.replace(options, threshold=threshold, env_threshold=default)


def resolve_reference(reference: str | None) -> str | None:
    """The reference curves to draw: a fork-authors folder or tidy table; ``"auto"`` means
    the committed ``reports/fork-authors/tidy.csv`` of this repository."""
    if reference is None or str(reference).lower() == "none":
        return None
    if reference != "auto":
        if not Path(reference).exists():
            raise AnalysisError(f"reference {reference} does not exist")
        return str(reference)
    default = REPO_ROOT / DEFAULT_REFERENCE
    return str(default) if default.is_file() else None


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
    claims: pd.DataFrame  # the study's claims, tests and verdicts (empty: no claims)
    arms: pd.DataFrame  # each arm against the claims' baseline on four scores
    claims_baseline: str  # the baseline the claims are tested against
    family: family.Family  # the one family of tests every verdict is corrected over
    verdicts: pd.DataFrame  # every test's verdict as a record (verdict_records)
    falls: Falls | None = None  # the fall evaluation in the report folder (None: none there)
    # Each arm against the baseline at its env's shortest run's last step (empty: every run
    # of an env ended at the same step, as a step budget makes them)
    equal_steps: pd.DataFrame = field(default_factory=pd.DataFrame)
    discussion: str = ""  # the folder's discussion.md: a reading written by hand ("": none)
    # What the components the study varies logged in training, per arm and third of the
    # runs (empty: it varies none, or its runs logged none of their columns)
    logged_terms: pd.DataFrame = field(default_factory=pd.DataFrame)


def analyse(results: str | Path, options: ReportOptions,
            progress: Callable[[str], None] | None = None,
            folder: str | Path | None = None) -> Analysis:
    """Load, score and compare a study as the report does; ``progress(stage)`` hears of
    each stage as it starts (the slow ones: the bootstrap intervals and the figures).
    ``folder``: the report's folder, whose fall evaluation (``python -m algos.tools.falls``)
    and ``discussion.md`` the report shows where it has them."""
    say = progress or (lambda _stage: None)
    if options.note is not None and (not options.note.strip() or "\n" in options.note):
        raise AnalysisError(f"--note must be one non-empty line, got {options.note!r}")
    study = load_study(results)
    options = resolve_threshold(options, list(pd.unique(study.tidy["env"])))
    reference = resolve_reference(options.reference)
    tables.resolve_baseline(study.tidy, options.baseline)  # a bad --baseline before any work
    runs = study.tidy.groupby(["variant", "env", "seed"]).ngroups
    # The first stage is said once the input is known to be good, so that a refused
    # report prints its one-line error alone.
    say(f"scoring {runs} runs of {display_path(results)}")
    scores = score_runs(
        study.tidy,
        k_final=options.k_final,
        at_step=options.at_step,
        threshold=options.threshold,
        episodes_df=study.episodes,
    )
    baseline = tables.resolve_baseline(scores, options.baseline)
    metrics = list(tables.COMPARED_METRICS)
    say(f"comparing every variant with {baseline} (tests and bootstrap intervals)")
    comparisons = tables.compare(scores, baseline, metrics)
    claim_tests, arms, claims_baseline = _claim_tables(study, scores, comparisons, baseline)
    comparisons, effects, claim_table, tests = family.correct(
        comparisons, _effects(study, scores, metrics), claim_tests,
        power=comparisons.attrs["power"])
    falls = None if folder is None else load_falls(
        folder, [baseline, *(v for v in pd.unique(scores["variant"]) if v != baseline)])
    say("aggregates, 2x2 effects, learning curves and performance profiles")
    return Analysis(
        study=study,
        options=options,
        reference=reference,
        scores=scores,
        baseline=baseline,
        aggregates=pd.concat([tables.aggregate(scores, m) for m in metrics], ignore_index=True),
        comparisons=comparisons,
        effects=effects,
        curves=tables.learning_curve(study.tidy, "step"),
        curves_by_episode=tables.learning_curve(study.tidy, "episode"),
        profiles=tables.performance_profile(scores, PRIMARY_METRIC),
        warnings=list(study.warnings)
        + list(scores.attrs.get("warnings", []))
        + list(comparisons.attrs.get("warnings", []))
        + storage.warnings(study)
        + ([] if falls is None else coverage_warnings(falls, scores)),
        claims=claim_table,
        arms=arms,
        claims_baseline=claims_baseline,
        family=tests,
        verdicts=verdict_records.study(study, scores, own_runs(study, scores), comparisons,
                                       effects, claim_table, options.threshold),
        falls=falls,
        discussion=_discussion(folder),
        equal_steps=_equal_steps(study.tidy, baseline),
        logged_terms=logged_terms(study.tidy, study.meta, list(pd.unique(scores["variant"]))),
    )


DISCUSSION = "discussion.md"


def _discussion(folder: str | Path | None) -> str:
    path = None if folder is None else Path(folder) / DISCUSSION
    return path.read_text(encoding="utf-8").strip() if path is not None and path.is_file() else ""


def _equal_steps(tidy: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """The arms at equal env steps, where an episode budget ended an env's runs at different
    steps (more than one evaluation apart)."""
    last = tidy.groupby(["variant", "env", "seed"])["step"].max()
    spread = last.groupby(level="env").agg(lambda s: s.max() - s.min())
    every = tidy.groupby(["variant", "env", "seed"])["step"].diff().median()
    if not (spread > every).any() or baseline not in set(tidy["variant"]):
        return pd.DataFrame()
    return equal_steps.equal_step_comparison(tidy, baseline)


def _effects(study: Study, scores: pd.DataFrame, metrics: list[str]) -> pd.DataFrame:
    """The main effects and interactions of a factorial study, over the factors its meta.json
    names (the levels' order from a user's study definition); a table without meta.json is
    read as the components study's 2x2."""
    meta = study.meta or {}
    return factorial.factorial_effects(
        scores, metrics, factors=meta.get("factors") or factorial.COMPONENT_FACTORS,
        definition=meta.get("definition"))


def _claim_tables(study: Study, scores: pd.DataFrame, comparisons: pd.DataFrame,
                  baseline: str) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """The study's claims' tests (uncorrected) and the arms table, against the baseline the
    claims are about: the study's own, not the imported runs that ``report
    --baseline-from`` adds (their comparisons are then computed among the study's own runs,
    and join the family as tests of their own)."""
    name = str(study.tidy["study"].iloc[0])
    listed = claims.claims_for(name, (study.meta or {}).get("definition"))
    if not listed:
        return pd.DataFrame(), pd.DataFrame(), baseline
    imported = imported_variants(study)
    if imported:
        scores = own_runs(study, scores)
        if baseline in imported:
            baseline = tables.resolve_baseline(scores, (study.meta or {}).get("baseline"))
        comparisons = tables.compare(scores, baseline, list(tables.COMPARED_METRICS))
    return (claims.claim_tests(listed, scores, comparisons, baseline),
            claims.arm_rows(scores, baseline), baseline)


def imported_variants(study: Study) -> set[str]:
    """The variants ``report --baseline-from`` joined to the study (meta.json's external)."""
    return {v for e in (study.meta or {}).get("external") or [] for v in e["variants"]}


def own_runs(study: Study, scores: pd.DataFrame) -> pd.DataFrame:
    """The scores of the study's own runs, without imported ones."""
    return scores[~scores["variant"].isin(imported_variants(study))]
