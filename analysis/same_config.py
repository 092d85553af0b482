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

from . import markdown as md
from .errors import AnalysisError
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
        source=md.display_path(Path(path)),
        study=str(tidy["study"].iloc[0]),
        scores=scores,
        lowest_after=lowest,
        last_evals=last,
        agreement=_agreement(ours, tidy),
    )


def collapsed(row: pd.Series, threshold: float) -> bool:
    """Reached the threshold, then lost more than the threshold's worth from its best."""
    return bool(row["reached_threshold"]) and float(row["max_drop_after"]) > threshold


def section(same: SameConfig | None, variant: str, env: str, threshold: float) -> str:
    """The README section (empty without a same-config study)."""
    if same is None:
        return ""
    thr = f"{threshold:g}"
    s = same.scores
    seeds = ", ".join(str(int(x)) for x in s["seed"])
    steps = ", ".join(sorted({f"{int(x):,}" for x in s["last_step"]}))
    text = [
        f"`{same.source}` (study `{same.study}`) ran {variant} on {env} with the same "
        f"configuration for {steps} steps, seeds {seeds}."
    ]
    for seed, (agrees, step) in same.agreement.items():
        text.append(
            f"Seed {seed} is in both: its evaluations agree exactly up to step {step:,}."
            if agrees
            else f"Seed {seed} is in both, but its evaluations differ from step {step:,}: "
            "not the same configuration or code."
        )
    falls = []
    for _, r in s.iterrows():
        seed = int(r["seed"])
        if collapsed(r, threshold):
            here = " (also a seed of this report)" if seed in same.agreement else " (not run in this report)"
            low_step, low = same.lowest_after[seed]
            last_step, last = same.last_evals[seed]
            falls.append(
                f"seed {seed}{here} reached {thr} at step {int(r['steps_to_threshold']):,} "
                f"(best evaluation {md.num(r['best_return'])}) and then collapsed to "
                f"{md.num(low)} at step {low_step:,} (a drop of {md.num(r['max_drop_after'])} "
                f"from its best); its last evaluation was {md.num(last)} at step {last_step:,}"
            )
    if falls:
        text.append(
            "There, " + "; ".join(falls) + ". This report's runs stopped at their target, so "
            "they cannot show whether they would have collapsed too."
        )
    else:
        text.append(
            f"None of its seeds collapsed (lost more than {thr} from its best) after reaching {thr}."
        )
    return (
        "## The same config in another study\n\n" + " ".join(text) + " (Collapsed: after first "
        f"reaching {thr}, lost more than {thr} from its best evaluation.)"
    )
