"""What the walker report shows, computed (and validated) before anything is written: the
milestones of each seed, the FORK authors' TD3-FORK on the same env, and the runs of the same
config in another study."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from algos.schema import RUN_KEYS

from .errors import AnalysisError
from .fork_authors import FORK_AUTHORS_STUDY, load_reference_curves
from .load import Study, load_study, validate_tidy
from .same_config import SameConfig, load_same_config
from .scores import check_threshold, milestones, score_runs
from .study_analysis import resolve_reference

REFERENCE_VARIANT = "td3-fork"  # the FORK authors' curves we compare with


@dataclass
class Walker:
    """Everything the report shows, computed (and validated) before anything is written."""

    study: Study
    threshold: float
    reference_option: str | None  # as given: "auto", a path or None
    reference: str | None  # resolved path, None when there is none
    milestones: pd.DataFrame
    fork_curves: pd.DataFrame | None  # the FORK authors' TD3-FORK evaluations on our env
    fork_scores: pd.DataFrame | None  # their first evaluation >= threshold, per seed
    has_wall_time: bool
    warnings: list[str]
    same_config_option: str | None = None  # as given
    same_config: SameConfig | None = None

    @property
    def variant(self) -> str:
        return str(self.milestones["variant"].iloc[0])

    @property
    def env(self) -> str:
        return str(self.milestones["env"].iloc[0])


def fork_reference(reference: str | None, env: str, threshold: float):
    """The FORK authors' TD3-FORK curves on ``env`` and, per seed, their first evaluation
    >= ``threshold`` (scored by :func:`analysis.score_runs`, as ours are); (None, None)
    when the reference holds none."""
    if reference is None:
        return None, None
    try:
        curves = load_reference_curves(reference, env)
    except KeyError as exc:  # a table, but not of curves
        raise AnalysisError(f"reference {reference} is not a tidy table of curves: no column {exc}") from None
    curves = curves[curves["variant"] == REFERENCE_VARIANT]
    if curves.empty:
        return None, None
    tidy, _ = validate_tidy(curves.assign(study=FORK_AUTHORS_STUDY), source=str(reference))
    scores = score_runs(tidy, threshold=threshold)
    return tidy, scores[["seed", "reached_threshold", "steps_to_threshold", "last_step"]]


def analyse_walker(
    results: str | Path,
    threshold: float = 300.0,
    reference: str | None = "auto",
    same_config: str | None = None,
) -> Walker:
    """Load and check a walker study and compute its milestones. Raises
    :class:`AnalysisError` for input this report cannot use (before anything is written)."""
    threshold = check_threshold(threshold)
    resolved = resolve_reference(reference)
    study = load_study(results)
    tidy = study.tidy
    for column in ("variant", "env"):
        values = list(pd.unique(tidy[column]))
        if len(values) > 1:
            raise AnalysisError(
                f"the walker report covers one variant on one env; {study.source} holds "
                f"{column}s {', '.join(values)} (use python -m analysis report for a comparison)"
            )
    if study.episodes is None:
        problem = [w for w in study.warnings if "episodes" in w and "missing column" in w]
        raise AnalysisError(
            problem[0]
            if problem
            else f"the walker report needs the training episodes: no episodes.csv beside {study.source}"
        )
    have = set(study.episodes[RUN_KEYS].drop_duplicates().itertuples(index=False, name=None))
    lacking = [f"seed {s}" for v, e, s in tidy[RUN_KEYS].drop_duplicates().itertuples(index=False)
               if (v, e, s) not in have]
    if lacking:
        raise AnalysisError(f"episodes.csv has no training episodes for {', '.join(lacking)}")
    table = milestones(study, threshold)
    fork_curves, fork_scores = fork_reference(resolved, table["env"].iloc[0], threshold)
    same = None
    if same_config is not None:
        same = load_same_config(
            same_config, str(table["variant"].iloc[0]), str(table["env"].iloc[0]), tidy, threshold
        )
    return Walker(
        study=study,
        threshold=threshold,
        reference_option=reference,
        reference=resolved,
        milestones=table,
        fork_curves=fork_curves,
        fork_scores=fork_scores,
        has_wall_time="wall_time_s" in tidy,
        # Runs that stop at the target end early by design (the milestones say why each
        # stopped), so the loader's warning about runs shorter than others is left out.
        warnings=[x for x in study.warnings if "stop before step" not in x]
        + list(table.attrs["warnings"]),
        same_config_option=same_config,
        same_config=same,
    )
