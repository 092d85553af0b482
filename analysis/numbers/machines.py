"""Where each run ran: the tidy table's per-run ``cpu``, ``torch`` and ``commit`` columns
(:data:`algos.schema.MACHINE_COLUMNS`), carried into the per-run scores. A run repeats
exactly only on its own CPU model, so a comparison whose two sides ran on different models
changes the machine along with the arm."""

from __future__ import annotations

import pandas as pd

from algos.schema import MACHINE_COLUMNS, RUN_KEYS


def per_run(table: pd.DataFrame, key: str) -> pd.Series:
    """``key``'s value for each run of a tidy or scores table ("unknown" where not recorded);
    empty when the table has no such column."""
    if key not in table:
        return pd.Series(dtype=object)
    values = table.groupby(RUN_KEYS, sort=False)[key].first()
    return values.where(values.notna() & (values.astype(str) != ""), "unknown").astype(str)


def counted(table: pd.DataFrame, key: str) -> str:
    """``AMD EPYC`` when every run has it, else ``AMD EPYC (17 runs), Intel Xeon (6 runs)``."""
    counts = per_run(table, key).value_counts(sort=False)
    if len(counts) == 1:
        return str(counts.index[0])
    return ", ".join(f"{value} ({n} run{'s' if n != 1 else ''})" for value, n in counts.items())


def recorded(table: pd.DataFrame) -> list[str]:
    """The machine columns ``table`` records."""
    return [k for k in MACHINE_COLUMNS if k in table]


def cpu_models(scores: pd.DataFrame, variant: str, env: str) -> list[str]:
    """The CPU models the runs of ``variant`` on ``env`` ran on; empty when any is unknown."""
    runs = scores[(scores["variant"] == variant) & (scores["env"] == env)]
    cpus = per_run(runs, "cpu")
    return [] if cpus.empty or (cpus == "unknown").any() else sorted(set(cpus))


def crossing(scores: pd.DataFrame, baseline: str) -> dict[tuple[str, str], tuple[list, list]]:
    """(env, variant) -> (its CPU models, the baseline's) where the two sides did not all
    run on one model."""
    found = {}
    for env, variant in scores[["env", "variant"]].drop_duplicates().itertuples(index=False):
        if variant == baseline:
            continue
        arm, base = cpu_models(scores, variant, env), cpu_models(scores, baseline, env)
        if arm and base and (arm != base or len(arm) > 1):
            found[(env, variant)] = (arm, base)
    return found
