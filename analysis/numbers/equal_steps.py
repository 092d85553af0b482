"""The arms of a study at equal env steps, beside its episode budget.

An episode budget gives a walker that falls early far fewer env steps: 1,800 Hardcore
episodes were 332,834 steps of one run and 1,015,600 of another. So beside the budget's own
scores, each run is scored at the step the shortest run of its env reached: its final
return there is the mean of its last ``k`` evaluations at or before that step, and each arm
is compared with the baseline on it (Welch's t, its 95% interval, Hedges' g).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from algos.schema import RUN_KEYS

from . import stats
from .errors import AnalysisError
from .intervals import difference_ci

K_FINAL = 3  # as the final return: the mean of the last 3 evaluations


def common_steps(tidy: pd.DataFrame) -> dict[str, int]:
    """Per env, the last evaluation step of its shortest run: every run got that far."""
    last = tidy.groupby(RUN_KEYS, sort=False)["step"].max().reset_index()
    return {env: int(group["step"].min()) for env, group in last.groupby("env", sort=False)}


def scores_at(tidy: pd.DataFrame, steps: dict[str, int], k: int = K_FINAL) -> pd.DataFrame:
    """One row per run: ``final_return_at_step``, the mean of its last ``k`` evaluations at
    or before its env's step in ``steps``, and the step of the last one it used."""
    if k < 1:
        raise AnalysisError(f"k must be a positive integer, got {k!r}")
    rows = []
    for (variant, env, seed), run in tidy.groupby(RUN_KEYS, sort=False):
        at = steps[env]
        upto = run[run["step"] <= at].sort_values("step").tail(k)
        rows.append({"variant": variant, "env": env, "seed": int(seed), "at_step": at,
                     "final_return_at_step": float(upto["eval_return_mean"].mean())
                     if len(upto) else np.nan,
                     "last_eval_step": int(upto["step"].max()) if len(upto) else pd.NA,
                     "evaluations": len(upto)})
    return pd.DataFrame(rows)


def equal_step_comparison(tidy: pd.DataFrame, baseline: str, k: int = K_FINAL) -> pd.DataFrame:
    """Per env and arm against ``baseline``: the arms' mean final return at the common step,
    their difference with its Welch 95% interval and p, and Hedges' g."""
    runs = scores_at(tidy, common_steps(tidy), k)
    rows = []
    for env, group in runs.groupby("env", sort=False):
        by_arm = {v: g["final_return_at_step"].dropna().to_numpy(float)
                  for v, g in group.groupby("variant", sort=False)}
        if baseline not in by_arm:
            raise AnalysisError(f"no {baseline!r} runs on {env} to compare with; arms: "
                                f"{', '.join(by_arm)}")
        y = by_arm[baseline]
        for variant, x in by_arm.items():
            if variant == baseline:
                continue
            low, high = difference_ci(x, y, "mean") if len(x) > 1 and len(y) > 1 else (np.nan,) * 2
            rows.append({"env": env, "at_step": int(group["at_step"].iloc[0]),
                         "variant": variant, "baseline": baseline,
                         "n_variant": len(x), "n_baseline": len(y),
                         "mean_variant": x.mean() if len(x) else np.nan,
                         "mean_baseline": y.mean() if len(y) else np.nan,
                         "mean_diff": x.mean() - y.mean() if len(x) and len(y) else np.nan,
                         "ci_low": float(low), "ci_high": float(high),
                         "welch_p": stats.welch_p(x, y), "hedges_g": stats.hedges_g(x, y)})
    return pd.DataFrame(rows)
