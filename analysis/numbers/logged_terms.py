"""What the components a study varies logged in training, per arm.

A component declares the columns its term fills (``algos.components``: ``Logged``); a study
whose factors include one of its settings (meta.json's ``factors``: ``bc_alpha`` of
``bc``) shows them beside its scores, so that a reading of why an arm helps or hurts has
the terms to go by: how strong the clone term was, how much of the batch a filter passed.

A logged value is the last update's at each evaluation (one replay batch). Each run's values
are averaged over each third of its own env steps (by evaluation step: before a third of its
last step, before two thirds, the rest), and an arm's cell is the median of its runs' means.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from algos import components
from algos.schema import RUN_KEYS

THIRDS = ("first_third", "middle_third", "last_third")
COLUMNS = ["env", "variant", "term", "help", *THIRDS, "runs"]


def varied(meta: dict | None, tidy: pd.DataFrame) -> list[components.Logged]:
    """The logged columns of every component whose settings the study varies, in the
    components' order, that hold a value somewhere in ``tidy``."""
    factors = set((meta or {}).get("factors") or [])
    return [col for c in components.COMPONENTS if factors & {s.name for s in c.settings}
            for col in c.logged if col.column in tidy and tidy[col.column].notna().any()]


def third_of(step: pd.Series) -> pd.Series:
    """0, 1 or 2: the third of its run's env steps each evaluation step falls in."""
    last = max(int(step.max()), 1)
    return np.minimum(step * 3 // last, 2).astype(int)


def logged_terms(tidy: pd.DataFrame, meta: dict | None,
                 variants: list[str] | None = None) -> pd.DataFrame:
    """One row per env, variant and logged term (``COLUMNS``): the median over runs of each
    run's mean in each third, and how many runs logged it; a variant whose runs never
    filled a term (the component off) has no row for it. ``variants`` orders the arms."""
    logged = varied(meta, tidy)
    if not logged:
        return pd.DataFrame(columns=COLUMNS)
    names = [col.column for col in logged]
    per_run = []
    for key, run in tidy.groupby(RUN_KEYS, sort=False):
        means = run[names].groupby(third_of(run["step"])).mean().reindex(range(3))
        for name in names:
            if means[name].notna().any():
                per_run.append({**dict(zip(RUN_KEYS, key)), "term": name,
                                **dict(zip(THIRDS, means[name].to_numpy()))})
    if not per_run:
        return pd.DataFrame(columns=COLUMNS)
    runs = pd.DataFrame(per_run)
    table = runs.groupby(["env", "variant", "term"], sort=False).agg(
        **{t: (t, "median") for t in THIRDS}, runs=("seed", "size")).reset_index()
    helps = {col.column: col.help for col in logged}
    table.insert(3, "help", table["term"].map(helps))
    order = {v: i for i, v in enumerate(variants or pd.unique(tidy["variant"]))}
    table = table.assign(_v=table["variant"].map(order), _t=table["term"].map(names.index))
    return (table.sort_values(["env", "_v", "_t"], kind="mergesort")
            .drop(columns=["_v", "_t"]).reset_index(drop=True)[COLUMNS])
