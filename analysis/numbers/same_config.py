"""The walker report's look at another study that ran the same variant and config.

A walker study runs a few seeds until each reaches its target and stops; another study (e.g.
the components study) may have run the same variant with the same config for a fixed number
of steps and more seeds. Where a seed is in both, its evaluations must agree exactly up to
the shorter run (training is seeded end to end and the step budget or target changes
nothing before the stop); that is checked, not assumed. The other study's seeds that
reached the threshold and then collapsed (lost more than the threshold's worth of return
from their best: back to where they started) are named, since a run stopped at its target
cannot show what would have come after.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .errors import AnalysisError
from .formats import display_path
from .load import load_study
from .scores import score_runs


@dataclass
class SameConfig:
    """The other study's runs of our variant on our env, scored."""

    source: str  # as the README prints it
    study: str
    scores: pd.DataFrame  # one row per seed
    lowest_after: dict  # seed -> (step, return) of its lowest evaluation after the threshold
    last_evals: dict  # seed -> (step, return) of its last evaluation
    agreement: dict  # seed in both -> (agrees, up to / first differing step)


def _agreement(ours: pd.DataFrame, theirs: pd.DataFrame) -> dict:
    found = {}
    for seed in sorted(set(ours["seed"]) & set(theirs["seed"])):
        a = ours[ours["seed"] == seed].set_index("step")["eval_return_mean"]
        b = theirs[theirs["seed"] == seed].set_index("step")["eval_return_mean"]
        common = a.index.intersection(b.index).sort_values()
        differ = [t for t in common if a[t] != b[t]]
        found[int(seed)] = (False, int(differ[0])) if differ else (True, int(common.max()))
    return found


def load_same_config(
    path: str | Path, variant: str, env: str, ours: pd.DataFrame, threshold: float
) -> SameConfig:
    """The runs of ``variant`` on ``env`` in the study at ``path``, scored at ``threshold``,
    with the seeds it shares with ``ours`` (our tidy table) checked for exact agreement."""
    if not Path(path).exists():
        raise AnalysisError(f"--same-config {path} does not exist")
    study = load_study(path)
    tidy = study.tidy[(study.tidy["variant"] == variant) & (study.tidy["env"] == env)]
    if tidy.empty:
        variants = ", ".join(pd.unique(study.tidy["variant"]))
        raise AnalysisError(
            f"--same-config {path} has no runs of {variant} on {env}; it has: {variants}"
        )
    scores = score_runs(tidy, threshold=threshold)
    last, lowest = {}, {}
    for seed, run in tidy.sort_values("step").groupby("seed", sort=True):
        returns = run["eval_return_mean"].to_numpy(float)
        last[int(seed)] = (int(run["step"].iloc[-1]), float(returns[-1]))
        above = (returns >= threshold).nonzero()[0]
        if len(above):
            after = run.iloc[above[0]:]
            i = int(after["eval_return_mean"].to_numpy(float).argmin())
            lowest[int(seed)] = (int(after["step"].iloc[i]), float(after["eval_return_mean"].iloc[i]))
    return SameConfig(
        source=display_path(Path(path)),
        study=str(tidy["study"].iloc[0]),
        scores=scores,
        lowest_after=lowest,
        last_evals=last,
        agreement=_agreement(ours, tidy),
    )


def collapsed(row: pd.Series, threshold: float) -> bool:
    """Reached the threshold, then lost more than the threshold's worth from its best."""
    return bool(row["reached_threshold"]) and float(row["max_drop_after"]) > threshold
